"""The per-lane sensor channel: exact when off or when p = 1, binomial thinning otherwise."""

import jax
import numpy as np

from traffic_control.network import LaneObs
from traffic_control.sensor import SensorConfig, observe_lanes

KEY = jax.random.key(3)


def _obs(queue, approach, out=(4,)):
    queue, approach = np.asarray(queue, np.int32), np.asarray(approach, np.int32)
    n = queue.size
    return LaneObs(
        phase=np.int32(1),
        count=queue + approach,
        queue=queue,
        approach=approach,
        wait=np.arange(n, dtype=float),
        speed=np.ones(n),
        bus=np.zeros(n, np.int32),
        out_queue=np.asarray(out, np.int32),
    )


def test_observe_lanes__off_or_certain_detection_is_the_measurement():
    obs = _obs([3, 0, 7], [2, 5, 0])
    heavy = np.zeros(3, np.int32)
    same = observe_lanes(KEY, obs, heavy, np.bool_(False), SensorConfig(), noise=False)
    assert same is obs
    exact = observe_lanes(KEY, obs, heavy, np.bool_(False), SensorConfig(alpha=0.0))
    for a, b in zip(exact, obs, strict=True):
        np.testing.assert_array_equal(a, b)
        assert np.asarray(a).dtype == np.asarray(b).dtype


def test_observe_lanes__thinning_has_the_binomial_mean_and_count_is_queue_plus_approach():
    obs = _obs([40, 10], [20, 0], out=(30,))
    cfg = SensorConfig()  # p = 1 - (N - 1)/200, no weather
    keys = jax.random.split(KEY, 3000)
    fn = jax.jit(jax.vmap(lambda k: observe_lanes(k, obs, np.zeros(2, np.int32), False, cfg)))
    got = fn(keys)
    p = 1 - (np.array([60, 10]) - 1) / 200
    np.testing.assert_allclose(np.mean(got.queue, axis=0), [40, 10] * p, rtol=0.01)
    np.testing.assert_allclose(np.mean(got.out_queue), 30 * (1 - 29 / 200), rtol=0.01)
    np.testing.assert_array_equal(got.count, got.queue + got.approach)
    assert (np.asarray(got.queue) <= [40, 10]).all() and (np.asarray(got.approach) <= [20, 0]).all()
    np.testing.assert_array_equal(got.wait[0], obs.wait)  # waits pass through


def test_observe_lanes__occlusion_hides_vehicles_behind_heavy_ones():
    obs = _obs([10], [10])
    cfg = SensorConfig(alpha=0.0, occlusion=True)
    keys = jax.random.split(KEY, 2000)
    fn = jax.jit(jax.vmap(lambda k: observe_lanes(k, obs, np.array([4], np.int32), False, cfg)))
    got = np.asarray(fn(keys).count)[:, 0]
    expected_hidden = 4 * (0 * 0.5 + 1 * 0.3 + 2 * 0.15 + 3 * 0.05)
    np.testing.assert_allclose(got.mean(), 20 - expected_hidden, atol=0.1)
