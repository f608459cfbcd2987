"""The driver: SUMO worker pool -> sensor channel -> batched controller -> lights.

A plain Python loop over pool batches (STYLE "The data flow"). Per batch, the rows with a fresh
tick go to JAX as numpy arrays, the sensor channel draws the noisy counts with keys derived from
(seed, tick), the controller's `step` runs vmapped over those rows (params shared, `in_axes=None`)
in one jitted call, padded to a fixed size so it compiles once per size, and the decided actions
go back to the pool as SUMO phase indices. Rows whose runs have ended, or that are still stepping
(streaming, `min_ready`), keep their state; a row whose run ends starts the next seed at once.
"""

from __future__ import annotations

import functools
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.traffic.controller import Controller
from aifjax.traffic.sensor import SensorConfig, observe, tick_keys
from aifjax.traffic.types import Measurement
from closedloop.metrics import run_metrics
from closedloop.traces import PHASE_OF_ACTION
from sumo_bridge import (
    RowFeeder,
    RunFailure,
    RunSummary,
    Scenario,
    SumoPool,
    TickBatch,
    action_phases,
)

TICK_FIELDS = ("time", "count", "heavy", "bus", "idle", "co2", "phase_shown", "weather", "pending")


@dataclass(frozen=True)
class RunOutput:
    """One finished (or failed) run: its summary, its paper metrics and its per-tick records."""

    seed: int
    summary: RunSummary | RunFailure
    metrics: dict[str, float]  # SPEC 4; empty for a failed run
    ticks: dict[str, np.ndarray]  # columns over the run's T decision ticks


def measurement_of(batch: TickBatch) -> Measurement:
    """The pool's numpy batch as a (B,)-leading `Measurement` pytree of numpy leaves (a jitted
    call takes them as they are: no eager conversion per leaf and tick)."""
    return Measurement(
        time=batch.time,
        count=batch.count,
        heavy=batch.heavy,
        bus=batch.bus,
        co2=batch.co2,
        idle=batch.idle,
        weather=batch.weather,
    )


def sensor_for(scenario: Scenario) -> SensorConfig:
    """SPEC 3 sensor constants with the scenario's occlusion toggle (weather comes per tick)."""
    return SensorConfig(occlusion=bool(scenario.disturbances.occlusion))


@functools.lru_cache(maxsize=32)
def _decide_fn(controller: Controller, sensor: SensorConfig):
    """jit(vmap(sensor + controller.step)) for one controller and sensor configuration.

    `decide(params, state, meas, roots, ticks, rows, valid)` steps the G distinct batch rows
    `rows` of the (W,)-leading `state` and `roots`; `meas` and `ticks` are those rows' (G,)
    inputs, `valid` (G,) marks fresh ticks (the other rows keep their state). One compilation
    per G."""

    def one(params, state, meas, root, tick):
        sensor_key, controller_key = tick_keys(root, tick)
        obs = observe(sensor_key, meas, sensor)
        new_state, action, trace = controller.step(controller_key, params, state, obs)
        return new_state, action, trace, obs

    batched = jax.vmap(one, in_axes=(None, 0, 0, 0, 0))

    def decide(params, state, meas, roots, ticks, rows, valid):
        sub = jax.tree.map(lambda x: x[rows], state)
        new, action, trace, obs = batched(params, sub, meas, roots[rows], ticks)
        new = _where_rows(valid, new, sub)
        state = jax.tree.map(lambda x, y: x.at[rows].set(y), state, new)
        return state, action, trace, obs

    return jax.jit(decide)


def _columns(name: str, arr: np.ndarray) -> dict[str, np.ndarray]:
    """(T, ...) -> columns over T: `name` for scalars, `name_<i>[_<j>...]` per element else."""
    if arr.ndim == 1:
        return {name: arr}
    flat = arr.reshape(arr.shape[0], -1)
    return {
        f"{name}_" + "_".join(map(str, idx)): flat[:, j]
        for j, idx in enumerate(np.ndindex(*arr.shape[1:]))
    }


class _TickLog:
    """Each batch row's decision records so far, in per-key buffers (W, capacity, ...): a decision
    writes its fresh rows with one assignment per key, a finished run's ticks are a slice."""

    def __init__(self, rows: int, capacity: int = 512):
        self.rows, self.capacity = rows, capacity
        self.n = np.zeros(rows, np.int64)  # ticks logged per row
        self.buffers: dict[str, np.ndarray] = {}

    def append(self, record: dict[str, np.ndarray], fresh: np.ndarray) -> None:
        """Log `record` (each value (G, ...), its first len(fresh) entries the rows `fresh`)."""
        at = self.n[fresh]
        if at.size and at.max() >= self.capacity:
            self.capacity *= 2
            self.buffers = {k: _grown(b, self.capacity) for k, b in self.buffers.items()}
        for key, value in record.items():
            buf = self.buffers.get(key)
            if buf is None:
                value = np.asarray(value)
                buf = np.zeros((self.rows, self.capacity, *value.shape[1:]), value.dtype)
                self.buffers[key] = buf
            buf[fresh, at] = value[: fresh.size]
        self.n[fresh] += 1

    def take(self, row: int) -> dict[str, np.ndarray]:
        """The row's ticks (T, ...) per key; the row starts empty again."""
        n, self.n[row] = int(self.n[row]), 0
        return {k: b[row, :n].copy() for k, b in self.buffers.items()}


def _grown(buf: np.ndarray, capacity: int) -> np.ndarray:
    out = np.zeros((buf.shape[0], capacity, *buf.shape[2:]), buf.dtype)
    out[:, : buf.shape[1]] = buf
    return out


def _run_columns(logged: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One run's ticks (T, ...) per key as columns (T,): `<key>_ns` / `<key>_ew` for the per
    direction measurements, `_columns` for the rest."""
    out: dict[str, np.ndarray] = {}
    if not len(logged.get("tick", ())):
        return out
    for key, arr in logged.items():
        if key in ("count", "heavy", "bus", "idle", "co2", "observed"):
            out[f"{key}_ns"], out[f"{key}_ew"] = arr[:, 0], arr[:, 1]
        else:
            out.update(_columns(key, arr))
    return out


def _output(
    seed: int, summary: RunSummary | RunFailure, logged: dict[str, np.ndarray]
) -> RunOutput:
    ticks = _run_columns(logged)
    metrics: dict[str, float] = {}
    if not summary.failed and len(ticks.get("tick", ())):
        metrics = run_metrics(
            idle=np.stack([ticks["idle_ns"], ticks["idle_ew"]], axis=1),
            co2=np.stack([ticks["co2_ns"], ticks["co2_ew"]], axis=1),
            bus=np.stack([ticks["bus_ns"], ticks["bus_ew"]], axis=1),
            phase=ticks["phase"],
        )
    return RunOutput(int(seed), summary, metrics, ticks)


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
    light = dict(
        initial_phase=int(pool.scenario.signal.action_phases[controller.initial_action]),
        initial_duration=controller.initial_duration,
    )
    feeder = RowFeeder(pool, seeds, **light)
    if not seeds:
        return
    owner = feeder.owner
    fresh_state = jax.vmap(lambda _: controller.init(params))(jnp.arange(w))
    state = fresh_state
    pad = feeder.first[-1]
    roots_of = np.asarray([s if s is not None else pad for s in owner], dtype=np.uint32)
    roots = _root_keys(roots_of)
    decide = _decide_fn(controller, sensor)
    batch = pool.start(feeder.first, batch_size=w, **light)
    logged = np.full(w, controller.initial_action, dtype=np.int32)
    log = _TickLog(w)
    table = np.asarray(PHASE_OF_ACTION, np.int32)
    sizes = _decision_sizes(w, min_ready)
    while True:
        ended, launched = feeder.turn_over(batch)
        for r, seed, summary, _ in ended:
            yield _output(seed, summary, log.take(r))
        if feeder.finished:
            return
        if launched:  # the new runs' rows start from the controller's initial state
            reset = np.zeros(w, bool)
            reset[launched] = True
            state = _reset_rows(reset, fresh_state, state)
            roots_of[reset] = [owner[r] for r in launched]
            roots = _root_keys(roots_of)
            logged[reset] = controller.initial_action
        fresh = np.flatnonzero(batch.valid)
        phases = np.full(w, -1, dtype=np.int32)
        if fresh.size:
            # decide the fresh rows only, padded with other rows (masked) to a compiled size
            g = next(s for s in sizes if s >= fresh.size)
            rows = np.concatenate([fresh, np.flatnonzero(~batch.valid)[: g - fresh.size]])
            valid = np.arange(g) < fresh.size
            sub = TickBatch(*(a[rows] for a in batch))
            state, action, trace, obs = decide(
                params, state, measurement_of(sub), roots, sub.tick, rows, valid
            )
            action, trace, observed = jax.device_get((action, trace, obs.count))
            action = action.astype(np.int32)
            if controller.light_policy == "every_tick":
                set_mask = valid
            else:
                set_mask = valid & (action != logged[rows])
            logged[fresh] = action[: fresh.size]
            record = {f: getattr(sub, f) for f in ("tick", *TICK_FIELDS)}
            record.update(
                observed=observed,
                action=action,
                phase=table[action],  # SPEC 6.2 codes
                light_set=set_mask,
            )
            record.update({f"trace_{k}": v for k, v in trace._asdict().items()})
            log.append(record, fresh)
            phases[rows] = action_phases(pool.scenario, action, set_mask)
        batch = pool.tick(phases, min_ready=min_ready)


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
    *,
    min_ready: int | None = None,
) -> list[RunOutput]:
    """`stream_runs` collected: one output per seed, in the order of `seeds`."""
    runs = stream_runs(pool, controller, params, seeds, sensor, min_ready=min_ready)
    outs = {o.seed: o for o in runs}
    return [outs[int(s)] for s in seeds]
