"""Training IDQN (traffic_control.idqn, RESCO.md 8) on a RESCO network through the SUMO worker pool.

Episodes run W at a time in lockstep, one per worker, on `configs/scenarios/resco/<map>.toml` with
the protocol's disturbance set (S0: RESCO's clean detectors); episode e uses SUMO seed
seed_base + e (42000 + e: never an evaluation seed) and lasts RESCO's hour (360 decisions) unless
`max_decisions` cuts it. At each lockstep tick every light of every simulation is observed
(`drq_norm`) and rewarded (`wait_norm`), the W x L transitions go into one replay buffer (the
episode's last decision stored as terminal), one update per simulation follows (minibatch 32 L),
then every light acts epsilon-greedily with its episode's epsilon at its agent step. As in
closedloop.training, W = 1 is the sequential algorithm and results depend on W, which the
checkpoint records.

Outputs in `out`: `state.ckpt` (learner, buffer, optimiser, next episode, curve, wall time; written
atomically every `checkpoint_every` episodes and at the end; a later call with the same arguments
resumes from it), `policy.ckpt` (the shared network with the config, the map's layout and a
summary), `curve.csv` (per episode: epsilon, summed reward, RESCO delay, cumulative idle, loss),
`curve.png`.
"""

from __future__ import annotations

import csv
import functools
import io
import sys
import time
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from closedloop.curves import write_curve_png
from closedloop.driver import sensor_for
from closedloop.files import atomic_write
from closedloop.protocol import RESULTS_DIR
from closedloop.training import restore_run
from sumo_bridge import SumoPool, load_scenario, signal_plans
from sumo_bridge.scenario import SCENARIO_DIR
from traffic_control import dqn, idqn, registry
from traffic_control.network import LaneObs, PhasePlan, plan_arrays
from traffic_control.sensor import SensorConfig, observe_lanes, tick_keys

MAP_DIR = SCENARIO_DIR / "resco"
CURVE_FIELDS = (
    "episode", "seed", "epsilon", "reward", "delay_mean", "cum_idle", "n_ticks", "loss",
    "updates", "wall_s",
)  # fmt: skip


def default_out(map_name: str) -> Path:
    return RESULTS_DIR / "idqn" / map_name


def map_scenario(map_name: str, number: int):
    path = MAP_DIR / f"{map_name}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in MAP_DIR.glob("*.toml")))
        raise ValueError(f"unknown map {map_name!r}; known maps: {known}")
    return load_scenario(path).with_disturbances(f"S{number}")


# ---------------------------------------------------------------------------------------------
# One lockstep tick (jitted): sensor channel, drq_norm, wait_norm, idqn.train_tick


class TickIn(NamedTuple):
    obs: LaneObs  # (W, L, ...)
    heavy: Any  # (W, L, N)
    weather: Any  # (W,)
    ticks: Any  # (W,) 1-based decision index
    terminal: Any  # (W,) bool
    active: Any  # (W,) bool
    agent_step: Any  # (W,) the episode's first agent step + this tick's (epsilon's clock)


def _observe(sensor: SensorConfig, noise: bool, root, tick, obs, heavy, weather):
    """Every light of one simulation through the per-lane sensor channel, keyed as the driver
    keys it (closedloop.network), so training sees the sweep's noise for the same seed."""
    keys = jax.random.split(tick_keys(root, tick)[0], heavy.shape[0])
    return jax.vmap(lambda k, o, h: observe_lanes(k, o, h, weather, sensor, noise))(
        keys, obs, heavy
    )


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3, 4), donate_argnums=6)
def _train_step(
    cfg: idqn.IDQNConfig,
    layout: idqn.Layout,
    sensor: SensorConfig,
    noise: bool,
    schedule: tuple[int, int],  # (episodes, agent steps per episode) of epsilon
    key: jax.Array,
    learner: idqn.Learner,
    plans: PhasePlan,
    roots: jax.Array,  # (W,) the runs' root keys
    x: TickIn,
) -> tuple[idqn.Learner, idqn.TickOut, jax.Array]:
    obs = jax.vmap(functools.partial(_observe, sensor, noise))(
        roots, x.ticks, x.obs, x.heavy, x.weather
    )
    light = jnp.eye(layout.lights, dtype=jnp.float32)
    per_light = jax.vmap(idqn.obs_vector)  # over the lights of one simulation
    vec = jax.vmap(lambda o: per_light(o, plans, light))(obs)  # (W, L, O)
    r = jax.vmap(jax.vmap(idqn.wait_norm), in_axes=(0, None))(obs, plans.lane_mask)  # (W, L)
    eps = idqn.epsilon(cfg, x.agent_step, *schedule)
    learner, out = idqn.train_tick(cfg, layout, key, learner, vec, r, x.terminal, x.active, eps)
    return learner, out, r


# ---------------------------------------------------------------------------------------------
# Training


class TrainResult(NamedTuple):
    learner: idqn.Learner
    curve: list[dict[str, Any]]
    wall_s: float  # over every session of this training
    session_s: float  # this call only
    episodes_run: int


def _state(learner: idqn.Learner) -> dict[str, Any]:
    return {"train": learner.train, "buffer": learner.buffer}


def train(
    map_name: str,
    *,
    episodes: int | None = None,
    workers: int | None = None,
    out: Path | None = None,
    cfg: idqn.IDQNConfig | None = None,
    protocol: idqn.TrainingProtocol | None = None,
    max_decisions: int | None = None,
    stop_after: int | None = None,
    progress: bool = True,
    timeout_s: float = 300.0,
) -> TrainResult:
    """Train IDQN on `map_name` for `episodes` (default: the protocol's for the map), resuming
    from `out`/state.ckpt if present. `max_decisions` cuts every episode after that many
    observations (smoke tests; recorded in the checkpoint); `stop_after` stops this call after
    that many episodes (an interruption, for tests)."""
    if cfg is None or protocol is None:
        file_cfg, file_protocol = idqn.load_config()
        cfg, protocol = cfg or file_cfg, protocol or file_protocol
    episodes = protocol.episodes_for(map_name) if episodes is None else episodes
    workers = protocol.workers if workers is None else workers
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    sc = map_scenario(map_name, protocol.scenario)
    plans_np = plan_arrays(signal_plans(sc))
    layout = idqn.Layout.of(plans_np)
    plans = jax.tree.map(jnp.asarray, plans_np)
    sim = sc.simulation
    decisions = round((sim.end - sim.begin) / sim.decision_interval)  # actions per episode
    if max_decisions is not None:
        decisions = min(decisions, max_decisions - 1)
    out = Path(out) if out is not None else default_out(map_name)
    state_path = out / "state.ckpt"
    run_id = {"map": map_name, "scenario": protocol.scenario, "episodes": episodes,
              "seed_base": protocol.seed_base, "init_seed": protocol.init_seed,
              "max_decisions": max_decisions, "workers": workers,
              "layout": idqn.layout_meta(layout)}  # fmt: skip

    k_init, k_run = jax.random.split(jax.random.key(protocol.init_seed))
    learner = idqn.learner_init(k_init, cfg, layout, workers)
    curve: list[dict[str, Any]] = []
    next_episode, wall_before = 0, 0.0
    if state_path.exists():
        restored, meta = restore_run(state_path, cfg, _state(learner), run_id)
        learner = learner._replace(train=restored["train"], buffer=restored["buffer"])
        curve = list(meta["curve"])
        next_episode, wall_before = int(meta["next_episode"]), float(meta["wall_s"])
        if progress:
            print(f"resuming idqn on {map_name} from {state_path} at episode {next_episode}",
                  file=sys.stderr)  # fmt: skip

    t_session = time.monotonic()
    episodes_run, last_saved = 0, next_episode

    def wall() -> float:
        return wall_before + (time.monotonic() - t_session)

    def save() -> None:
        meta = {"run": run_id, "next_episode": next_episode, "curve": curve, "wall_s": wall()}
        write_curve_csv(out / "curve.csv", curve)  # first: state.ckpt is what a resume reads
        atomic_write(state_path, dqn.checkpoint_to_bytes(cfg, _state(learner), meta))

    sensor = sensor_for(sc)
    noise = bool(getattr(sc.disturbances, "noise", True))
    step = functools.partial(_train_step, cfg, layout, sensor, noise, (episodes, decisions))
    with SumoPool(sc, workers=workers, timeout_s=timeout_s, max_ticks=max_decisions) as pool:
        while next_episode < episodes and (stop_after is None or episodes_run < stop_after):
            n = min(workers, episodes - next_episode)
            if stop_after is not None:
                n = min(n, stop_after - episodes_run)
            eps_idx = np.arange(next_episode, next_episode + n)
            seeds = [protocol.seed_base + int(e) for e in eps_idx]
            t0 = time.monotonic()
            learner, stats = _run_chunk(step, pool, learner, plans, k_run, eps_idx, seeds,
                                        decisions, sim.end, max_decisions)  # fmt: skip
            for i, e in enumerate(eps_idx):
                curve.append({
                    "episode": int(e), "seed": seeds[i],
                    "epsilon": round(float(idqn.epsilon(cfg, int(e) * decisions, episodes,
                                                        decisions)), 6),
                    "reward": round(float(stats["reward"][i]), 3),
                    "delay_mean": round(float(stats["delay"][i]), 3),
                    "cum_idle": round(float(stats["cum_idle"][i]), 3),
                    "n_ticks": int(stats["n_ticks"][i]), "loss": round(float(stats["loss"]), 5),
                    "updates": int(learner.train.updates), "wall_s": round(wall(), 2),
                })  # fmt: skip
            next_episode += n
            episodes_run += n
            if progress:
                last = curve[-1]
                print(f"idqn {map_name}: episodes {int(eps_idx[0])}-{int(eps_idx[-1])} of "
                      f"{episodes} in {time.monotonic() - t0:.1f} s, eps {last['epsilon']:.3f}, "
                      f"reward {last['reward']:.1f}, delay {last['delay_mean']:.1f} s, "
                      f"loss {last['loss']:.4f}", file=sys.stderr, flush=True)  # fmt: skip
            if next_episode - last_saved >= protocol.checkpoint_every:
                save()
                last_saved = next_episode
    save()
    total = wall()
    if next_episode >= episodes:
        write_curve_png(out / "curve.png", curve, f"IDQN training, {map_name} S{protocol.scenario}")
        tail = curve[-10:]
        summary = {
            "run": run_id, "layout": idqn.layout_meta(layout), "wall_s": total,
            "updates": int(learner.train.updates), "final_epsilon": curve[-1]["epsilon"],
            "last_10_delay_mean": float(np.mean([r["delay_mean"] for r in tail])),
            "last_10_reward_mean": float(np.mean([r["reward"] for r in tail])),
        }  # fmt: skip
        atomic_write(out / "policy.ckpt", dqn.checkpoint_to_bytes(cfg, learner.train.params,
                                                                  summary))  # fmt: skip
    return TrainResult(learner, curve, total, total - wall_before, episodes_run)


def _run_chunk(step, pool, learner, plans, k_run, eps_idx, seeds, decisions, end, max_decisions
               ) -> tuple[idqn.Learner, dict[str, Any]]:  # fmt: skip
    """Episodes `eps_idx` (<= W) to their end in lockstep, learning at every tick."""
    workers, n = pool.workers, len(seeds)
    padded = np.asarray([*seeds, *[seeds[-1]] * (workers - n)], np.uint32)
    roots = jax.vmap(jax.random.key)(jnp.asarray(padded))
    base = np.zeros(workers, np.int64)
    base[:n] = eps_idx * decisions
    chunk_key = jax.random.fold_in(k_run, int(eps_idx[0]))
    learner = learner._replace(has_prev=jnp.zeros_like(learner.has_prev))
    reward = np.zeros(workers)
    idle = np.zeros(workers)
    n_ticks = np.zeros(workers, np.int64)
    loss_sum, loss_n, tick = 0.0, 0, 0
    batch = pool.start(seeds, batch_size=workers)
    while not batch.done.all():
        active = batch.valid.copy()
        terminal = active & (batch.time >= end - 1e-6)
        if max_decisions is not None:
            terminal |= active & (batch.tick >= max_decisions)
        stored = active & np.asarray(learner.has_prev)
        x = TickIn(
            obs=LaneObs(phase=batch.phase, count=batch.count, queue=batch.queue,
                        approach=batch.approach, wait=batch.wait, speed=batch.speed,
                        bus=batch.bus, out_queue=batch.out_queue),
            heavy=batch.heavy, weather=batch.weather, ticks=batch.tick,
            terminal=terminal, active=active, agent_step=base + np.maximum(batch.tick - 1, 0),
        )  # fmt: skip
        learner, out, r = step(jax.random.fold_in(chunk_key, tick), learner, plans, roots, x)
        reward += np.where(stored, np.asarray(r).sum(axis=1), 0.0)
        idle += np.where(active, batch.idle.sum(axis=(1, 2)), 0.0)
        n_ticks += active
        if int(out.n_updates) > 0:
            loss_sum += float(out.loss) * int(out.n_updates)
            loss_n += int(out.n_updates)
        commands = np.where(active[:, None], np.asarray(out.actions), -1).astype(np.int32)
        batch = pool.tick(commands)
        tick += 1
    delay = np.zeros(n)
    for i, s in enumerate(pool.summaries()[:n]):
        if getattr(s, "failed", False):
            raise RuntimeError(f"training episode failed in SUMO: {s.error}")
        delay[i] = float(s.truth.get("delay_mean", np.nan))
    stats = {"reward": reward[:n], "cum_idle": idle[:n], "n_ticks": n_ticks[:n],
             "delay": delay, "loss": loss_sum / max(loss_n, 1)}  # fmt: skip
    return learner, stats


def write_curve_csv(path: Path, rows: list[dict[str, Any]]) -> None:
    text = io.StringIO(newline="")
    writer = csv.DictWriter(text, fieldnames=CURVE_FIELDS)
    writer.writeheader()
    writer.writerows(rows)
    atomic_write(path, text.getvalue())


def shipped_policy(map_name: str) -> Path:
    """What the registry's "idqn" loads on `map_name`: checkpoints/idqn/<map>.ckpt."""
    return registry.network_checkpoint_path("idqn", map_name)


def ship(out: Path, map_name: str) -> Path:
    """Copy a finished training's policy and curve to checkpoints/idqn/<map>.ckpt,
    <map>_curve.csv and <map>_curve.png."""
    out = Path(out)
    if not (out / "policy.ckpt").exists():
        raise FileNotFoundError(f"{out}: training is not finished (no policy.ckpt)")
    target = shipped_policy(map_name)
    atomic_write(target, (out / "policy.ckpt").read_bytes())
    for name in ("curve.csv", "curve.png"):
        atomic_write(target.with_name(f"{map_name}_{name}"), (out / name).read_bytes())
    return target
