"""The driver: SUMO worker pool -> sensor channel -> batched controller -> lights.

A plain Python loop over pool batches (STYLE "The data flow"). Per batch, the rows with a fresh
tick go to JAX as numpy arrays, the sensor channel draws the noisy observations with keys derived
from (seed, tick), the controller's `step` runs vmapped over those rows (params shared,
`in_axes=None`) in one jitted call, padded to a fixed size so it compiles once per size, and the
decided actions go back to the pool. Rows whose runs have ended, or that are still stepping
(streaming, `min_ready`), keep their state; a row whose run ends starts the next seed at once.

What differs between the paper's junction and a network (what is measured, how one simulation is
decided, what goes back to SUMO, what a run's metrics are) is the scenario's `Wiring`:
`closedloop.junction.JunctionWiring` or `closedloop.network.NetworkWiring`; the pool's batch is the
same type for both (sumo_bridge.TickBatch, the junction one light).
"""

from __future__ import annotations

import time
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any, Protocol, runtime_checkable

import jax
import jax.numpy as jnp
import numpy as np

from closedloop.junction import JunctionWiring
from closedloop.ticklog import TickLog
from sumo_bridge import RowFeeder, RunFailure, RunSummary, Scenario, SumoPool, TickBatch
from traffic_control.controller import Controller
from traffic_control.sensor import SensorConfig


@dataclass(frozen=True)
class RunOutput:
    """One finished (or failed) run: its summary, its metrics and its per-tick records."""

    seed: int
    summary: RunSummary | RunFailure
    metrics: dict[str, float]  # empty for a failed run
    ticks: dict[str, np.ndarray]  # columns over the run's T decision ticks
    # Wall time of the jitted decisions (its share of each batched call, compilations excluded)
    # and how many light-decisions they made: the controller's decision throughput.
    decide_s: float = 0.0
    decisions: int = 0


def sensor_for(scenario: Scenario) -> SensorConfig:
    """SPEC 3 sensor constants with the scenario's occlusion toggle (weather comes per tick);
    with the scenario's noise off, clean detectors: every vehicle is detected (p = 1)."""
    if not getattr(scenario.disturbances, "noise", True):
        return SensorConfig(p_min=1.0, p_max=1.0, occlusion=False)
    return SensorConfig(occlusion=bool(scenario.disturbances.occlusion))


@runtime_checkable
class Wiring(Protocol):
    """What the driver needs of a scenario's wiring. Shapes: G decided rows, W batch rows, L the
    lights a simulation decides at once (1: the junction)."""

    key: tuple  # what the compiled decision depends on (it caches one per key)
    start: dict[str, Any]  # the light options of `SumoPool.start` / `launch`
    initial_logged: np.ndarray  # () or (L,): the action logged before a run's first decision
    lights: int  # light-decisions per simulation and tick

    def init(self, params: Any) -> Any:
        """One simulation's controller state (the driver vmaps it over the W rows)."""
        ...

    def one(self, params: Any, state: Any, meas: Any, root: Any, tick: Any) -> tuple:
        """One simulation's decision, traced under jit and vmap: (state, action, trace,
        observed count) from its `measure` row, root key and 1-based tick."""
        ...

    def measure(self, sub: TickBatch) -> Any:
        """The decided rows' (G,)-leading inputs of `one` (numpy leaves)."""
        ...

    def no_commands(self, rows: int) -> np.ndarray:
        """(rows, L) codes that leave every light alone."""
        ...

    def commands(
        self, action: np.ndarray, valid: np.ndarray, logged: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray]:
        """(the pool's (G, L) codes, which lights are set) for the decided actions."""
        ...

    def record(
        self, sub: TickBatch, action: np.ndarray, trace: Any, observed: np.ndarray, set_mask: Any
    ) -> dict[str, np.ndarray]:
        """The decided rows' tick log entries, (G, ...) per key."""
        ...

    def output(
        self, seed: int, summary: RunSummary | RunFailure, logged: dict[str, np.ndarray]
    ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """(a finished run's metrics, its tick columns) from its logged ticks."""
        ...


def wiring_for(pool: SumoPool, controller: Controller, params: Any, sensor: SensorConfig) -> Wiring:
    """The paper junction's wiring, or a network's when the pool runs a network scenario."""
    if getattr(pool, "plans", None) is not None:
        from closedloop.network import NetworkWiring

        return NetworkWiring(pool, controller, params, sensor)
    return JunctionWiring(pool, controller, params, sensor)


_DECIDE: dict[tuple, Any] = {}  # wiring key -> its jitted decision: one per controller and sensor
_COMPILED: set[tuple] = set()  # (wiring key, batch size) already called once (compiled)


def _decide_fn(wiring: Wiring) -> Any:
    """jit(vmap(wiring.one)) over the decided rows: `decide(params, state, meas, roots, ticks,
    rows, valid)` steps the G distinct batch rows `rows` of the (W,)-leading `state` and `roots`;
    `meas` and `ticks` are those rows' (G,) inputs, `valid` (G,) marks fresh ticks (the other
    rows keep their state). Cached by `wiring.key`; one compilation per G."""
    if wiring.key not in _DECIDE:
        _DECIDE[wiring.key] = _jitted(wiring.one)
    return _DECIDE[wiring.key]


def _jitted(one) -> Any:
    batched = jax.vmap(one, in_axes=(None, 0, 0, 0, 0))

    def decide(params, state, meas, roots, ticks, rows, valid):
        sub = jax.tree.map(lambda x: x[rows], state)
        new, action, trace, obs = batched(params, sub, meas, roots[rows], ticks)
        new = _where_rows(valid, new, sub)
        state = jax.tree.map(lambda x, y: x.at[rows].set(y), state, new)
        return state, action, trace, obs

    return jax.jit(decide)


def stream_runs(
    pool: SumoPool,
    controller: Controller,
    params: Any,
    seeds: Sequence[int],
    sensor: SensorConfig,
    *,
    min_ready: int | None = None,
) -> Iterator[RunOutput]:
    """Runs every seed to the end in `pool.workers` batch rows and yields each run as it ends.

    A row whose run ends starts the next seed at once (its controller state, key and logged
    action are reset), so the rows never wait for a whole chunk. `min_ready=None` steps the
    running rows in lockstep; `min_ready=k` decides as soon as k rows have a fresh tick while
    the others keep stepping (SumoPool.tick). Each run's decisions depend only on its seed and its
    own ticks, so the outputs are the same either way.
    """
    w = pool.workers
    wiring = wiring_for(pool, controller, params, sensor)
    feeder = RowFeeder(pool, seeds, **wiring.start)
    if not seeds:
        return
    owner = feeder.owner
    fresh_state = jax.vmap(lambda _: wiring.init(params))(jnp.arange(w))
    state = fresh_state
    pad = feeder.first[-1]
    roots_of = np.asarray([s if s is not None else pad for s in owner], dtype=np.uint32)
    roots = _root_keys(roots_of)
    decide = _decide_fn(wiring)
    batch = pool.start(feeder.first, batch_size=w, **wiring.start)
    logged = np.broadcast_to(wiring.initial_logged, (w, *np.shape(wiring.initial_logged))).copy()
    log = TickLog(w)
    sizes = _decision_sizes(w, min_ready)
    lights = wiring.lights
    spent, made = np.zeros(w), np.zeros(w, np.int64)  # per row: decision seconds, decisions
    while True:
        ended, launched = feeder.turn_over(batch)
        for r, seed, summary, _ in ended:
            metrics, ticks = wiring.output(seed, summary, log.take(r))
            yield RunOutput(int(seed), summary, metrics, ticks, float(spent[r]), int(made[r]))
            spent[r], made[r] = 0.0, 0
        if feeder.finished:
            return
        if launched:  # the new runs' rows start from the controller's initial state
            reset = np.zeros(w, bool)
            reset[launched] = True
            state = _reset_rows(reset, fresh_state, state)
            roots_of[reset] = [owner[r] for r in launched]
            roots = _root_keys(roots_of)
            logged[reset] = wiring.initial_logged
        fresh = np.flatnonzero(batch.valid)
        commands = wiring.no_commands(w)
        if fresh.size:
            # decide the fresh rows only, padded with other rows (masked) to a compiled size
            g = next(s for s in sizes if s >= fresh.size)
            rows = np.concatenate([fresh, np.flatnonzero(~batch.valid)[: g - fresh.size]])
            valid = np.arange(g) < fresh.size
            sub = type(batch)(*(a[rows] for a in batch))
            began = time.perf_counter()
            state, action, trace, obs = decide(
                params, state, wiring.measure(sub), roots, sub.tick, rows, valid
            )
            action, trace, obs = jax.device_get((action, trace, obs))
            if (wiring.key, g) in _COMPILED:  # the first call of a size is mostly compilation
                spent[fresh] += (time.perf_counter() - began) / fresh.size
                made[fresh] += lights
            _COMPILED.add((wiring.key, g))
            action = action.astype(np.int32)
            commands[rows], set_mask = wiring.commands(action, valid, logged[rows])
            logged[fresh] = action[: fresh.size]
            log.append(wiring.record(sub, action, trace, obs, set_mask), fresh)
        batch = pool.tick(commands, min_ready=min_ready)


def _decision_sizes(w: int, min_ready: int | None) -> list[int]:
    """The batch sizes a decision is padded to (one compilation each): W in lockstep; else
    min_ready, twice that, ... and W."""
    if min_ready is None or min_ready >= w:
        return [w]
    sizes, s = [], max(1, int(min_ready))
    while s < w:
        sizes.append(s)
        s *= 2
    return [*sizes, w]


# The per-launch updates, jitted: eager, each was a few dispatches per leaf (~0.5 ms per launch).
_root_keys = jax.jit(jax.vmap(jax.random.key))  # (W,) seeds -> the runs' root keys


def _where_rows(mask: Any, new: Any, old: Any) -> Any:
    """Rows of pytree `new` where `mask` (B,), rows of `old` elsewhere."""
    m = jnp.asarray(mask)

    def pick(a, b):
        return jnp.where(m.reshape(m.shape + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(pick, new, old)


_reset_rows = jax.jit(_where_rows)  # the launched rows back to the controller's initial state


def run_chunk(
    pool: SumoPool,
    controller: Controller,
    params: Any,
    seeds: Sequence[int],
    sensor: SensorConfig,
    **options: Any,
) -> list[RunOutput]:
    """`stream_runs` collected (`options`: its keyword options, `min_ready`): one output per seed,
    in the order of `seeds`."""
    runs = stream_runs(pool, controller, params, seeds, sensor, **options)
    outs = {o.seed: o for o in runs}
    return [outs[int(s)] for s in seeds]
