"""The AIF controllers' scoring on the core's hooks: load shares, the per-decision rescaling,
the load-carrying ScoreFn and the lagged continuation, against numpy loops."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aifjax as ax
from tests.aifjax.randmodels import rand_stochastic
from tests.aifjax.test_efe import _model, np_one_step
from traffic_control.aif_scoring import (
    continuation,
    lagged_choice,
    load_score_fn,
    load_shares,
    one_step_terms,
)


def np_load_greedy(raw, b, loads, state_load, first, horizon, gamma, lam, rescale):
    """The lagged greedy rollout with PV weighted by load shares carried along it."""
    comps, actions, a, prev = np.zeros(2), [], first, first
    for t in range(horizon):
        share = loads / loads.sum() if loads.sum() > 0 else np.full(len(loads), 1 / len(loads))
        pv, ev, _, q = np_one_step(raw, b, share, lam)
        if rescale:
            pv, ev = pv / abs(pv.sum()), ev / abs(ev.sum())
        g = -(pv + lam * ev)
        if t > 0:
            a = prev
        actions.append(a)
        comps += gamma**t * np.array([pv[a], ev[a]])
        b, prev = q[a], int(np.argmin(g))
        loads = b @ state_load
    return comps, np.array(actions)


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_one_step_terms__rescale_divides_by_the_sum_over_actions(kind):
    model, raw = _model(kind, 2, 5, 3, np.float64, seed=12)
    b = rand_stochastic(np.random.default_rng(13), (2, 5))
    w = np.array([0.2, 0.9])
    got, q = jax.jit(lambda m, b: one_step_terms(m, b, jnp.asarray(w), 0.5, rescale=True))(
        model, jnp.asarray(b)
    )
    pv, ev, _, want_q = np_one_step(raw, b, w, 0.5)
    pv, ev = pv / abs(pv.sum()), ev / abs(ev.sum())
    np.testing.assert_allclose(q, want_q, atol=1e-12)
    np.testing.assert_allclose(got.utility, pv, rtol=1e-10)
    np.testing.assert_allclose(got.info_gain, ev, rtol=1e-10)
    np.testing.assert_allclose(got.g, -(pv + 0.5 * ev), rtol=1e-10)


def test_one_step_terms__without_rescale_is_the_cores_one_step_efe():
    model, _ = _model("gaussian", 2, 5, 3, np.float64, seed=12)
    b = jnp.asarray(rand_stochastic(np.random.default_rng(13), (2, 5)))
    w = jnp.array([0.2, 0.9])
    got, want = one_step_terms(model, b, w, 0.5), ax.one_step_efe(model, b, w, 0.5)
    jax.tree.map(np.testing.assert_array_equal, got, want)


def test_one_step_terms__a_zero_sum_is_left_alone():
    model, _ = _model("gaussian", 1, 3, 2, np.float64, seed=5)
    model = model._replace(log_preference=jnp.zeros_like(model.log_preference))  # PV = 0
    got, _ = one_step_terms(model, model.initial, jnp.ones(1), 0.5, rescale=True)
    np.testing.assert_array_equal(got.utility, [0.0, 0.0])
    assert np.all(np.isfinite(got.info_gain))


def test_load_shares__shares_of_the_total_and_equal_at_zero_load():
    np.testing.assert_allclose(load_shares(jnp.array([1.0, 3.0])), [0.25, 0.75])
    np.testing.assert_allclose(load_shares(jnp.zeros(3)), [1 / 3] * 3)
    np.testing.assert_allclose(jax.jit(load_shares)(jnp.array([0.0, 2.0])), [0.0, 1.0])


@pytest.mark.parametrize("rescale", [False, True])
def test_load_score_fn__lagged_rollout_matches_numpy_loop(rescale):
    model, raw = _model("gaussian", 2, 5, 3, np.float64, seed=14)
    rng = np.random.default_rng(15)
    b = rand_stochastic(rng, (2, 5))
    loads, state_load = np.array([4.0, 9.0]), np.linspace(0.0, 20.0, 5)
    cfg = ax.RolloutConfig(horizon=20, discount=0.95)
    score = load_score_fn(0.5, rescale=rescale)
    params = (model, jnp.asarray(state_load), None)
    got = jax.jit(lambda m, b, x: ax.greedy_efe(score, cfg, params, b, x, 3, choose=lagged_choice))(
        model, jnp.asarray(b), jnp.asarray(loads)
    )
    for first in range(3):
        comps, actions = np_load_greedy(raw, b, loads, state_load, first, 20, 0.95, 0.5, rescale)
        np.testing.assert_array_equal(got.actions[first], actions)
        np.testing.assert_allclose(got.components.utility[first], comps[0], rtol=1e-10)
        np.testing.assert_allclose(got.components.info_gain[first], comps[1], rtol=1e-10)


def test_load_score_fn__jit_equals_eager_and_vmap_equals_loop():
    model, _ = _model("gaussian", 2, 5, 2, np.float64, seed=16)
    rng = np.random.default_rng(17)
    beliefs = jnp.asarray(rand_stochastic(rng, (4, 2, 5)))
    loads = jnp.asarray(rng.uniform(0, 10, (4, 2)))
    params = (model, jnp.linspace(0.0, 8.0, 5), None)
    score = load_score_fn(jnp.asarray(0.5), rescale=True)  # lam may be a traced model leaf
    cfg = ax.RolloutConfig(horizon=12)

    def one(b, x):
        return ax.greedy_efe(score, cfg, params, b, x, 2, choose=lagged_choice)

    batched = jax.jit(jax.vmap(one))(beliefs, loads)
    for i in range(4):
        eager = one(beliefs[i], loads[i])
        np.testing.assert_array_equal(batched.actions[i], eager.actions)
        np.testing.assert_allclose(batched.g[i], eager.g, rtol=1e-12)
        np.testing.assert_allclose(jax.jit(one)(beliefs[i], loads[i]).g, eager.g, rtol=1e-12)


def test_continuation__lagged_applies_the_previous_argmin():
    assert continuation(False) is ax.argmin_choice and continuation(True) is lagged_choice
    action, memory = lagged_choice(jnp.array([2.0, 1.0]), jnp.int32(0))
    assert (int(action), int(memory)) == (0, 1)
    action, memory = lagged_choice(jnp.array([1.0, 1.0]), jnp.int32(1))  # ties to NS (0)
    assert (int(action), int(memory)) == (1, 0)
