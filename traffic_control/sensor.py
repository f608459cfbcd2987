"""The sensor channel (SPEC 3): binomial detection, occlusion by heavy vehicles, floor at 0; for
the paper's junction per direction (`observe`), for a network's light per lane (`observe_lanes`).

Per direction d, with N_d true vehicles, K_d heavy vehicles (buses + trucks), weather flag w:

    p_d = clip(nu^w (1 - alpha max(1, N_d - 1)), p_min, p_max)
    n_d ~ Binomial(N_d, p_d)                                  (on in every scenario)
    if occlusion and K_d > 0 and N_d >= 3 K_d:
        n_d -= sum of K_d iid draws from {0, 1, 2, 3} w.p. occlusion_probs
    n_d = max(n_d, 0)

Only the count is noisy; CO2 and the bus count pass through exactly. The sum of K iid categorical
draws is drawn exactly through its multinomial counts (a chain of binomials), so there is no static
bound on K.

Per lane (a network's light) with true queue q, approach a (count N = q + a), heavy vehicles K and
the weather flag: each vehicle is detected independently with the same p (computed from the
lane's N), so q' ~ Binomial(q, p), a' ~ Binomial(a, p); with occlusion (the same rule and draw)
the hidden vehicles come off the approaching vehicles first, then the queue; the detected count is
q' + a'. Outbound queues are thinned with the p of their own count. Waits, speeds, buses and the
current phase pass through exactly (as CO2 and buses do per direction). With ``noise=False``
(RESCO's clean detectors) the observation is the measurement.

Keys: the driver makes the run's root key ``jax.random.key(seed)`` and passes the
sensor half of ``tick_keys(root, tick)`` here (tick = the 1-based decision index), so every
controller given the same seed and the same traffic sees the same draws.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from traffic_control.network import LaneObs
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


def thin(key: Array, n: Array, p: Array) -> Array:
    """Binomial(n, p) detections of n true vehicles (floats), within [0, n]."""
    # binomial samplers may overshoot by rounding
    return jnp.clip(jax.random.binomial(key, n, p, dtype=n.dtype), 0.0, n)


def hidden(key: Array, heavy: Array, n: Array, cfg: SensorConfig) -> Array:
    """The vehicles hidden behind K heavy ones among N (floats): the sum of K iid draws from
    {0, 1, ...} w.p. `occlusion_probs` where K > 0 and N >= ratio K, else 0."""
    draws = _categorical_sum(key, heavy, cfg.occlusion_probs)
    return jnp.where((heavy > 0) & (n >= cfg.occlusion_ratio * heavy), draws, 0.0)


def _like(x: Array, ref: Array) -> Array:
    return jnp.round(x).astype(jnp.asarray(ref).dtype)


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
    detected = thin(detect_key, n, p)
    if cfg.occlusion:
        hide = hidden(occlusion_key, heavy.astype(dtype), n, cfg)
        detected = jnp.maximum(detected - hide, 0.0)
    return Observation(
        count=_like(detected, count),
        co2=jnp.asarray(measurement.co2),
        bus=jnp.asarray(measurement.bus),
    )


def observe_lanes(
    key: Array,
    obs: LaneObs,
    heavy: Array,  # (N,) buses + trucks detected per lane
    weather: Array,  # () bool
    cfg: SensorConfig,
    noise: bool = True,
) -> LaneObs:
    """The noisy lane observation of one light at one tick (counts keep their dtype)."""
    if not noise:
        return obs
    dtype = jnp.result_type(float)
    k_queue, k_approach, k_out, k_hide = jax.random.split(key, 4)
    queue = jnp.asarray(obs.queue).astype(dtype)
    approach = jnp.asarray(obs.approach).astype(dtype)
    p = detection_probability(queue + approach, weather, cfg)
    q = thin(k_queue, queue, p)
    a = thin(k_approach, approach, p)
    if cfg.occlusion:
        hide = hidden(k_hide, jnp.asarray(heavy).astype(dtype), queue + approach, cfg)
        from_approach = jnp.minimum(hide, a)
        a = a - from_approach
        q = jnp.maximum(q - (hide - from_approach), 0.0)
    out = jnp.asarray(obs.out_queue).astype(dtype)
    o = thin(k_out, out, detection_probability(out, weather, cfg))
    return obs._replace(
        queue=_like(q, obs.queue),
        approach=_like(a, obs.approach),
        count=_like(q + a, obs.count),
        out_queue=_like(o, obs.out_queue),
    )
