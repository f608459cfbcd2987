"""perf.efe and perf.timing: the numpy loop decides what the shipped aif_reference decides, the
ratios, the pymdp-sized categorical model, and the CPU pinning (not timing assertions)."""

import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from perf import efe
from perf.timing import pin_cpus, pinned, time_jax, time_numpy
from traffic_control import registry
from traffic_control.aif_reference import reference_preference
from traffic_control.model import transitions
from traffic_control.types import Observation


@pytest.fixture(scope="module")
def model():
    return registry.make("aif_reference")[1]


def _decide(horizon):
    controller, _ = registry.make("aif_reference", horizon=horizon)
    return controller, jax.jit(controller.step)


@pytest.mark.parametrize("horizon", [60, 500])
def test_numpy_loop__equals_the_shipped_aif_reference(model, horizon):
    nm = efe.numpy_model(model)
    controller, step = _decide(horizon)
    state = controller.init(model)
    prior = np.asarray(model.initial_belief)
    rng = np.random.default_rng(horizon)
    for _ in range(3):
        raw = [x[0] for x in efe.random_observations(rng, 1)]
        a_np, g_np = efe.numpy_reference_decision(nm, prior, *raw, horizon=horizon)
        obs = Observation(*(jnp.asarray(x) for x in raw))
        state, action, trace = step(jax.random.key(0), model, state, obs)
        np.testing.assert_allclose(trace.G, g_np, rtol=1e-9)
        assert int(action) == a_np
        prior = np.asarray(state.prior)  # the controller's carried prior into the next case


def test_numpy_model__holds_the_model_file_constants(model):
    nm = efe.numpy_model(model)
    np.testing.assert_allclose(nm.pref, reference_preference(model), rtol=1e-12)
    trans = np.asarray(transitions(model))  # (A, D, S, S)
    for d in range(2):
        np.testing.assert_array_equal(nm.trans[d, efe.GREEN], trans[d, d])
        np.testing.assert_array_equal(nm.trans[d, efe.RED], trans[1 - d, d])
    assert nm.gamma == pytest.approx(0.99) and nm.lam == pytest.approx(0.5)


def test_compute_ratios__uses_the_batch1_numpy_cost_per_decision():
    cases = [
        {"impl": "numpy", "name": "aif_reference", "batch": 1, "us_per_decision": 4e4},
        {"impl": "aifjax", "name": "aif_reference", "batch": 1, "us_per_decision": 200},
        {"impl": "aifjax", "name": "aif_reference", "batch": 64, "us_per_decision": 50},
    ]
    got = {(r["batch"]): r for r in efe.compute_ratios(cases)}
    assert got[1]["speedup"] == pytest.approx(200.0) and got[1]["met"]
    assert got[64]["speedup"] == pytest.approx(800.0) and got[64]["met"]


def test_categorical_parts__are_a_valid_model_with_the_paper_transitions(model):
    a_mat, trans, log_c, init = efe.categorical_parts(model)
    assert a_mat.shape == (2, 6, 6) and trans.shape == (2, 2, 6, 6) and log_c.shape == (2, 6)
    np.testing.assert_allclose(a_mat.sum(axis=1), 1.0)
    np.testing.assert_allclose(trans.sum(axis=-1), 1.0)
    np.testing.assert_array_equal(init, model.initial_belief)
    cat, agent, step, _ = efe.aifjax_categorical(model, depth=2)
    keys = jax.random.split(jax.random.key(0), 3)
    state = jax.tree.map(lambda x: jnp.broadcast_to(x, (3, *x.shape)), agent.init(cat))
    _, actions, g = step(keys, cat, state, jnp.zeros((3, 2), jnp.int32))
    assert actions.shape == (3,) and g.shape == (3, 4) and np.all(np.isfinite(g))


def test_timers__report_positive_medians_and_fastest():
    first, (med, fastest) = time_jax(jax.jit(lambda x: x + 1), (jnp.ones(3),), 3)
    assert first > 0 and 0 < fastest <= med
    med, fastest = time_numpy(lambda: sum(range(100)), (), 3)
    assert 0 < fastest <= med


def test_pin_cpus__sets_checks_and_restores_the_affinity():
    started = os.sched_getaffinity(0)
    try:
        assert pin_cpus("all") == started
        assert pin_cpus(str(min(started))) == {min(started)}
        assert os.sched_getaffinity(0) == {min(started)}
        with pytest.raises(SystemExit, match="not within the allowed cores"):
            pin_cpus("9999")
        with pytest.raises(SystemExit, match="expected 'one', 'all'"):
            pin_cpus("first")
    finally:
        os.sched_setaffinity(0, started)
    with pinned("one") as cpus:
        assert os.sched_getaffinity(0) == cpus == {min(started)}
    assert os.sched_getaffinity(0) == started
