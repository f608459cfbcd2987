"""Training and evaluating the DQN baseline (SPEC 7) through the SUMO worker pool.

Training: episodes run W at a time, one per worker, in lockstep. Episode e uses SUMO and sensor
seed seed_base + e and the scenario's disturbances, and is cut at `max_time`. At each lockstep
decision tick the W transitions (s_prev, a_prev, r_t, s_t, 0) go into one replay buffer, then W
Adam steps follow (one per simulation's decision, as SPEC 7 has one per tick), then each
simulation gets an epsilon-greedy action with the epsilon of its own episode. W = 1 is exactly the
sequential algorithm; with W > 1 a tick's updates see the W episodes' newest transitions together,
and episodes e..e+W-1 explore with the weights of the current tick (the number of updates per
transition is unchanged), so results depend on W, which the checkpoint records.

Outputs in `out`: `state.ckpt` (learner, buffer, optimiser, next episode, curve, wall time;
written atomically every `checkpoint_every` episodes and at the end; a later call resumes from
it), `policy.ckpt` (the network params with the config and a summary), `curve.csv`, `curve.png`.

Evaluation: the greedy policy and the rule-based controller on the same seeds through the sweep's
driver (same keyed sensor noise), and their mean cumulative idle (SPEC 4).
"""

from __future__ import annotations

import functools
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from closedloop.curves import write_curve_csv, write_curve_png
from closedloop.driver import run_chunk, sensor_for
from closedloop.files import atomic_write
from closedloop.junction import measurement_of
from closedloop.protocol import RESULTS_DIR
from sumo_bridge import SumoPool, action_phases, load_scenario
from traffic_control import dqn, registry
from traffic_control.controller import Controller
from traffic_control.sensor import SensorConfig, observe, tick_keys
from traffic_control.types import Measurement


def scenario_name(value: str | int) -> str:
    """The protocol's name of a scenario: 1-4, "s3" or "S3" -> "S1".."S4"."""
    text = str(value).upper().removeprefix("S")
    if text not in ("1", "2", "3", "4"):
        raise ValueError(f"scenario must be 1-4 (or S1-S4), got {value!r}")
    return f"S{text}"


def restore_run(
    state_path: Path, cfg: Any, template: Any, run_id: dict[str, Any]
) -> tuple[Any, dict[str, Any]]:
    """(state, meta) of a training's state.ckpt, refused when it was written by a run with
    another identity (``run_id``: what must match for a resume), naming each differing field."""
    restored, meta = dqn.load_checkpoint(state_path, cfg, template)
    stored_id = meta.get("run", {})
    diff = [k for k in run_id if stored_id.get(k) != run_id[k]]
    if diff:
        details = "; ".join(
            f"{k} (checkpoint {stored_id.get(k)!r}, now {run_id[k]!r})" for k in diff
        )
        raise ValueError(f"{state_path}: belongs to another training run: {details}")
    return restored, meta


def default_out(scenario: str) -> Path:
    return RESULTS_DIR / "dqn" / scenario_name(scenario)


def shipped_policy(scenario: str) -> Path:
    """The policy the registry's "dqn" loads for `scenario`: checkpoints/dqn/dqn_S{N}.ckpt."""
    return registry.checkpoint_path("dqn", int(scenario_name(scenario)[1:]))


# ---------------------------------------------------------------------------------------------
# One lockstep tick of training (jitted): sensor channel, input vector, reward, train_tick


def _observe_batch(sensor: SensorConfig, seed_keys: jax.Array, ticks: jax.Array, meas: Measurement):
    """(W,) observations through the keyed sensor channel (SPEC 3), keyed as the driver keys them
    (the sensor half of `tick_keys`), so training sees the sweep's noise for the same seed."""
    keys = jax.vmap(lambda root, t: tick_keys(root, t)[0])(seed_keys, ticks)
    return jax.vmap(functools.partial(observe, cfg=sensor))(keys, meas)


class TickOut(NamedTuple):
    actions: jax.Array  # (W,) int32
    stored: jax.Array  # (W,) bool, a transition was stored for this row
    reward: jax.Array  # (W,) reward of the stored transition
    loss: jax.Array  # () mean loss of this tick's updates
    n_updates: jax.Array  # ()


# The learner is donated: without it XLA copies the 50,000-slot buffer every tick.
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


def _state_template(cfg: dqn.DQNConfig, workers: int) -> dict[str, Any]:
    learner = dqn.learner_init(jax.random.key(0), cfg, workers)
    return {"train": learner.train, "buffer": learner.buffer}


def train(
    scenario: str,
    *,
    episodes: int | None = None,
    workers: int = 2,
    out: Path | None = None,
    cfg: dqn.DQNConfig | None = None,
    protocol: dqn.TrainingProtocol | None = None,
    max_ticks: int | None = None,
    stop_after: int | None = None,
    progress: bool = True,
    timeout_s: float = 120.0,
) -> TrainResult:
    """Train on `scenario` (S1-S4) for `episodes`, resuming from `out`/state.ckpt if present.

    `cfg`/`protocol` default to configs/models/dqn.toml; `episodes` to the protocol's.
    `max_ticks` truncates every episode (smoke tests only; recorded in the checkpoint).
    `stop_after` stops this call after that many episodes (simulates an interruption).
    """
    scenario = scenario_name(scenario)
    if cfg is None or protocol is None:
        file_cfg, file_protocol = dqn.load_config()
        cfg = cfg or file_cfg
        protocol = protocol or file_protocol
    episodes = protocol.episodes_for(scenario) if episodes is None else episodes
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    out = Path(out) if out is not None else default_out(scenario)
    state_path = out / "state.ckpt"
    run_id = {
        "scenario": scenario,
        "network": protocol.network,
        "episodes": episodes,
        "seed_base": protocol.seed_base,
        "init_seed": protocol.init_seed,
        "max_ticks": max_ticks,
    }

    k_init, k_run = jax.random.split(jax.random.key(protocol.init_seed))
    learner = dqn.learner_init(k_init, cfg, workers)
    curve: list[dict[str, Any]] = []
    next_episode, wall_before = 0, 0.0
    if state_path.exists():
        restored, meta = restore_run(state_path, cfg, _state_template(cfg, workers), run_id)
        learner = learner._replace(train=restored["train"], buffer=restored["buffer"])
        curve = list(meta["curve"])
        next_episode, wall_before = int(meta["next_episode"]), float(meta["wall_s"])
        if progress:
            print(f"resuming {scenario} from {state_path} at episode {next_episode}",
                  file=sys.stderr)  # fmt: skip

    sc = load_scenario(protocol.network, scenario)
    sensor = sensor_for(sc)
    t_session = time.monotonic()
    episodes_run = 0
    last_saved = next_episode

    def wall() -> float:
        return wall_before + (time.monotonic() - t_session)

    def save() -> None:
        meta = {"run": run_id, "next_episode": next_episode, "curve": curve, "wall_s": wall(),
                "workers": workers}  # fmt: skip
        state = {"train": learner.train, "buffer": learner.buffer}
        atomic_write(state_path, dqn.checkpoint_to_bytes(cfg, state, meta))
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
                learner, stats = _run_chunk(cfg, sensor, pool, learner, k_run, eps_idx, seeds,
                                            episodes)  # fmt: skip
                for i, e in enumerate(eps_idx):
                    curve.append({
                        "episode": int(e),
                        "seed": seeds[i],
                        "epsilon": round(float(dqn.epsilon(cfg, int(e), episodes)), 6),
                        "reward": round(float(stats["reward"][i]), 3),
                        "cum_idle": round(float(stats["cum_idle"][i]), 3),
                        "n_ticks": int(stats["n_ticks"][i]),
                        "loss": round(float(stats["loss"]), 4),
                        "updates": int(learner.train.updates),
                        "wall_s": round(wall(), 2),
                    })  # fmt: skip
                next_episode += n
                episodes_run += n
                if bar is not None:
                    last = curve[-1]
                    bar.update(n)
                    bar.set_postfix(ep=last["episode"], eps=f"{last['epsilon']:.3f}",
                                    reward=f"{last['reward']:.0f}",
                                    idle=f"{last['cum_idle']:.0f}")  # fmt: skip
                if next_episode - last_saved >= protocol.checkpoint_every:
                    save()
                    last_saved = next_episode
    finally:
        if bar is not None:
            bar.close()
    save()
    total = wall()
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
        atomic_write(out / "policy.ckpt", dqn.checkpoint_to_bytes(cfg, learner.train.params,
                                                                  summary))  # fmt: skip
    return TrainResult(learner, curve, total, total - wall_before, episodes_run)


def _run_chunk(
    cfg: dqn.DQNConfig,
    sensor: SensorConfig,
    pool: SumoPool,
    learner: dqn.LearnerState,
    k_run: jax.Array,
    eps_idx: np.ndarray,
    seeds: list[int],
    episodes: int,
) -> tuple[dqn.LearnerState, dict[str, Any]]:
    """Run episodes `eps_idx` (<= W of them) to their end in lockstep, learning at every tick."""
    workers, n = pool.workers, len(seeds)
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
        idle_sum += np.where(active, batch.idle.sum(axis=(1, 2)), 0.0)
        n_ticks += active
        if int(out.n_updates) > 0:
            loss_sum += float(out.loss) * int(out.n_updates)
            loss_n += int(out.n_updates)
        batch = pool.tick(action_phases(pool.scenario, np.asarray(out.actions), set_mask=active))
        tick += 1
    for s in pool.summaries():
        if getattr(s, "failed", False):
            raise RuntimeError(f"training episode failed in SUMO: {s.error}")
    stats = {"reward": reward_sum[:n], "cum_idle": idle_sum[:n], "n_ticks": n_ticks[:n],
             "loss": loss_sum / max(loss_n, 1)}  # fmt: skip
    return learner, stats


def ship(out: Path, scenario: str) -> Path:
    """Copy a finished training's policy, curve and figure to checkpoints/dqn/dqn_S{N}.*."""
    out = Path(out)
    if not (out / "policy.ckpt").exists():
        raise FileNotFoundError(f"{out}: training is not finished (no policy.ckpt)")
    target = shipped_policy(scenario)
    for name, suffix in (("policy.ckpt", ".ckpt"), ("curve.csv", ".csv"), ("curve.png", ".png")):
        atomic_write(target.with_suffix(suffix), (out / name).read_bytes())
    return target


# ---------------------------------------------------------------------------------------------
# Evaluation: greedy DQN against the rule-based controller on the same seeds


def run_controller(
    pool: SumoPool, controller: Controller, params: Any, seeds: Sequence[int],
    sensor: SensorConfig,
) -> list[dict[str, Any]]:  # fmt: skip
    """Run `controller` on `seeds` through the sweep's driver (same keyed noise as the sweep);
    per seed the SPEC 4 metrics plus `truncated`."""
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

    `checkpoint` defaults to the shipped policy; runs last until the network is empty, or
    `max_time` (default cfg.max_time, 4000 s)."""
    scenario = scenario_name(scenario)
    file_cfg, protocol = dqn.load_config()
    cfg = cfg or file_cfg
    checkpoint = Path(checkpoint) if checkpoint is not None else shipped_policy(scenario)
    params, meta = dqn.load_policy_with_meta(checkpoint, cfg)
    max_time = cfg.max_time if max_time is None else max_time
    sc = load_scenario(network or meta.get("run", {}).get("network", protocol.network), scenario)
    sensor = sensor_for(sc)
    rule, rule_params = registry.make("rule_based")
    # A poor policy can gridlock the junction (no teleports), so runs are cut at max_time like
    # the training episodes; a cut run is flagged and counted, its idle is a lower bound.
    with SumoPool(sc, workers=workers, max_time=max_time) as pool:
        dqn_runs = run_controller(pool, dqn.make_dqn(), params, seeds, sensor)
        rule_runs = run_controller(pool, rule, rule_params, seeds, sensor)
    return {
        "scenario": scenario,
        "checkpoint": str(checkpoint),
        "seeds": list(seeds),
        "dqn_cum_idle_mean": _mean(dqn_runs, "cum_idle"),
        "rule_based_cum_idle_mean": _mean(rule_runs, "cum_idle"),
        "dqn_switches_mean": _mean(dqn_runs, "switches"),
        "rule_based_switches_mean": _mean(rule_runs, "switches"),
        "dqn_truncated": sum(r["truncated"] for r in dqn_runs),
        "rule_based_truncated": sum(r["truncated"] for r in rule_runs),
        "dqn": dqn_runs,
        "rule_based": rule_runs,
    }


def _mean(runs: list[dict[str, Any]], field: str) -> float:
    return float(np.mean([r[field] for r in runs]))
