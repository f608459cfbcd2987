"""Train (or evaluate) the DQN baseline of SPEC 7 on one scenario through the SUMO worker pool.

    python -m benchmarks.train_dqn --scenario N [--episodes E] [--workers W] [--out DIR]
    python -m benchmarks.train_dqn --scenario N --evaluate [--checkpoint PATH] [--eval-seeds K]

Training. Episodes run W at a time, one per worker process, in lockstep: episode e uses SUMO and
sensor seed 42000 + e and the scenario's disturbances (S1-S4), and is cut at t = 4000 s. At every
lockstep decision tick the W transitions (s_prev, a_prev, r_t, s_t, 0) go into one replay buffer,
then W Adam steps follow (one per simulation's decision, as SPEC 7 has one per tick), then each
simulation gets an epsilon-greedy action with epsilon of its own episode index. With W = 1 this is
exactly the sequential algorithm; with W > 1 the updates of a tick see the W episodes' newest
transitions together, and episodes e..e+W-1 explore with the weights learnt up to that tick rather
than with those at the end of episode e-1 (the number of updates per transition is unchanged).

Outputs in --out (default results/dqn/S{N}): `state.ckpt` (everything needed to resume: learner,
buffer, optimiser, next episode, curve, wall time; written atomically every --checkpoint-every
episodes and at the end), `policy.ckpt` (the network params with the config and a summary; small),
`curve.csv` (episode, seed, epsilon, reward, cum_idle, n_ticks, loss, updates, wall_s) and
`curve.png`. Re-running the same command after an interruption continues from `state.ckpt`;
a checkpoint trained under another config (or scenario, or episode count) is a clear error.
`--ship` also copies the final policy and curve to checkpoints/dqn/dqn_S{N}.* (the sweep's).

Evaluation. The greedy policy of a checkpoint and the rule-based controller (SPEC 5, published
light policy) run on the same evaluation seeds (default 1..10, sensor noise keyed by seed), and the
mean cumulative idle (SPEC 4) of each is printed.
"""

from __future__ import annotations

import argparse
import csv
import dataclasses
import functools
import json
import os
import sys
import tempfile
import time
import tomllib
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.traffic import dqn
from aifjax.traffic.controller import Controller, get_controller
from aifjax.traffic.rule_based import RuleBasedParams
from aifjax.traffic.sensor import SensorConfig, observe, tick_keys
from aifjax.traffic.types import Measurement
from benchmarks.driver import measurement_of, run_chunk, sensor_for

REPO_ROOT = Path(__file__).resolve().parents[1]
DEFAULT_CONFIG = REPO_ROOT / "configs" / "models" / "dqn.toml"
CHECKPOINT_DIR = REPO_ROOT / "checkpoints"
SCENARIOS = ("S1", "S2", "S3", "S4")
CURVE_FIELDS = (
    "episode", "seed", "epsilon", "reward", "cum_idle", "n_ticks", "loss", "updates", "wall_s",
)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# Configuration


@dataclasses.dataclass(frozen=True)
class TrainingProtocol:
    """The `[training]` table of configs/models/dqn.toml."""

    network: str = "paper"
    seed_base: int = 42000
    init_seed: int = 0
    checkpoint_every: int = 10
    episodes: tuple[tuple[str, int], ...] = (("S1", 1000), ("S2", 500), ("S3", 1000), ("S4", 500))

    def episodes_for(self, scenario: str) -> int:
        return dict(self.episodes)[scenario]


def protocol_from_dict(table: dict[str, Any]) -> TrainingProtocol:
    fields = {f.name for f in dataclasses.fields(TrainingProtocol)}
    unknown = sorted(set(table) - fields)
    if unknown:
        raise ValueError(f"unknown [training] field(s): {', '.join(unknown)}")
    values = dict(table)
    if "episodes" in values:
        eps = values["episodes"]
        if not isinstance(eps, dict) or set(eps) != set(SCENARIOS):
            raise ValueError(f"[training] episodes must give S1-S4, got {eps!r}")
        for name, n in eps.items():
            if not isinstance(n, int) or isinstance(n, bool) or n < 1:
                raise ValueError(f"[training] episodes.{name} must be a positive int, got {n!r}")
        values["episodes"] = tuple((s, eps[s]) for s in SCENARIOS)
    for name in ("seed_base", "init_seed", "checkpoint_every"):
        if name in values and (not isinstance(values[name], int) or isinstance(values[name], bool)):
            raise ValueError(f"[training] {name} must be an int, got {values[name]!r}")
    if values.get("checkpoint_every", 1) < 1:
        raise ValueError("[training] checkpoint_every must be >= 1")
    return TrainingProtocol(**values)


def load_config(path: Path = DEFAULT_CONFIG) -> tuple[dqn.DQNConfig, TrainingProtocol]:
    """(DQNConfig from `[dqn]`, TrainingProtocol from `[training]`) of a DQN model TOML."""
    table = tomllib.loads(Path(path).read_text())
    unknown = sorted(set(table) - {"dqn", "training"})
    if unknown:
        raise ValueError(f"{path}: unknown table(s): {', '.join(unknown)}")
    try:
        return dqn.config_from_dict(table.get("dqn", {})), protocol_from_dict(
            table.get("training", {})
        )
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err


def scenario_name(value: str | int) -> str:
    text = str(value).upper().removeprefix("S")
    if text not in ("1", "2", "3", "4"):
        raise ValueError(f"scenario must be 1-4 (or S1-S4), got {value!r}")
    return f"S{text}"


# ---------------------------------------------------------------------------------------------
# Files: atomic writes, checkpoints, curves


def atomic_write_bytes(path: Path, data: bytes) -> None:
    """Write `data` to `path` so that a reader sees the old file or the new one, never a part."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.chmod(tmp, 0o644)  # mkstemp makes 0600; checkpoints are shipped and shared
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def save_checkpoint(path: Path, cfg: dqn.DQNConfig, state: Any, meta: dict[str, Any]) -> None:
    atomic_write_bytes(path, dqn.checkpoint_to_bytes(cfg, state, meta))


def load_checkpoint(path: Path, cfg: dqn.DQNConfig, template: Any) -> tuple[Any, dict[str, Any]]:
    """Restore a checkpoint into `template`'s structure; ValueError names any config mismatch."""
    try:
        return dqn.checkpoint_from_bytes(cfg, template, Path(path).read_bytes())
    except ValueError as err:
        raise ValueError(f"{path}: {err}") from err


def load_policy_with_meta(
    path: Path, cfg: dqn.DQNConfig | None = None
) -> tuple[Any, dict[str, Any]]:
    """(network params, meta) of a policy checkpoint; it must have been trained under `cfg`
    (default: configs/models/dqn.toml), else ValueError naming the differing fields."""
    cfg = load_config()[0] if cfg is None else cfg
    template = dqn.network_init(jax.random.key(0), cfg)
    return load_checkpoint(path, cfg, template)


def load_policy(path: Path, cfg: dqn.DQNConfig | None = None) -> Any:
    """The network params of a policy checkpoint (the `dqn` controller's params)."""
    return load_policy_with_meta(path, cfg)[0]


def default_policy_path(scenario: str) -> Path:
    """The shipped checkpoint the sweep loads: checkpoints/dqn/dqn_S{N}.ckpt."""
    return CHECKPOINT_DIR / "dqn" / f"dqn_{scenario_name(scenario)}.ckpt"


def write_curve_csv(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp")
    with tmp.open("w", newline="") as f:
        writer = csv.DictWriter(f, fieldnames=CURVE_FIELDS)
        writer.writeheader()
        writer.writerows(rows)
    os.replace(tmp, path)


def write_curve_png(path: Path, rows: Sequence[dict[str, Any]], title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = np.array([r["episode"] for r in rows])
    fig, axes = plt.subplots(3, 1, figsize=(7, 7.5), sharex=True)
    for ax, key, label in zip(
        axes,
        ("cum_idle", "reward", "epsilon"),
        ("cumulative idle (s)", "episode reward", "epsilon"),
        strict=True,
    ):
        y = np.array([r[key] for r in rows], float)
        ax.plot(ep, y, lw=0.8, alpha=0.5 if key != "epsilon" else 1.0)
        if key != "epsilon" and len(y) >= 10:
            k = max(len(y) // 20, 5)
            smooth = np.convolve(y, np.ones(k) / k, mode="valid")
            ax.plot(ep[k - 1 :], smooth, lw=1.5, label=f"{k}-episode mean")
            ax.legend(loc="best", fontsize=8)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("episode")
    axes[0].set_title(title)
    fig.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp.png")
    fig.savefig(tmp, dpi=100)
    plt.close(fig)
    os.replace(tmp, path)


# ---------------------------------------------------------------------------------------------
# One lockstep tick of training (jitted): sensor channel, input vector, reward, train_tick


@functools.partial(jax.jit, static_argnums=0)
def _observe_batch(sensor: SensorConfig, seed_keys: jax.Array, ticks: jax.Array, meas: Measurement):
    """(W,) observations through the keyed sensor channel (SPEC 3), keyed exactly as in
    benchmarks.driver (the sensor half of `tick_keys`)."""
    keys = jax.vmap(lambda root, t: tick_keys(root, t)[0])(seed_keys, ticks)
    return jax.vmap(functools.partial(observe, cfg=sensor))(keys, meas)


class TickOut(NamedTuple):
    actions: jax.Array  # (W,) int32
    stored: jax.Array  # (W,) bool, a transition was stored for this row
    reward: jax.Array  # (W,) reward of the stored transition
    loss: jax.Array  # () mean loss of this tick's updates
    n_updates: jax.Array  # ()


# The learner is donated: without it XLA copies the 50,000-slot buffer every tick (2.0 -> 0.7 ms
# per tick of W = 2 on this machine's CPU).
@functools.partial(jax.jit, static_argnums=(0, 1), donate_argnums=3)
def _train_step(
    cfg: dqn.DQNConfig,
    sensor: SensorConfig,
    key: jax.Array,
    learner: dqn.LearnerState,
    seed_keys: jax.Array,  # (W,) the runs' root keys, jax.random.key(seed)
    ticks: jax.Array,  # (W,) 1-based decision index
    meas: Measurement,  # (W, ...) true measurements
    active: jax.Array,  # (W,) bool
    eps: jax.Array,  # (W,)
) -> tuple[dqn.LearnerState, TickOut]:
    obs = _observe_batch(sensor, seed_keys, ticks, meas)
    vec = dqn.obs_vector(obs)
    r = dqn.reward(meas, cfg)
    stored = active & learner.has_prev
    learner, actions, metrics = dqn.train_tick(cfg, key, learner, vec, r, active, eps)
    return learner, TickOut(actions, stored, r, metrics.loss, metrics.n_updates)


# ---------------------------------------------------------------------------------------------
# Training


class TrainResult(NamedTuple):
    learner: dqn.LearnerState
    curve: list[dict[str, Any]]
    wall_s: float  # total over every session of this training
    session_s: float  # this call only
    episodes_run: int  # episodes run by this call


def _learner_for(cfg: dqn.DQNConfig, key: jax.Array, workers: int) -> dqn.LearnerState:
    return dqn.learner_init(key, cfg, workers)


def _state_template(cfg: dqn.DQNConfig, workers: int) -> dict[str, Any]:
    learner = _learner_for(cfg, jax.random.key(0), workers)
    return {"train": learner.train, "buffer": learner.buffer}


def train(
    scenario: str,
    *,
    episodes: int | None = None,
    workers: int = 2,
    out: Path | None = None,
    cfg: dqn.DQNConfig | None = None,
    protocol: TrainingProtocol | None = None,
    max_ticks: int | None = None,
    stop_after: int | None = None,
    progress: bool = True,
    timeout_s: float = 120.0,
) -> TrainResult:
    """Train on `scenario` (S1-S4) for `episodes`, resuming from `out`/state.ckpt if present.

    `max_ticks` truncates every episode (smoke tests only; recorded in the checkpoint).
    `stop_after` stops this call after that many episodes (simulates an interruption).
    """
    from sumo_bridge import SumoPool, action_phases, load_scenario

    scenario = scenario_name(scenario)
    if cfg is None or protocol is None:
        file_cfg, file_protocol = load_config()
        cfg = cfg or file_cfg
        protocol = protocol or file_protocol
    episodes = protocol.episodes_for(scenario) if episodes is None else episodes
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out) if out is not None else REPO_ROOT / "results" / "dqn" / scenario
    state_path = out / "state.ckpt"
    run_id = {
        "scenario": scenario,
        "network": protocol.network,
        "episodes": episodes,
        "seed_base": protocol.seed_base,
        "init_seed": protocol.init_seed,
        "max_ticks": max_ticks,
    }

    root = jax.random.key(protocol.init_seed)
    k_init, k_run = jax.random.split(root)
    learner = _learner_for(cfg, k_init, workers)
    curve: list[dict[str, Any]] = []
    next_episode, wall_before = 0, 0.0
    if state_path.exists():
        restored, meta = load_checkpoint(state_path, cfg, _state_template(cfg, workers))
        stored_id = meta.get("run", {})
        diff = [k for k in run_id if stored_id.get(k) != run_id[k]]
        if diff:
            details = "; ".join(
                f"{k} (checkpoint {stored_id.get(k)!r}, now {run_id[k]!r})" for k in diff
            )
            raise ValueError(f"{state_path}: belongs to another training run: {details}")
        learner = learner._replace(train=restored["train"], buffer=restored["buffer"])
        curve = list(meta["curve"])
        next_episode, wall_before = int(meta["next_episode"]), float(meta["wall_s"])
        if progress:
            print(
                f"resuming {scenario} from {state_path} at episode {next_episode}", file=sys.stderr
            )

    sc = load_scenario(protocol.network, scenario)
    sensor = sensor_for(sc)
    t_session = time.monotonic()
    episodes_run = 0
    last_saved = next_episode

    def wall() -> float:
        return wall_before + (time.monotonic() - t_session)

    def save() -> None:
        meta = {
            "run": run_id,
            "next_episode": next_episode,
            "curve": curve,
            "wall_s": wall(),
            "workers": workers,
        }
        state = {"train": learner.train, "buffer": learner.buffer}
        save_checkpoint(state_path, cfg, state, meta)
        write_curve_csv(out / "curve.csv", curve)

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, initial=next_episode, desc=f"DQN {scenario}", unit="ep")
    try:
        with SumoPool(sc, workers=workers, timeout_s=timeout_s, max_time=cfg.max_time,
                      max_ticks=max_ticks) as pool:  # fmt: skip
            while next_episode < episodes and (stop_after is None or episodes_run < stop_after):
                n = min(workers, episodes - next_episode)
                if stop_after is not None:
                    n = min(n, stop_after - episodes_run)
                eps_idx = np.arange(next_episode, next_episode + n)
                seeds = [protocol.seed_base + int(e) for e in eps_idx]
                stats = _run_chunk(
                    cfg, sensor, pool, sc, action_phases, learner, k_run, eps_idx, seeds,
                    episodes, workers,
                )  # fmt: skip
                learner = stats.pop("learner")
                for i, e in enumerate(eps_idx):
                    row = {
                        "episode": int(e),
                        "seed": seeds[i],
                        "epsilon": round(float(dqn.epsilon(cfg, int(e), episodes)), 6),
                        "reward": round(float(stats["reward"][i]), 3),
                        "cum_idle": round(float(stats["cum_idle"][i]), 3),
                        "n_ticks": int(stats["n_ticks"][i]),
                        "loss": round(float(stats["loss"]), 4),
                        "updates": int(learner.train.updates),
                        "wall_s": round(wall(), 2),
                    }
                    curve.append(row)
                next_episode += n
                episodes_run += n
                if bar is not None:
                    last = curve[-1]
                    bar.update(n)
                    bar.set_postfix(
                        ep=last["episode"], eps=f"{last['epsilon']:.3f}",
                        reward=f"{last['reward']:.0f}", idle=f"{last['cum_idle']:.0f}",
                    )  # fmt: skip
                if next_episode - last_saved >= protocol.checkpoint_every:
                    save()
                    last_saved = next_episode
    finally:
        if bar is not None:
            bar.close()
    save()
    total = wall()
    session = total - wall_before
    if next_episode >= episodes:
        write_curve_png(out / "curve.png", curve, f"DQN training, {protocol.network}/{scenario}")
        summary = {
            "run": run_id,
            "workers": workers,
            "wall_s": total,
            "updates": int(learner.train.updates),
            "final_epsilon": curve[-1]["epsilon"],
            "last_50_cum_idle_mean": float(np.mean([r["cum_idle"] for r in curve[-50:]])),
        }
        save_checkpoint(out / "policy.ckpt", cfg, learner.train.params, summary)
    return TrainResult(learner, curve, total, session, episodes_run)


def _run_chunk(
    cfg, sensor, pool, sc, action_phases, learner, k_run, eps_idx, seeds, episodes, workers
):
    """Run episodes `eps_idx` (<= W of them) to their end in lockstep, learning at every tick."""
    n = len(seeds)
    padded = np.concatenate([np.asarray(seeds), np.full(workers - n, -1)])
    seed_keys = jax.vmap(jax.random.key)(jnp.asarray(np.where(padded < 0, 0, padded)))
    eps = np.zeros(workers, np.float32)
    eps[:n] = np.asarray(dqn.epsilon(cfg, jnp.asarray(eps_idx), episodes))
    eps = jnp.asarray(eps)
    chunk_key = jax.random.fold_in(k_run, int(eps_idx[0]))
    learner = dqn.episode_reset(learner, jnp.ones((workers,), bool))
    reward_sum = np.zeros(workers)
    idle_sum = np.zeros(workers)
    n_ticks = np.zeros(workers, np.int64)
    loss_sum, loss_n = 0.0, 0
    batch = pool.start(seeds, batch_size=workers)
    tick = 0
    while not batch.done.all():
        active = batch.valid.copy()
        learner, out = _train_step(
            cfg, sensor, jax.random.fold_in(chunk_key, tick), learner, seed_keys,
            jnp.asarray(batch.tick), measurement_of(batch), jnp.asarray(active), eps,
        )  # fmt: skip
        stored = np.asarray(out.stored)
        reward_sum += np.where(stored, np.asarray(out.reward), 0.0)
        idle_sum += np.where(active, batch.idle.sum(axis=1), 0.0)
        n_ticks += active
        if int(out.n_updates) > 0:
            loss_sum += float(out.loss) * int(out.n_updates)
            loss_n += int(out.n_updates)
        actions = np.asarray(out.actions)
        batch = pool.tick(action_phases(sc, actions, set_mask=active))
        tick += 1
    for s in pool.summaries():
        if getattr(s, "failed", False):
            raise RuntimeError(f"training episode failed in SUMO: {s.error}")
    return {
        "learner": learner,
        "reward": reward_sum[:n],
        "cum_idle": idle_sum[:n],
        "n_ticks": n_ticks[:n],
        "loss": loss_sum / max(loss_n, 1),
    }


# ---------------------------------------------------------------------------------------------
# Evaluation: greedy DQN against the rule-based controller on the same seeds


def run_controller(
    pool: Any, controller: Controller, params: Any, seeds: Sequence[int], sensor: SensorConfig
) -> list[dict[str, Any]]:
    """Run `controller` on `seeds` through the sweep's lockstep driver (same keyed noise as the
    sweep); per seed the SPEC 4 metrics plus `truncated`."""

    results: list[dict[str, Any]] = []
    for c in range(0, len(seeds), pool.workers):
        for out in run_chunk(pool, controller, params, list(seeds[c : c + pool.workers]), sensor):
            if out.summary.failed:
                raise RuntimeError(f"evaluation run failed in SUMO: {out.summary.error}")
            results.append({"seed": out.seed, **out.metrics, "truncated": out.summary.truncated})
    return results


def evaluate(
    scenario: str,
    checkpoint: Path | None = None,
    *,
    seeds: Sequence[int] = tuple(range(1, 11)),
    workers: int = 2,
    cfg: dqn.DQNConfig | None = None,
    network: str | None = None,
    max_time: float | None = None,
) -> dict[str, Any]:
    """Mean cumulative idle of the greedy DQN and of the rule-based controller on `seeds`.

    Runs last until the network is empty, or `max_time` (default cfg.max_time, 4000 s)."""
    from sumo_bridge import SumoPool, load_scenario

    scenario = scenario_name(scenario)
    file_cfg, protocol = load_config()
    cfg = cfg or file_cfg
    checkpoint = Path(checkpoint) if checkpoint is not None else default_policy_path(scenario)
    params, meta = load_policy_with_meta(checkpoint, cfg)
    max_time = cfg.max_time if max_time is None else max_time
    sc = load_scenario(network or meta.get("run", {}).get("network", protocol.network), scenario)
    sensor = sensor_for(sc)
    # A poor policy can gridlock the junction (no teleports), so runs are cut at max_time like
    # the training episodes; a cut run is flagged and counted, its idle is a lower bound.
    with SumoPool(sc, workers=workers, max_time=max_time) as pool:
        dqn_runs = run_controller(pool, get_controller("dqn"), params, seeds, sensor)
        rule_runs = run_controller(
            pool, get_controller("rule_based"), RuleBasedParams(), seeds, sensor
        )
    return {
        "scenario": scenario,
        "checkpoint": str(checkpoint),
        "seeds": list(seeds),
        "dqn_cum_idle_mean": float(np.mean([r["cum_idle"] for r in dqn_runs])),
        "rule_based_cum_idle_mean": float(np.mean([r["cum_idle"] for r in rule_runs])),
        "dqn_switches_mean": float(np.mean([r["switches"] for r in dqn_runs])),
        "rule_based_switches_mean": float(np.mean([r["switches"] for r in rule_runs])),
        "dqn_truncated": sum(r["truncated"] for r in dqn_runs),
        "rule_based_truncated": sum(r["truncated"] for r in rule_runs),
        "dqn": dqn_runs,
        "rule_based": rule_runs,
    }


# ---------------------------------------------------------------------------------------------
# Command line


def _parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog="python -m benchmarks.train_dqn", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)  # fmt: skip
    p.add_argument("--scenario", required=True, help="1-4 (or S1-S4)")
    p.add_argument("--episodes", type=int, default=None, help="default: the paper's (TOML)")
    p.add_argument("--workers", type=int, default=2, help="parallel SUMO episodes (default 2)")
    p.add_argument("--out", type=Path, default=None, help="default results/dqn/S{N}")
    p.add_argument("--config", type=Path, default=DEFAULT_CONFIG, help="DQN model TOML")
    p.add_argument("--checkpoint-every", type=int, default=None, help="episodes (default TOML)")
    p.add_argument("--max-ticks", type=int, default=None, help="truncate episodes (smoke tests)")
    p.add_argument("--ship", action="store_true", help="copy the result to checkpoints/")
    p.add_argument("--evaluate", action="store_true", help="evaluate a policy checkpoint")
    p.add_argument("--checkpoint", type=Path, default=None, help="policy to evaluate")
    p.add_argument("--eval-seeds", type=int, default=10, help="evaluation seeds 1..K")
    p.add_argument("--no-progress", action="store_true")
    return p


def main(argv: Sequence[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    jax.config.update("jax_enable_x64", True)  # the sensor channel's float64 binomials
    scenario = scenario_name(args.scenario)
    cfg, protocol = load_config(args.config)
    if args.checkpoint_every is not None:
        protocol = dataclasses.replace(protocol, checkpoint_every=args.checkpoint_every)
    if args.evaluate:
        report = evaluate(scenario, args.checkpoint, seeds=range(1, args.eval_seeds + 1),
                          workers=args.workers, cfg=cfg)  # fmt: skip
        print(json.dumps({k: v for k, v in report.items() if k not in ("dqn", "rule_based")}))
        return 0
    result = train(
        scenario,
        episodes=args.episodes,
        workers=args.workers,
        out=args.out,
        cfg=cfg,
        protocol=protocol,
        max_ticks=args.max_ticks,
        progress=not args.no_progress,
    )
    out = args.out or REPO_ROOT / "results" / "dqn" / scenario
    n = len(result.curve)
    print(
        f"{scenario}: {n} episodes, {result.episodes_run} this session in {result.session_s:.1f} s "
        f"({result.session_s / max(result.episodes_run, 1):.2f} s/episode, W={args.workers}); "
        f"total wall {result.wall_s:.1f} s; outputs in {out}"
    )
    if args.ship:
        if not (out / "policy.ckpt").exists():
            raise SystemExit("--ship: training is not finished (no policy.ckpt)")
        target = default_policy_path(scenario)
        atomic_write_bytes(target, (out / "policy.ckpt").read_bytes())
        atomic_write_bytes(target.with_suffix(".csv"), (out / "curve.csv").read_bytes())
        atomic_write_bytes(target.with_suffix(".png"), (out / "curve.png").read_bytes())
        print(f"shipped {target} (+ .csv, .png)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
