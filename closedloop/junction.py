"""The driver's wiring for the paper's junction (a `closedloop.driver.Wiring`): its one light's
lanes are the directions, SPEC 3's sensor, one decision per simulation, SUMO phase codes, the
SPEC 4 metrics."""

from __future__ import annotations

from typing import Any

import numpy as np

from closedloop.metrics import run_metrics
from closedloop.ticklog import columns, light_mask, with_trace
from closedloop.traces import PHASE_OF_ACTION
from sumo_bridge import RunFailure, RunSummary, SumoPool, TickBatch, action_phases
from traffic_control.controller import Controller
from traffic_control.sensor import SensorConfig, observe, tick_keys
from traffic_control.types import Measurement

_DIRECTION_FIELDS = ("count", "heavy", "bus", "idle", "co2")  # the light's two lanes: (NS, EW)
_PER_DIRECTION = (*_DIRECTION_FIELDS, "observed")


def measurement_of(batch: TickBatch) -> Measurement:
    """The pool's (B,)-leading numpy batch as a `Measurement`: its light's lanes are the
    directions (numpy leaves: a jitted call takes them as they are, no eager conversion per leaf
    and tick)."""
    lanes = {f: getattr(batch, f)[:, 0] for f in _DIRECTION_FIELDS}
    return Measurement(time=batch.time, weather=batch.weather, **lanes)


class JunctionWiring:
    """One light with two actions; the controller decides each simulation once per tick."""

    lights = 1

    def __init__(self, pool: SumoPool, controller: Controller, params: Any, sensor: SensorConfig):
        self.pool, self.controller, self.sensor = pool, controller, sensor
        self.key = ("junction", controller, sensor)  # what the compiled decision depends on
        self.start = dict(
            initial_phase=int(pool.scenario.signal.action_phases[controller.initial_action]),
            initial_duration=controller.initial_duration,
        )
        self.initial_logged = np.int32(controller.initial_action)
        self.table = np.asarray(PHASE_OF_ACTION, np.int32)

    def init(self, params: Any) -> Any:
        return self.controller.init(params)

    def one(self, params, state, meas: Measurement, root, tick):
        """One simulation's decision: sensor draws, then the controller's step."""
        sensor_key, controller_key = tick_keys(root, tick)
        obs = observe(sensor_key, meas, self.sensor)
        new_state, action, trace = self.controller.step(controller_key, params, state, obs)
        return new_state, action, trace, obs.count

    def measure(self, sub: TickBatch) -> Measurement:
        return measurement_of(sub)

    def no_commands(self, rows: int) -> np.ndarray:
        return np.full((rows, 1), -1, dtype=np.int32)

    def commands(self, action: np.ndarray, valid: np.ndarray, logged: np.ndarray):
        """(SUMO phase per row, (G, 1), -1 = leave; which rows' light is set)."""
        set_mask = light_mask(self.controller.light_policy, action, valid, logged)
        return action_phases(self.pool.scenario, action, set_mask), set_mask

    def record(self, sub: TickBatch, action, trace, observed, set_mask) -> dict[str, np.ndarray]:
        record = {"tick": sub.tick, "time": sub.time}
        record.update({f: getattr(sub, f)[:, 0] for f in _DIRECTION_FIELDS})
        record.update(phase_shown=sub.phase[:, 0], weather=sub.weather, pending=sub.pending)
        record.update(
            observed=observed,
            action=action,
            phase=self.table[action],  # SPEC 6.2 codes
            light_set=set_mask,
        )
        return with_trace(record, trace)

    def output(
        self, seed: int, summary: RunSummary | RunFailure, logged: dict[str, np.ndarray]
    ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """(SPEC 4 metrics, tick columns) of a finished run."""
        ticks = _run_columns(logged)
        metrics: dict[str, float] = {}
        if not summary.failed and len(ticks.get("tick", ())):
            metrics = run_metrics(
                idle=np.stack([ticks["idle_ns"], ticks["idle_ew"]], axis=1),
                co2=np.stack([ticks["co2_ns"], ticks["co2_ew"]], axis=1),
                bus=np.stack([ticks["bus_ns"], ticks["bus_ew"]], axis=1),
                phase=ticks["phase"],
            )
        return metrics, ticks


def _run_columns(logged: dict[str, np.ndarray]) -> dict[str, np.ndarray]:
    """One run's ticks (T, ...) per key as columns (T,): `<key>_ns` / `<key>_ew` for the per
    direction measurements, `columns` for the rest."""
    out: dict[str, np.ndarray] = {}
    if not len(logged.get("tick", ())):
        return out
    for key, arr in logged.items():
        if key in _PER_DIRECTION:
            out[f"{key}_ns"], out[f"{key}_ew"] = arr[:, 0], arr[:, 1]
        else:
            out.update(columns(key, arr))
    return out
