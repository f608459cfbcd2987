"""The lockstep driver: SUMO worker pool -> sensor channel -> batched controller -> lights.

A plain Python loop over decision ticks (STYLE "The data flow"). Per tick, the pool's numpy batch
of true measurements goes to JAX, the sensor channel draws the noisy counts with keys derived from
(seed, tick), the controller's `step` runs vmapped over the batch (params shared, `in_axes=None`)
in one jitted call, and the decided actions go back to the pool as SUMO phase indices. Rows whose
runs have ended keep their state (masked), so every tick has the same shapes and compiles once.
"""

from __future__ import annotations

import functools
from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.traffic.controller import Controller
from aifjax.traffic.sensor import SensorConfig, observe, tick_keys
from aifjax.traffic.types import Measurement
from benchmarks.common import PHASE_OF_ACTION
from benchmarks.metrics import run_metrics
from sumo_bridge.pool import SumoPool, action_phases
from sumo_bridge.scenario import Scenario
from sumo_bridge.types import RunFailure, RunSummary, TickBatch

# SPEC 5: the published rule-based runner starts the EW green with 10 s left; the others set the
# phase and leave SUMO's 42 s duration.
INITIAL_DURATION_S = {"rule_based": 10.0, "rule_based_fixed": 10.0}

TICK_FIELDS = ("time", "count", "heavy", "bus", "idle", "co2", "phase_shown", "weather", "pending")


@dataclass(frozen=True)
class RunOutput:
    """One finished (or failed) run: its summary, its paper metrics and its per-tick records."""

    seed: int
    summary: RunSummary | RunFailure
    metrics: dict[str, float]  # SPEC 4; empty for a failed run
    ticks: dict[str, np.ndarray]  # columns over the run's T decision ticks


def measurement_of(batch: TickBatch) -> Measurement:
    """The pool's numpy batch as a (B,)-leading `Measurement` pytree."""
    return Measurement(
        time=jnp.asarray(batch.time),
        count=jnp.asarray(batch.count),
        heavy=jnp.asarray(batch.heavy),
        bus=jnp.asarray(batch.bus),
        co2=jnp.asarray(batch.co2),
        idle=jnp.asarray(batch.idle),
        weather=jnp.asarray(batch.weather),
    )


def sensor_for(scenario: Scenario) -> SensorConfig:
    """SPEC 3 sensor constants with the scenario's occlusion toggle (weather comes per tick)."""
    return SensorConfig(occlusion=bool(scenario.disturbances.occlusion))


@functools.lru_cache(maxsize=32)
def _decide_fn(controller: Controller, sensor: SensorConfig):
    """jit(vmap(sensor + controller.step)) for one controller and sensor configuration."""

    def one(params, state, meas, root, tick):
        sensor_key, controller_key = tick_keys(root, tick)
        obs = observe(sensor_key, meas, sensor)
        new_state, action, trace = controller.step(params, state, obs, controller_key)
        return new_state, action, trace, obs

    batched = jax.vmap(one, in_axes=(None, 0, 0, 0, 0))

    def decide(params, state, meas, roots, ticks, valid):
        new_state, action, trace, obs = batched(params, state, meas, roots, ticks)

        def keep(new, old):
            mask = valid.reshape(valid.shape + (1,) * (new.ndim - 1))
            return jnp.where(mask, new, old)

        return jax.tree.map(keep, new_state, state), action, trace, obs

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


def _tick_columns(stacked: dict[str, np.ndarray], row: int) -> dict[str, np.ndarray]:
    """The valid ticks of batch row `row` as columns (T_row,), from stacked (T, B, ...) arrays."""
    if not stacked:
        return {}
    valid = stacked["valid"][:, row]
    out: dict[str, np.ndarray] = {}
    for key, arr in stacked.items():
        if key == "valid":
            continue
        arr = arr[valid, row]
        if key in ("count", "heavy", "bus", "idle", "co2", "observed"):
            out[f"{key}_ns"], out[f"{key}_ew"] = arr[:, 0], arr[:, 1]
        else:
            out.update(_columns(key, arr))
    return out


def run_chunk(
    pool: SumoPool,
    controller: Controller,
    params: Any,
    seeds: Sequence[int],
    sensor: SensorConfig,
) -> list[RunOutput]:
    """Runs `seeds` (at most `pool.workers`) to the end in lockstep and returns one output each."""
    w = pool.workers
    if not 1 <= len(seeds) <= w:
        raise ValueError(f"seeds: a chunk holds 1 to {w} seeds, got {len(seeds)}")
    padded = list(seeds) + [seeds[-1]] * (w - len(seeds))  # padding rows are done from the start
    roots = jax.vmap(jax.random.key)(jnp.asarray(padded, dtype=jnp.uint32))
    state = jax.vmap(lambda _: controller.init(params))(jnp.arange(w))
    decide = _decide_fn(controller, sensor)
    batch = pool.start(
        list(seeds),
        batch_size=w,
        initial_phase=int(pool.scenario.signal.action_phases[controller.initial_action]),
        initial_duration=INITIAL_DURATION_S.get(controller.name),
    )
    logged = np.full(w, controller.initial_action, dtype=np.int32)
    per_tick: list[dict[str, np.ndarray]] = []  # whole-batch arrays; split per row at the end
    while not batch.done.all():
        valid = batch.valid.copy()
        state, action, trace, obs = decide(
            params, state, measurement_of(batch), roots, jnp.asarray(batch.tick), valid
        )
        action, trace, observed = jax.device_get((action, trace, obs.count))
        action = action.astype(np.int32)
        if controller.light_policy == "every_tick":
            set_mask = valid
        else:
            set_mask = valid & (action != logged)
        logged = np.where(valid, action, logged)
        record = {f: getattr(batch, f) for f in ("tick", *TICK_FIELDS)}
        record.update(
            valid=valid,
            observed=observed,
            action=action,
            phase=np.asarray(PHASE_OF_ACTION, np.int32)[action],  # SPEC 6.2 codes
            light_set=set_mask,
        )
        record.update({f"trace_{k}": v for k, v in trace._asdict().items()})
        per_tick.append(record)
        batch = pool.tick(action_phases(pool.scenario, action, set_mask))
    stacked = {k: np.stack([t[k] for t in per_tick]) for k in per_tick[0]} if per_tick else {}
    outputs = []
    for r, summary in enumerate(pool.summaries()[: len(seeds)]):
        ticks = _tick_columns(stacked, r)
        metrics: dict[str, float] = {}
        if not summary.failed and len(ticks.get("tick", ())):
            metrics = run_metrics(
                idle=np.stack([ticks["idle_ns"], ticks["idle_ew"]], axis=1),
                co2=np.stack([ticks["co2_ns"], ticks["co2_ew"]], axis=1),
                bus=np.stack([ticks["bus_ns"], ticks["bus_ew"]], axis=1),
                phase=ticks["phase"],
            )
        outputs.append(RunOutput(int(seeds[r]), summary, metrics, ticks))
    return outputs
