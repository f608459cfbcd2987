"""SPEC 3 sensor channel against closed forms."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from traffic_control.sensor import SensorConfig, detection_probability, observe, tick_key
from traffic_control.types import Measurement

DRAWS = 40_000
OCCLUSION = np.array([0.50, 0.30, 0.15, 0.05])
OCC_MEAN = float(OCCLUSION @ np.arange(4))
OCC_VAR = float(OCCLUSION @ np.arange(4) ** 2 - OCC_MEAN**2)


def _measurement(count, heavy, bus=(0, 0), weather=False):
    return Measurement(
        time=jnp.asarray(0.0),
        count=jnp.asarray(count),
        heavy=jnp.asarray(heavy),
        bus=jnp.asarray(bus),
        co2=jnp.asarray([1234.5, 6789.0]),
        idle=jnp.zeros(2),
        weather=jnp.asarray(weather),
    )


@functools.cache
def _sampler(cfg):
    # one compilation per config, shared by the tests that use it
    return jax.jit(jax.vmap(lambda k, m: observe(k, m, cfg), in_axes=(0, None)))


def _draw(m, cfg, n=DRAWS, seed=0):
    keys = jax.random.split(jax.random.key(seed), n)
    return np.asarray(_sampler(cfg)(keys, m).count)


def _p(n, weather):
    return float(np.clip(0.8**weather * (1 - max(1, n - 1) / 200), 0.05, 1.0))


@pytest.mark.parametrize(
    ("count", "weather"), [((0, 1), False), ((2, 40), False), ((17, 60), True)]
)
def test_detection_probability__closed_form(count, weather):
    p = detection_probability(jnp.asarray(count), jnp.asarray(weather), SensorConfig())
    np.testing.assert_allclose(p, [_p(n, int(weather)) for n in count], rtol=1e-12)


def test_detection_probability__clipped_at_p_min():
    p = detection_probability(jnp.asarray([300, 500]), jnp.asarray(True), SensorConfig())
    np.testing.assert_allclose(p, [0.05, 0.05])


@pytest.mark.parametrize("weather", [False, True])
def test_observe__binomial_mean_and_variance(weather):
    counts = (12, 45)
    m = _measurement(counts, (3, 5), weather=weather)
    draws = _draw(m, SensorConfig(occlusion=False))
    for d, n in enumerate(counts):
        p = _p(n, int(weather))
        mean, var = n * p, n * p * (1 - p)
        assert abs(draws[:, d].mean() - mean) < 5 * np.sqrt(var / DRAWS) + 1e-9
        assert abs(draws[:, d].var() - var) < 0.05 * var + 1e-9
        assert draws[:, d].min() >= 0 and draws[:, d].max() <= n


def test_observe__occlusion_distribution():
    # N = 40 with K = 5 heavy: occlusion applies; detection p = 1 - 39/200.
    n, k = 40, 5
    m = _measurement((n, n), (k, 0))
    on = _draw(m, SensorConfig(occlusion=True), seed=1)
    p = _p(n, 0)
    mean = n * p - k * OCC_MEAN
    var = n * p * (1 - p) + k * OCC_VAR
    assert abs(on[:, 0].mean() - mean) < 5 * np.sqrt(var / DRAWS)
    assert abs(on[:, 0].var() - var) < 0.05 * var
    # K = 0 in EW: no occlusion there.
    assert abs(on[:, 1].mean() - n * p) < 5 * np.sqrt(n * p * (1 - p) / DRAWS)


def test_observe__occlusion_sum_law_exact_when_detection_is_certain():
    # p_min = p_max = 1: detection is exact, so n - obs is the occlusion sum (floored).
    n, k = 30, 2
    cfg = SensorConfig(occlusion=True, p_min=1.0, p_max=1.0)
    draws = _draw(_measurement((n, n), (k, k)), cfg, seed=2)
    hidden = n - draws[:, 0]
    # law of the sum of 2 iid draws from {0..3}: the convolution.
    law = np.convolve(OCCLUSION, OCCLUSION)
    freq = np.bincount(hidden, minlength=law.size) / hidden.size
    np.testing.assert_allclose(freq, law, atol=0.01)


def test_observe__occlusion_needs_count_at_least_three_times_heavy():
    cfg = SensorConfig(occlusion=True, p_min=1.0, p_max=1.0)
    # N = 8 < 3 K = 9: no occlusion; N = 9 = 3 K: occlusion applies.
    draws = _draw(_measurement((8, 9), (3, 3)), cfg, n=4000)
    assert (draws[:, 0] == 8).all()
    assert (draws[:, 1] < 9).any()


def test_observe__floor_at_zero():
    cfg = SensorConfig(occlusion=True, occlusion_probs=(0.0, 0.0, 0.0, 1.0), p_min=1.0)
    draws = _draw(_measurement((3, 6), (1, 2)), cfg, n=200)
    assert (draws == 0).all()


def test_observe__occlusion_toggle_off_ignores_heavy():
    cfg = SensorConfig(occlusion=False, p_min=1.0, p_max=1.0)
    draws = _draw(_measurement((30, 30), (5, 5)), cfg, n=100)
    assert (draws == 30).all()


def test_observe__exact_fields_pass_through_and_dtype():
    m = _measurement((10, 20), (1, 1), bus=(1, 0))
    obs = observe(jax.random.key(3), m, SensorConfig(occlusion=True))
    np.testing.assert_array_equal(obs.co2, m.co2)
    np.testing.assert_array_equal(obs.bus, m.bus)
    assert obs.count.dtype == m.count.dtype and obs.count.shape == (2,)


def test_observe__same_tick_key_same_draw_different_tick_different():
    m = _measurement((40, 40), (4, 4))
    cfg = SensorConfig(occlusion=True)
    root = jax.random.key(7)
    a = observe(tick_key(root, 5), m, cfg).count
    b = observe(tick_key(root, 5), m, cfg).count
    np.testing.assert_array_equal(a, b)
    ticks = np.stack([observe(tick_key(root, t), m, cfg).count for t in range(20)])
    assert len({tuple(r) for r in ticks}) > 1


def test_observe__jit_equals_no_jit():
    m = _measurement((25, 7), (3, 1))
    cfg = SensorConfig(occlusion=True)
    key = jax.random.key(11)
    jitted = jax.jit(observe, static_argnums=2)
    np.testing.assert_array_equal(observe(key, m, cfg).count, jitted(key, m, cfg).count)


@settings(max_examples=20, deadline=None)
@given(st.integers(0, 80), st.integers(0, 80), st.integers(0, 20), st.booleans())
def test_observe__count_within_bounds(n_ns, n_ew, k, weather):
    m = _measurement((n_ns, n_ew), (min(k, n_ns), min(k, n_ew)), weather=weather)
    obs = observe(jax.random.key(n_ns * 131 + n_ew), m, SensorConfig(occlusion=True))
    assert (np.asarray(obs.count) >= 0).all()
    assert (np.asarray(obs.count) <= np.array([n_ns, n_ew])).all()


def test_observe__bad_shapes_name_field():
    m = _measurement((1, 2), (0, 0))._replace(heavy=jnp.zeros(3))
    with pytest.raises(ValueError, match=r"measurement\.heavy"):
        observe(jax.random.key(0), m, SensorConfig())


def test_sensor_config__validates():
    with pytest.raises(ValueError, match="occlusion_probs"):
        SensorConfig(occlusion_probs=(0.5, 0.6))
    with pytest.raises(ValueError, match="nu"):
        SensorConfig(nu=0.0)
    assert dataclasses.replace(SensorConfig(), occlusion=True).occlusion
