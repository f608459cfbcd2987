"""The paper's sensor channel on an environment's ticks (traffic_control.sensor, JAX).

Imported only when the disturbances ask for noise (S1-S4): sumo_bridge imports no JAX at module
import, and workers never import this module. Keys as the sweep's driver draws them
(closedloop.network): the run's root key `jax.random.key(seed)`, the sensor half of
`tick_keys(root, tick)`, split once per light in light order, so an agent sees the noise a sweep
controller would see for the same seed and traffic (JAX's float64 setting being the same).
"""

from __future__ import annotations

from typing import Any

import numpy as np

_DRAWS: dict[tuple[int, bool], Any] = {}  # (lights, occlusion) -> the jitted draw, shared


def _draw(lights: int, occlusion: bool) -> Any:
    """The jitted draw of every light's noisy lane counts (compiled once per shape)."""
    key = (lights, occlusion)
    if key not in _DRAWS:
        import jax

        from traffic_control.sensor import SensorConfig, observe_lanes, tick_keys

        cfg = SensorConfig(occlusion=occlusion)

        def draw(root, tick, obs, heavy, weather):
            keys = jax.random.split(tick_keys(root, tick)[0], lights)
            return jax.vmap(lambda k, o, h: observe_lanes(k, o, h, weather, cfg, True))(
                keys, obs, heavy
            )

        _DRAWS[key] = jax.jit(draw)
    return _DRAWS[key]


class Sensing:
    """Noisy (queue, approach, count, out_queue) of every light of one simulation at one tick."""

    def __init__(self, scenario: Any, lights: int):
        import jax

        from traffic_control.network import LaneObs

        self._jax = jax
        self._draw = _draw(lights, bool(scenario.disturbances.occlusion))
        self._obs = LaneObs

    def __call__(self, seed: int, tick: int, fields: dict[str, np.ndarray]) -> dict[str, Any]:
        """`fields`: one row of the pool's batch (L, ...) arrays; the noisy counts as numpy."""
        jax = self._jax
        obs = self._obs(**{f: fields[f] for f in self._obs._fields})
        noisy = self._draw(jax.random.key(seed), tick, obs, fields["heavy"], fields["weather"])
        fields_out = ("queue", "approach", "count", "out_queue")
        return {f: np.asarray(getattr(noisy, f)) for f in fields_out}


class JunctionSensing:
    """The junction's noisy direction counts (traffic_control.sensor.observe, SPEC 3)."""

    def __init__(self, scenario: Any):
        import jax

        from traffic_control.sensor import SensorConfig, observe, tick_keys
        from traffic_control.types import Measurement

        cfg = SensorConfig(occlusion=bool(scenario.disturbances.occlusion))
        self._jax, self._measurement = jax, Measurement
        self._draw = jax.jit(lambda root, tick, m: observe(tick_keys(root, tick)[0], m, cfg).count)

    def __call__(self, seed: int, batch: Any) -> np.ndarray:
        m = self._measurement(
            time=batch.time[0], count=batch.count[0, 0], heavy=batch.heavy[0, 0],
            bus=batch.bus[0, 0], co2=batch.co2[0, 0], idle=batch.idle[0, 0],
            weather=batch.weather[0],
        )  # fmt: skip
        return np.asarray(self._draw(self._jax.random.key(seed), int(batch.tick[0]), m))
