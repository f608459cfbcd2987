"""The sensor channel (SPEC 3): binomial detection, occlusion by heavy vehicles, floor at 0.

Per direction d, with N_d true vehicles, K_d heavy vehicles (buses + trucks), weather flag w:

    p_d = clip(nu^w (1 - alpha max(1, N_d - 1)), p_min, p_max)
    n_d ~ Binomial(N_d, p_d)                                  (on in every scenario)
    if occlusion and K_d > 0 and N_d >= 3 K_d:
        n_d -= sum of K_d iid draws from {0, 1, 2, 3} w.p. occlusion_probs
    n_d = max(n_d, 0)

Only the count is noisy; CO2 and the bus count pass through exactly. The sum of K iid categorical
draws is drawn exactly through its multinomial counts (a chain of binomials), so there is no static
bound on K. Keys: the driver makes the run's root key ``jax.random.key(seed)`` and passes the
sensor half of ``tick_keys(root, tick)`` here (tick = the 1-based decision index), so every
controller given the same seed and the same traffic sees the same draws.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from traffic_control.types import Measurement, Observation

Array = jax.Array


@dataclasses.dataclass(frozen=True)
class SensorConfig:
    """Constants of SPEC 3 (structure: closed over, not traced)."""

    alpha: float = 1.0 / 200.0
    nu: float = 0.8
    p_min: float = 0.05
    p_max: float = 1.0
    occlusion: bool = False
    occlusion_probs: tuple[float, ...] = (0.50, 0.30, 0.15, 0.05)  # P(hide 0, 1, 2, 3)
    occlusion_ratio: int = 3  # occlusion applies only when N >= ratio * K

    def __post_init__(self) -> None:
        if not 0.0 <= self.alpha:
            raise ValueError(f"SensorConfig.alpha must be >= 0, got {self.alpha}")
        if not 0.0 < self.nu <= 1.0:
            raise ValueError(f"SensorConfig.nu must be in (0, 1], got {self.nu}")
        if not 0.0 <= self.p_min <= self.p_max <= 1.0:
            raise ValueError(
                f"SensorConfig: need 0 <= p_min <= p_max <= 1, got {self.p_min}, {self.p_max}"
            )
        probs = self.occlusion_probs
        if len(probs) < 2 or any(p < 0 for p in probs) or abs(sum(probs) - 1.0) > 1e-9:
            raise ValueError(
                f"SensorConfig.occlusion_probs must be >= 2 non-negative numbers summing to 1, "
                f"got {probs}"
            )


def tick_key(seed_key: Array, tick: int | Array) -> Array:
    """The key of decision ``tick`` of the run whose root key is ``seed_key`` (fold_in)."""
    return jax.random.fold_in(seed_key, tick)


def tick_keys(seed_key: Array, tick: int | Array) -> tuple[Array, Array]:
    """(sensor key, controller key) of decision ``tick``: ``split(tick_key(seed_key, tick))``.

    The sensor key depends on (seed, tick) alone, so every controller (and DQN training) given the
    same seed and the same traffic sees the same noise draws."""
    sensor_key, controller_key = jax.random.split(tick_key(seed_key, tick))
    return sensor_key, controller_key


def detection_probability(count: Array, weather: Array, cfg: SensorConfig) -> Array:
    """(D,) p_d of SPEC 3."""
    n = jnp.asarray(count).astype(jnp.result_type(float))
    base = 1.0 - cfg.alpha * jnp.maximum(1.0, n - 1.0)
    p = jnp.where(jnp.asarray(weather, bool), cfg.nu, 1.0) * base
    return jnp.clip(p, cfg.p_min, cfg.p_max)


def _categorical_sum(key: Array, k: Array, probs: tuple[float, ...]) -> Array:
    """Sum of k iid draws of a value v in {0, ..., V-1} w.p. probs[v]: sum_v v * c_v where
    (c_0, ..., c_{V-1}) ~ Multinomial(k, probs), drawn as a chain of conditional binomials."""
    dtype = jnp.result_type(float)
    remaining = jnp.asarray(k).astype(dtype)
    left = 1.0
    total = jnp.zeros_like(remaining)
    keys = jax.random.split(key, len(probs) - 1)
    for v, p in enumerate(probs[:-1]):
        q = min(max(p / left, 0.0), 1.0) if left > 0 else 0.0
        c = jax.random.binomial(keys[v], remaining, jnp.full_like(remaining, q), dtype=dtype)
        c = jnp.minimum(c, remaining)
        total = total + v * c
        remaining = remaining - c
        left -= p
    return total + (len(probs) - 1) * remaining


def observe(key: Array, measurement: Measurement, cfg: SensorConfig) -> Observation:
    """SPEC 3 for one tick of one simulation. Returns counts with the dtype of the true counts."""
    count = jnp.asarray(measurement.count)
    heavy = jnp.asarray(measurement.heavy)
    for field, value in (("count", count), ("heavy", heavy), ("bus", measurement.bus)):
        if jnp.shape(value) != (2,):
            raise ValueError(
                f"observe: measurement.{field} must have shape (2,), got {jnp.shape(value)}"
            )
    if jnp.shape(measurement.weather) != ():
        raise ValueError(
            f"observe: measurement.weather must be a scalar, got {jnp.shape(measurement.weather)}"
        )
    dtype = jnp.result_type(float)
    detect_key, occlusion_key = jax.random.split(key)
    n = count.astype(dtype)
    p = detection_probability(count, measurement.weather, cfg)
    detected = jax.random.binomial(detect_key, n, p, dtype=dtype)
    detected = jnp.clip(detected, 0.0, n)  # binomial samplers may overshoot by rounding
    if cfg.occlusion:
        k = heavy.astype(dtype)
        hidden = _categorical_sum(occlusion_key, k, cfg.occlusion_probs)
        applies = (k > 0) & (n >= cfg.occlusion_ratio * k)
        detected = jnp.maximum(detected - jnp.where(applies, hidden, 0.0), 0.0)
    return Observation(
        count=jnp.round(detected).astype(count.dtype),
        co2=jnp.asarray(measurement.co2),
        bus=jnp.asarray(measurement.bus),
    )
