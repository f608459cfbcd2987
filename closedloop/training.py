"""Training the Q-learners through the SUMO worker pool: the junction's DQN (SPEC 7) and a RESCO
network's IDQN (traffic_control.idqn, RESCO.md 8), one loop for both.

Episodes run W at a time, one per worker, in lockstep. Episode e uses SUMO and sensor seed
seed_base + e (42000 + e: never an evaluation seed). At each lockstep decision tick the learner's
`train_tick` stores the W simulations' transitions in one replay buffer, updates, then acts
epsilon-greedily with the epsilon of each episode. W = 1 is exactly the sequential algorithm; with
W > 1 a tick's updates see the W episodes' newest transitions together, and episodes e..e+W-1
explore with the weights of the current tick, so results depend on W, which the checkpoint
records. What differs between the two is a `Learning`: the scenario, the jitted tick (sensor
channel, input vector, reward) and the curve's and summary's fields.

- Junction (`train`): a scenario S1-S4 with its disturbances, episodes cut at `max_time`; the
  transition (s_prev, a_prev, r_t, s_t, 0) of each simulation, then one Adam step per
  simulation's decision (SPEC 7 has one per tick).
- Network (`train_network`): `configs/scenarios/resco/<map>.toml` with the protocol's disturbance
  set (S0: RESCO's clean detectors), RESCO's hour (360 decisions) unless `max_decisions` cuts it;
  every light observed (`drq_norm`) and rewarded (`wait_norm`), the W x L transitions stored (the
  episode's last decision terminal), one update per simulation and stored tick (minibatch 32 L).

Outputs in `out`: `state.ckpt` (learner, buffer, optimiser, next episode, curve, wall time;
written atomically every `checkpoint_every` episodes and at the end; a later call with the same
arguments resumes from it), `policy.ckpt` (the network params with the config and a summary),
`curve.csv`, `curve.png`. `ship` copies them where the registry loads them; `train_command` is
what the entry points run (SIGTERM handled as Ctrl-C, the last state.ckpt kept).

Evaluation (`evaluate`): the greedy DQN and the rule-based controller on the same seeds through
the sweep's driver (same keyed sensor noise), and their mean cumulative idle (SPEC 4).
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from closedloop.curves import CURVE_FIELDS, NETWORK_CURVE_FIELDS, write_curve_csv, write_curve_png
from closedloop.driver import run_chunk, sensor_for
from closedloop.files import atomic_write
from closedloop.interrupt import terminate_as_interrupt
from closedloop.junction import measurement_of
from closedloop.protocol import RESULTS_DIR
from sumo_bridge import SumoPool, action_phases, load_scenario, signal_plans
from sumo_bridge.scenario import SCENARIO_DIR
from traffic_control import dqn, idqn, registry
from traffic_control.controller import Controller
from traffic_control.network import LaneObs, PhasePlan, plan_arrays
from traffic_control.sensor import SensorConfig, observe, observe_lanes, tick_keys
from traffic_control.types import Measurement

MAP_DIR = SCENARIO_DIR / "resco"


def scenario_name(value: str | int) -> str:
    """The protocol's name of a scenario: 1-4, "s3" or "S3" -> "S1".."S4"."""
    text = str(value).upper().removeprefix("S")
    if text not in ("1", "2", "3", "4"):
        raise ValueError(f"scenario must be 1-4 (or S1-S4), got {value!r}")
    return f"S{text}"


def map_scenario(map_name: str, number: int):
    """A RESCO map's scenario with disturbance set S{number}."""
    path = MAP_DIR / f"{map_name}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in MAP_DIR.glob("*.toml")))
        raise ValueError(f"unknown map {map_name!r}; known maps: {known}")
    return load_scenario(path).with_disturbances(f"S{number}")


def default_out(scenario: str) -> Path:
    return RESULTS_DIR / "dqn" / scenario_name(scenario)


def network_out(map_name: str) -> Path:
    return RESULTS_DIR / "idqn" / map_name


def shipped_policy(scenario: str) -> Path:
    """The policy the registry's "dqn" loads for `scenario`: checkpoints/dqn/dqn_S{N}.ckpt."""
    return registry.checkpoint_path("dqn", int(scenario_name(scenario)[1:]))


def shipped_network_policy(map_name: str) -> Path:
    """What the registry's "idqn" loads on `map_name`: checkpoints/idqn/<map>.ckpt."""
    return registry.network_checkpoint_path("idqn", map_name)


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


# ---------------------------------------------------------------------------------------------
# The loop, for any learner


class TickStats(NamedTuple):
    """What the loop keeps of one lockstep tick (host numpy, W rows)."""

    reward: np.ndarray  # (W,) summed reward of the stored transitions, 0 where none
    idle: np.ndarray  # (W,) true summed idle of this tick
    n_updates: int
    loss: float  # mean over this tick's updates
    commands: np.ndarray  # what pool.tick takes


@dataclasses.dataclass(frozen=True)
class Learning:
    """What one learner brings to the loop; built by `train` and `train_network`."""

    name: str  # in messages: "dqn on S2", "idqn on cologne1"
    scenario: Any
    cfg: Any  # the learner's config, recorded in every checkpoint
    run_id: dict[str, Any]  # what a resume must match
    init: Callable[[jax.Array], dqn.LearnerState]
    pool: dict[str, Any]  # SumoPool's keyword arguments beyond the scenario and workers
    begin: Callable[[SumoPool, np.ndarray, list[int]], Any]  # (pool, episodes, seeds) -> chunk
    tick: Callable[[Any, jax.Array, dqn.LearnerState, Any], tuple[dqn.LearnerState, TickStats]]
    row: Callable[[int, dict[str, Any], int], dict[str, Any]]  # (episode, stats, i) -> fields
    fields: tuple[str, ...]  # curve.csv's header
    summary: Callable[[list[dict[str, Any]]], dict[str, Any]]  # policy.ckpt's own meta fields
    title: str  # of curve.png
    finish: Callable[[list[Any]], dict[str, np.ndarray]] = lambda summaries: {}
    meta: dict[str, Any] = dataclasses.field(default_factory=dict)  # state.ckpt's own fields
    postfix: tuple[str, ...] = ("epsilon", "reward", "cum_idle")  # progress bar fields


class TrainResult(NamedTuple):
    learner: dqn.LearnerState
    curve: list[dict[str, Any]]
    wall_s: float  # total over every session of this training
    session_s: float  # this call only
    episodes_run: int  # episodes run by this call

    def line(self, name: str, out: Path, workers: int | None = None) -> str:
        """The one line an entry point prints at the end of a session."""
        per_episode = self.session_s / max(self.episodes_run, 1)
        w = "" if workers is None else f", W={workers}"
        return (
            f"{name}: {len(self.curve)} episodes, {self.episodes_run} this session in "
            f"{self.session_s:.1f} s ({per_episode:.2f} s/episode{w}); total wall "
            f"{self.wall_s:.1f} s; outputs in {out}"
        )


def _state(learner: dqn.LearnerState) -> dict[str, Any]:
    return {"train": learner.train, "buffer": learner.buffer}


def run_training(
    learning: Learning,
    protocol: Any,  # seed_base, init_seed, checkpoint_every
    *,
    episodes: int,
    workers: int,
    out: Path,
    stop_after: int | None = None,
    progress: bool = True,
    timeout_s: float = 120.0,
) -> TrainResult:
    """Train `learning` for `episodes`, resuming from `out`/state.ckpt if present; `stop_after`
    stops this call after that many episodes (an interruption, for tests)."""
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if workers < 1:
        raise ValueError(f"workers must be >= 1, got {workers}")
    cfg, run_id = learning.cfg, learning.run_id
    state_path = out / "state.ckpt"
    k_init, k_run = jax.random.split(jax.random.key(protocol.init_seed))
    learner = learning.init(k_init)
    curve: list[dict[str, Any]] = []
    next_episode, wall_before = 0, 0.0
    if state_path.exists():
        restored, meta = restore_run(state_path, cfg, _state(learner), run_id)
        learner = learner._replace(train=restored["train"], buffer=restored["buffer"])
        curve = list(meta["curve"])
        next_episode, wall_before = int(meta["next_episode"]), float(meta["wall_s"])
        if progress:
            print(f"resuming {learning.name} from {state_path} at episode {next_episode}",
                  file=sys.stderr)  # fmt: skip

    t_session = time.monotonic()
    episodes_run, last_saved = 0, next_episode

    def wall() -> float:
        return wall_before + (time.monotonic() - t_session)

    def save() -> None:
        meta = {"run": run_id, "next_episode": next_episode, "curve": curve, "wall_s": wall(),
                **learning.meta}  # fmt: skip
        write_curve_csv(out / "curve.csv", curve, learning.fields)  # first: a resume reads state
        atomic_write(state_path, dqn.checkpoint_to_bytes(cfg, _state(learner), meta))

    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=episodes, initial=next_episode, desc=learning.name, unit="ep")
    try:
        with SumoPool(learning.scenario, workers=workers, timeout_s=timeout_s,
                      **learning.pool) as pool:  # fmt: skip
            while next_episode < episodes and (stop_after is None or episodes_run < stop_after):
                n = min(workers, episodes - next_episode)
                if stop_after is not None:
                    n = min(n, stop_after - episodes_run)
                eps_idx = np.arange(next_episode, next_episode + n)
                seeds = [protocol.seed_base + int(e) for e in eps_idx]
                learner, stats = _run_chunk(learning, pool, learner, k_run, eps_idx, seeds)
                for i, e in enumerate(eps_idx):
                    curve.append({
                        "episode": int(e), "seed": seeds[i], **learning.row(int(e), stats, i),
                        "reward": round(float(stats["reward"][i]), 3),
                        "cum_idle": round(float(stats["cum_idle"][i]), 3),
                        "n_ticks": int(stats["n_ticks"][i]),
                        "updates": int(learner.train.updates), "wall_s": round(wall(), 2),
                    })  # fmt: skip
                next_episode += n
                episodes_run += n
                if bar is not None:
                    last = curve[-1]
                    bar.update(n)
                    bar.set_postfix(ep=last["episode"],
                                    **{k: f"{last[k]:.3g}" for k in learning.postfix})  # fmt: skip
                if next_episode - last_saved >= protocol.checkpoint_every:
                    save()
                    last_saved = next_episode
    finally:
        if bar is not None:
            bar.close()
    save()
    total = wall()
    if next_episode >= episodes:
        write_curve_png(out / "curve.png", curve, learning.title)
        summary = {"run": run_id, "wall_s": total, "updates": int(learner.train.updates),
                   "final_epsilon": curve[-1]["epsilon"], **learning.summary(curve)}  # fmt: skip
        atomic_write(out / "policy.ckpt", dqn.checkpoint_to_bytes(cfg, learner.train.params,
                                                                  summary))  # fmt: skip
    return TrainResult(learner, curve, total, total - wall_before, episodes_run)


def _run_chunk(
    learning: Learning,
    pool: SumoPool,
    learner: dqn.LearnerState,
    k_run: jax.Array,
    eps_idx: np.ndarray,
    seeds: list[int],
) -> tuple[dqn.LearnerState, dict[str, Any]]:
    """Run episodes `eps_idx` (<= W of them) to their end in lockstep, learning at every tick."""
    workers, n = pool.workers, len(seeds)
    chunk = learning.begin(pool, eps_idx, seeds)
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
        learner, out = learning.tick(chunk, jax.random.fold_in(chunk_key, tick), learner, batch)
        reward_sum += out.reward
        idle_sum += np.where(active, out.idle, 0.0)
        n_ticks += active
        if out.n_updates > 0:
            loss_sum += out.loss * out.n_updates
            loss_n += out.n_updates
        batch = pool.tick(out.commands)
        tick += 1
    summaries = pool.summaries()[:n]
    for s in summaries:
        if getattr(s, "failed", False):
            raise RuntimeError(f"training episode failed in SUMO: {s.error}")
    stats = {"reward": reward_sum[:n], "cum_idle": idle_sum[:n], "n_ticks": n_ticks[:n],
             "loss": loss_sum / max(loss_n, 1), **learning.finish(summaries)}  # fmt: skip
    return learner, stats


def _tick_stats(out: Any, reward: np.ndarray, idle: np.ndarray, commands: np.ndarray) -> TickStats:
    n_updates = int(out.n_updates)
    return TickStats(reward, idle, n_updates, float(out.loss) if n_updates else 0.0, commands)


def ship(out: Path, scenario: str) -> Path:
    """Copy a finished junction training's policy, curve and figure to
    checkpoints/dqn/dqn_S{N}.ckpt, .csv and .png."""
    target = shipped_policy(scenario)
    names = {"policy.ckpt": target, "curve.csv": target.with_suffix(".csv"),
             "curve.png": target.with_suffix(".png")}  # fmt: skip
    return _ship(out, names)


def ship_network(out: Path, map_name: str) -> Path:
    """Copy a finished network training's policy and curve to checkpoints/idqn/<map>.ckpt,
    <map>_curve.csv and <map>_curve.png."""
    target = shipped_network_policy(map_name)
    names = {"policy.ckpt": target, "curve.csv": target.with_name(f"{map_name}_curve.csv"),
             "curve.png": target.with_name(f"{map_name}_curve.png")}  # fmt: skip
    return _ship(out, names)


def _ship(out: Path, targets: dict[str, Path]) -> Path:
    out = Path(out)
    if not (out / "policy.ckpt").exists():
        raise FileNotFoundError(f"{out}: training is not finished (no policy.ckpt)")
    for name, target in targets.items():
        atomic_write(target, (out / name).read_bytes())
    return targets["policy.ckpt"]


def train_command(
    prog: str,
    name: str,
    out: Path,
    train: Callable[[], TrainResult],
    ship: Callable[[], Path] | None = None,
    shipped_also: str = "",
    workers: int | None = None,
) -> int:
    """An entry point's session: `train` with SIGTERM as Ctrl-C (exit 130, saying whether
    state.ckpt keeps a checkpoint to resume from), its line, then `ship` if given."""
    try:
        with terminate_as_interrupt():
            result = train()
    except KeyboardInterrupt:
        state = out / "state.ckpt"
        kept = (
            f"{state} keeps the last checkpoint"
            if state.exists()
            else "no checkpoint yet (a rerun starts over)"
        )
        print(f"\n{prog}: interrupted; {kept}; rerun the same command to resume",
              file=sys.stderr)  # fmt: skip
        return 130
    print(result.line(name, out, workers))
    if ship is not None:
        try:
            target = ship()
        except FileNotFoundError as err:
            raise SystemExit(f"--ship: {err}") from None
        print(f"shipped {target} (+ {shipped_also})")
    return 0


# ---------------------------------------------------------------------------------------------
# The junction's DQN (SPEC 7): one lockstep tick (jitted) and its Learning


def _observe_batch(sensor: SensorConfig, seed_keys: jax.Array, ticks: jax.Array, meas: Measurement):
    """(W,) observations through the keyed sensor channel (SPEC 3), keyed as the driver keys them
    (the sensor half of `tick_keys`), so training sees the sweep's noise for the same seed."""
    keys = jax.vmap(lambda root, t: tick_keys(root, t)[0])(seed_keys, ticks)
    return jax.vmap(functools.partial(observe, cfg=sensor))(keys, meas)


class JunctionTick(NamedTuple):
    actions: jax.Array  # (W,) int32
    stored: jax.Array  # (W,) bool, a transition was stored for this row
    reward: jax.Array  # (W,) reward of the stored transition
    loss: jax.Array  # () mean loss of this tick's updates
    n_updates: jax.Array  # ()


# The learner is donated: without it XLA copies the 50,000-slot buffer every tick.
@functools.partial(jax.jit, static_argnums=(0, 1), donate_argnums=3)
def _junction_step(
    cfg: dqn.DQNConfig,
    sensor: SensorConfig,
    key: jax.Array,
    learner: dqn.LearnerState,
    seed_keys: jax.Array,  # (W,) the runs' root keys, jax.random.key(seed)
    ticks: jax.Array,  # (W,) 1-based decision index
    meas: Measurement,  # (W, ...) true measurements
    active: jax.Array,  # (W,) bool
    eps: jax.Array,  # (W,)
) -> tuple[dqn.LearnerState, JunctionTick]:
    obs = _observe_batch(sensor, seed_keys, ticks, meas)
    vec = dqn.obs_vector(obs)
    r = dqn.reward(meas, cfg)
    stored = active & learner.has_prev
    learner, actions, metrics = dqn.train_tick(cfg, key, learner, vec, r, active, eps)
    return learner, JunctionTick(actions, stored, r, metrics.loss, metrics.n_updates)


def _junction(
    cfg: dqn.DQNConfig, protocol: dqn.TrainingProtocol, scenario: str, episodes: int,
    workers: int, max_ticks: int | None,
) -> Learning:  # fmt: skip
    sensor = sensor_for(sc := load_scenario(protocol.network, scenario))

    def begin(pool: SumoPool, eps_idx: np.ndarray, seeds: list[int]):
        n = len(seeds)
        padded = np.concatenate([np.asarray(seeds), np.full(pool.workers - n, -1)])
        seed_keys = jax.vmap(jax.random.key)(jnp.asarray(np.where(padded < 0, 0, padded)))
        eps = np.zeros(pool.workers, np.float32)
        eps[:n] = np.asarray(dqn.epsilon(cfg, jnp.asarray(eps_idx), episodes))
        return pool, seed_keys, jnp.asarray(eps)

    def tick(chunk, key, learner, batch):
        pool, seed_keys, eps = chunk
        active = batch.valid.copy()
        learner, out = _junction_step(
            cfg, sensor, key, learner, seed_keys, jnp.asarray(batch.tick), measurement_of(batch),
            jnp.asarray(active), eps,
        )  # fmt: skip
        reward = np.where(np.asarray(out.stored), np.asarray(out.reward), 0.0)
        commands = action_phases(pool.scenario, np.asarray(out.actions), set_mask=active)
        return learner, _tick_stats(out, reward, batch.idle.sum(axis=(1, 2)), commands)

    def row(e: int, stats: dict[str, Any], i: int) -> dict[str, Any]:
        return {"epsilon": round(float(dqn.epsilon(cfg, e, episodes)), 6),
                "loss": round(float(stats["loss"]), 4)}  # fmt: skip

    def summary(curve: list[dict[str, Any]]) -> dict[str, Any]:
        idle = float(np.mean([r["cum_idle"] for r in curve[-50:]]))
        return {"workers": workers, "last_50_cum_idle_mean": idle}

    run_id = {"scenario": scenario, "network": protocol.network, "episodes": episodes,
              "seed_base": protocol.seed_base, "init_seed": protocol.init_seed,
              "max_ticks": max_ticks}  # fmt: skip
    return Learning(
        name=f"dqn on {scenario}", scenario=sc, cfg=cfg, run_id=run_id,
        init=lambda key: dqn.learner_init(key, cfg, workers),
        pool={"max_time": cfg.max_time, "max_ticks": max_ticks}, begin=begin, tick=tick,
        row=row, fields=CURVE_FIELDS, summary=summary,
        title=f"DQN training, {protocol.network}/{scenario}", meta={"workers": workers},
    )  # fmt: skip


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
    """Train the DQN on `scenario` (S1-S4) for `episodes`, resuming from `out`/state.ckpt.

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
    learning = _junction(cfg, protocol, scenario, episodes, workers, max_ticks)
    out = Path(out) if out is not None else default_out(scenario)
    return run_training(learning, protocol, episodes=episodes, workers=workers, out=out,
                        stop_after=stop_after, progress=progress, timeout_s=timeout_s)  # fmt: skip


# ---------------------------------------------------------------------------------------------
# A network's IDQN (RESCO.md 8): one lockstep tick (jitted) and its Learning


class NetworkTickIn(NamedTuple):
    obs: LaneObs  # (W, L, ...)
    heavy: Any  # (W, L, N)
    weather: Any  # (W,)
    ticks: Any  # (W,) 1-based decision index
    terminal: Any  # (W,) bool
    active: Any  # (W,) bool
    agent_step: Any  # (W,) the episode's first agent step + this tick's (epsilon's clock)


def _observe_lights(sensor: SensorConfig, noise: bool, root, tick, obs, heavy, weather):
    """Every light of one simulation through the per-lane sensor channel, keyed as the driver
    keys it (closedloop.network), so training sees the sweep's noise for the same seed."""
    keys = jax.random.split(tick_keys(root, tick)[0], heavy.shape[0])
    return jax.vmap(lambda k, o, h: observe_lanes(k, o, h, weather, sensor, noise))(
        keys, obs, heavy
    )


@functools.partial(jax.jit, static_argnums=(0, 1, 2, 3, 4), donate_argnums=6)
def _network_step(
    cfg: idqn.IDQNConfig,
    layout: idqn.Layout,
    sensor: SensorConfig,
    noise: bool,
    schedule: tuple[int, int],  # (episodes, agent steps per episode) of epsilon
    key: jax.Array,
    learner: dqn.LearnerState,
    plans: PhasePlan,
    roots: jax.Array,  # (W,) the runs' root keys
    x: NetworkTickIn,
) -> tuple[dqn.LearnerState, jax.Array, dqn.TickMetrics, jax.Array]:
    obs = jax.vmap(functools.partial(_observe_lights, sensor, noise))(
        roots, x.ticks, x.obs, x.heavy, x.weather
    )
    light = jnp.eye(layout.lights, dtype=jnp.float32)
    per_light = jax.vmap(idqn.obs_vector)  # over the lights of one simulation
    vec = jax.vmap(lambda o: per_light(o, plans, light))(obs)  # (W, L, O)
    r = jax.vmap(jax.vmap(idqn.wait_norm), in_axes=(0, None))(obs, plans.lane_mask)  # (W, L)
    eps = idqn.epsilon(cfg, x.agent_step, *schedule)
    learner, actions, metrics = idqn.train_tick(cfg, layout, key, learner, vec, r, x.terminal,
                                                x.active, eps)  # fmt: skip
    return learner, actions, metrics, r


def _network(
    cfg: idqn.IDQNConfig, protocol: idqn.TrainingProtocol, map_name: str, episodes: int,
    workers: int, max_decisions: int | None,
) -> Learning:  # fmt: skip
    sc = map_scenario(map_name, protocol.scenario)
    plans_np = plan_arrays(signal_plans(sc))
    layout = idqn.Layout.of(plans_np)
    plans = jax.tree.map(jnp.asarray, plans_np)
    sim = sc.simulation
    decisions = round((sim.end - sim.begin) / sim.decision_interval)  # actions per episode
    if max_decisions is not None:
        decisions = min(decisions, max_decisions - 1)
    noise = bool(getattr(sc.disturbances, "noise", True))
    step = functools.partial(_network_step, cfg, layout, sensor_for(sc), noise,
                             (episodes, decisions))  # fmt: skip

    def begin(pool: SumoPool, eps_idx: np.ndarray, seeds: list[int]):
        n = len(seeds)
        padded = np.asarray([*seeds, *[seeds[-1]] * (pool.workers - n)], np.uint32)
        base = np.zeros(pool.workers, np.int64)
        base[:n] = eps_idx * decisions
        return jax.vmap(jax.random.key)(jnp.asarray(padded)), base

    def tick(chunk, key, learner, batch):
        roots, base = chunk
        active = batch.valid.copy()
        terminal = active & (batch.time >= sim.end - 1e-6)
        if max_decisions is not None:
            terminal |= active & (batch.tick >= max_decisions)
        stored = active & np.asarray(learner.has_prev)
        x = NetworkTickIn(
            obs=LaneObs(phase=batch.phase, count=batch.count, queue=batch.queue,
                        approach=batch.approach, wait=batch.wait, speed=batch.speed,
                        bus=batch.bus, out_queue=batch.out_queue),
            heavy=batch.heavy, weather=batch.weather, ticks=batch.tick,
            terminal=terminal, active=active, agent_step=base + np.maximum(batch.tick - 1, 0),
        )  # fmt: skip
        learner, actions, metrics, r = step(key, learner, plans, roots, x)
        reward = np.where(stored, np.asarray(r).sum(axis=1), 0.0)
        commands = np.where(active[:, None], np.asarray(actions), -1).astype(np.int32)
        return learner, _tick_stats(metrics, reward, batch.idle.sum(axis=(1, 2)), commands)

    def finish(summaries: list[Any]) -> dict[str, np.ndarray]:
        return {"delay": np.array([float(s.truth.get("delay_mean", np.nan)) for s in summaries])}

    def row(e: int, stats: dict[str, Any], i: int) -> dict[str, Any]:
        eps = idqn.epsilon(cfg, e * decisions, episodes, decisions)
        return {"epsilon": round(float(eps), 6), "loss": round(float(stats["loss"]), 5),
                "delay_mean": round(float(stats["delay"][i]), 3)}  # fmt: skip

    def summary(curve: list[dict[str, Any]]) -> dict[str, Any]:
        tail = curve[-10:]
        return {"layout": idqn.layout_meta(layout),
                "last_10_delay_mean": float(np.mean([r["delay_mean"] for r in tail])),
                "last_10_reward_mean": float(np.mean([r["reward"] for r in tail]))}  # fmt: skip

    run_id = {"map": map_name, "scenario": protocol.scenario, "episodes": episodes,
              "seed_base": protocol.seed_base, "init_seed": protocol.init_seed,
              "max_decisions": max_decisions, "workers": workers,
              "layout": idqn.layout_meta(layout)}  # fmt: skip
    return Learning(
        name=f"idqn on {map_name}", scenario=sc, cfg=cfg, run_id=run_id,
        init=lambda key: idqn.learner_init(key, cfg, layout, workers),
        pool={"max_ticks": max_decisions}, begin=begin, tick=tick, row=row,
        fields=NETWORK_CURVE_FIELDS, summary=summary,
        title=f"IDQN training, {map_name} S{protocol.scenario}", finish=finish,
        postfix=("epsilon", "reward", "delay_mean", "loss"),
    )  # fmt: skip


def train_network(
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
    learning = _network(cfg, protocol, map_name, episodes, workers, max_decisions)
    out = Path(out) if out is not None else network_out(map_name)
    return run_training(learning, protocol, episodes=episodes, workers=workers, out=out,
                        stop_after=stop_after, progress=progress, timeout_s=timeout_s)  # fmt: skip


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
