"""The driver's wiring for a network (a `closedloop.driver.Wiring`): per-light lane measurements,
the per-lane sensor channel, every light of a simulation decided in one vmapped step, actions back
per light, RESCO's metrics.

Keys: a decision's sensor and controller keys (`tick_keys(root, tick)`) are split once per light
in light order, so light l of every controller sees the same noise for the same seed and traffic.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import numpy as np

from closedloop.ticklog import columns, light_mask, with_trace
from sumo_bridge import RunFailure, RunSummary, SumoPool, TickBatch
from traffic_control.controller import Controller
from traffic_control.network import LaneObs
from traffic_control.sensor import SensorConfig, observe_lanes, tick_keys

# RESCO's trip-level metrics (sumo_bridge.delay) as the run's metrics.
TRIP_METRICS = ("delay_mean", "trip_time_mean", "waiting_time_mean", "throughput")
TICK_FIELDS = ("tick", "time", "weather", "pending")


class LightsMeasurement(NamedTuple):
    """What the jitted decision reads of one simulation's tick (leading G rows when batched)."""

    obs: LaneObs  # (L, ...) per light
    heavy: Any  # (L, N) buses + trucks per lane (occlusion)
    weather: Any  # () bool


class NetworkWiring:
    """L lights of one map; the controller decides one light, vmapped over the lights."""

    def __init__(self, pool: SumoPool, controller: Controller, params: Any, sensor: SensorConfig):
        self.pool, self.controller, self.sensor = pool, controller, sensor
        self.lights = len(pool.plans)
        self.noise = bool(getattr(pool.scenario.disturbances, "noise", True))
        self.key = ("network", controller, sensor, self.noise, self.lights)
        self.start = dict(light_policy=controller.light_policy, detection_m=controller.detection_m)
        self.initial_logged = np.zeros(self.lights, np.int32)

    def init(self, params: Any) -> Any:
        return jax.vmap(self.controller.init)(params)

    def one(self, params, state, meas: LightsMeasurement, root, tick):
        """Every light of one simulation: per-lane sensor draws, then the controller's step."""
        sensor_key, controller_key = tick_keys(root, tick)
        sensor_keys = jax.random.split(sensor_key, self.lights)
        controller_keys = jax.random.split(controller_key, self.lights)

        def observe(key, obs, heavy):
            return observe_lanes(key, obs, heavy, meas.weather, self.sensor, self.noise)

        obs = jax.vmap(observe)(sensor_keys, meas.obs, meas.heavy)
        new, action, trace = jax.vmap(self.controller.step)(controller_keys, params, state, obs)
        return new, action, trace, obs.count.sum(axis=-1)

    def measure(self, sub: TickBatch) -> LightsMeasurement:
        obs = LaneObs(*(getattr(sub, f) for f in LaneObs._fields))  # the batch's fields
        return LightsMeasurement(obs=obs, heavy=sub.heavy, weather=sub.weather)

    def no_commands(self, rows: int) -> np.ndarray:
        return np.full((rows, self.lights), -1, dtype=np.int32)

    def commands(self, action: np.ndarray, valid: np.ndarray, logged: np.ndarray):
        """(the green per row and light, -1 = keep; which lights are set)."""
        set_mask = light_mask(self.controller.light_policy, action, valid, logged)
        return np.where(set_mask, action, -1).astype(np.int32), set_mask

    def record(self, sub: TickBatch, action, trace, observed, set_mask) -> dict[str, np.ndarray]:
        record = {f: getattr(sub, f) for f in TICK_FIELDS}
        record.update(
            action=action,
            phase=sub.phase,
            light_set=set_mask,
            observed=observed,
            queue=sub.queue.sum(axis=-1),
            idle=sub.idle.sum(axis=(1, 2)),
            co2=sub.co2.sum(axis=(1, 2)),
        )
        return with_trace(record, trace)

    def output(
        self, seed: int, summary: RunSummary | RunFailure, logged: dict[str, np.ndarray]
    ) -> tuple[dict[str, float], dict[str, np.ndarray]]:
        """(per-run metrics, tick columns): RESCO's trip metrics, switches summed over lights
        (changes of the green shown, as the bridge counts them), the paper-style idle and CO2
        summed over the lights' lanes, the number of lights and of observations."""
        ticks: dict[str, np.ndarray] = {}
        for key, arr in logged.items():
            ticks.update(columns(key, arr))
        metrics: dict[str, float] = {}
        n = len(logged.get("tick", ()))
        if summary.failed or not n:
            return metrics, ticks
        metrics = {k: float(summary.truth[k]) for k in TRIP_METRICS if k in summary.truth}
        metrics.update(
            switches=int(summary.truth.get("switches", _switches(logged["phase"]))),
            cum_idle=float(logged["idle"].sum()),
            cum_co2=float(logged["co2"].sum()),
            n_lights=self.lights,
            n_ticks=n,
        )
        return metrics, ticks


def _switches(phase: np.ndarray) -> int:
    """Changes of the green shown (T, L) between observations, ignoring -1 (not a green)."""
    count = 0
    for column in phase.T:
        greens = column[column >= 0]
        count += int(np.count_nonzero(np.diff(greens)))
    return count
