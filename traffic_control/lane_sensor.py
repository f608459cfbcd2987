"""The paper's sensor channel (SPEC 3) applied per lane, for the network controllers.

Per lane with true queue q, approach a (count N = q + a), heavy vehicles K and the weather flag:
each vehicle is detected independently with SPEC 3's p (computed from the lane's N), so
q' ~ Binomial(q, p), a' ~ Binomial(a, p); with occlusion (K > 0 and N >= 3 K) the hidden vehicles
(K iid draws from {0, 1, 2, 3}) come off the approaching vehicles first, then the queue; the
detected count is q' + a'. Outbound queues are thinned with the p of their own count. Waits, speeds,
buses and the current phase pass through exactly (as CO2 and buses do in SPEC 3). With
``noise=False`` (RESCO's clean detectors) the observation is the measurement.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from traffic_control.network import LaneObs
from traffic_control.sensor import SensorConfig, _categorical_sum, detection_probability

Array = jax.Array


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
    q = jnp.clip(jax.random.binomial(k_queue, queue, p, dtype=dtype), 0.0, queue)
    a = jnp.clip(jax.random.binomial(k_approach, approach, p, dtype=dtype), 0.0, approach)
    if cfg.occlusion:
        k = jnp.asarray(heavy).astype(dtype)
        hidden = _categorical_sum(k_hide, k, cfg.occlusion_probs)
        hidden = jnp.where((k > 0) & (queue + approach >= cfg.occlusion_ratio * k), hidden, 0.0)
        from_approach = jnp.minimum(hidden, a)
        a = a - from_approach
        q = jnp.maximum(q - (hidden - from_approach), 0.0)
    out = jnp.asarray(obs.out_queue).astype(dtype)
    p_out = detection_probability(out, weather, cfg)
    o = jnp.clip(jax.random.binomial(k_out, out, p_out, dtype=dtype), 0.0, out)

    def like(x, ref):
        return jnp.round(x).astype(jnp.asarray(ref).dtype)

    return obs._replace(
        queue=like(q, obs.queue),
        approach=like(a, obs.approach),
        count=like(q + a, obs.count),
        out_queue=like(o, obs.out_queue),
    )
