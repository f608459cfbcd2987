"""Log-space filtering: oracle against numpy, zero-probability states, properties."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import aifjax as ax
from aifjax.filtering import (
    log_infer_states,
    log_predict,
    log_predict_factor,
    log_update,
    predict,
    predict_all_actions,
    predict_factor,
    update,
)
from tests.aifjax.randmodels import (
    SIZES,
    np_mvn_logpdf,
    np_update,
    rand_stochastic,
    random_gaussian_model,
)

_update = jax.jit(update)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("s", SIZES)
def test_update__matches_numpy_bayes(s, dtype):
    rng = np.random.default_rng(s)
    prior = rand_stochastic(rng, (s,), zeros=True)
    ll = rng.normal(scale=5.0, size=(s,))
    got = update(jnp.asarray(prior, dtype), jnp.asarray(ll, dtype))
    assert got.shape == (s,) and got.dtype == dtype
    tol = 1e-5 if dtype == np.float32 else 1e-12
    np.testing.assert_allclose(got, np_update(prior, ll), atol=tol)


def test_update__zero_prior_states_stay_zero_without_nan():
    prior = jnp.array([0.0, 0.7, 0.0, 0.3])
    ll = jnp.array([-np.inf, -1.0, 3.0, -2000.0])  # huge log-lik range, -inf on a zero state
    post = _update(prior, ll)
    assert not np.any(np.isnan(post))
    np.testing.assert_array_equal(np.asarray(post)[[0, 2]], 0.0)
    np.testing.assert_allclose(post.sum(), 1.0)
    np.testing.assert_allclose(post[1], 1.0)  # e^-1 vs e^-2000


def test_update__impossible_observation_returns_prior():
    prior = jnp.array([0.0, 0.6, 0.4])
    ll = jnp.array([0.0, -np.inf, -np.inf])  # only the zero-prior state could emit it
    post = _update(prior, ll)
    np.testing.assert_allclose(post, prior)


def test_log_update__normalised_in_log_space():
    lp = jnp.log(jnp.array([0.2, 0.0, 0.8]))
    out = log_update(lp, jnp.array([1.0, 5.0, -1.0]))
    assert out[1] == -np.inf
    np.testing.assert_allclose(jax.scipy.special.logsumexp(out), 0.0, atol=1e-12)


@pytest.mark.parametrize("s", SIZES)
def test_predict__matches_matmul_and_log_predict(s):
    rng = np.random.default_rng(10 + s)
    b = rand_stochastic(rng, (s,), zeros=True)
    trans = rand_stochastic(rng, (s, s), zeros=True)
    np.testing.assert_allclose(predict_factor(jnp.asarray(b), jnp.asarray(trans)), b @ trans)
    with np.errstate(divide="ignore"):
        got = np.exp(log_predict_factor(jnp.log(jnp.asarray(b)), jnp.asarray(trans)))
    np.testing.assert_allclose(got, b @ trans, atol=1e-12)


def test_infer_states_and_predict__match_numpy_per_factor():
    rng = np.random.default_rng(4)
    model, raw = random_gaussian_model(rng, f=2, s=5, o=3, a=3)
    prior = rand_stochastic(rng, (2, 5))
    x = rng.normal(size=(2, 3))
    post = jax.jit(ax.infer_states)(model, prior, x)
    for f in range(2):
        want = np_update(prior[f], np_mvn_logpdf(raw["means"][f], raw["covs"][f], x[f]))
        np.testing.assert_allclose(post[f], want, atol=1e-12)
    for a in range(3):
        got = predict(model, post, a)
        want = np.stack([post[f] @ raw["transitions"][f, a] for f in range(2)])
        np.testing.assert_allclose(got, want, atol=1e-12)
    np.testing.assert_allclose(
        predict_all_actions(model, post)[2], predict(model, post, 2), atol=1e-14
    )


def test_log_infer_states_and_log_predict__match_numpy_and_the_probability_forms():
    rng = np.random.default_rng(7)
    model, raw = random_gaussian_model(rng, f=2, s=5, o=3, a=3)
    prior = rand_stochastic(rng, (2, 5), zeros=True)
    x = rng.normal(size=(2, 3))
    with np.errstate(divide="ignore"):
        log_prior = jnp.log(jnp.asarray(prior))
    log_post = jax.jit(log_infer_states)(model, log_prior, x)
    for f in range(2):
        want = np_update(prior[f], np_mvn_logpdf(raw["means"][f], raw["covs"][f], x[f]))
        np.testing.assert_allclose(np.exp(log_post[f]), want, atol=1e-12)
        assert np.all(np.isneginf(log_post[f][prior[f] == 0]))  # zero states stay -inf
    np.testing.assert_allclose(np.exp(log_post), ax.infer_states(model, prior, x), atol=1e-12)
    for a in range(3):
        got = jax.jit(log_predict)(model, log_post, a)
        want = np.stack([np.exp(log_post[f]) @ raw["transitions"][f, a] for f in range(2)])
        np.testing.assert_allclose(np.exp(got), want, atol=1e-12)


def test_log_infer_states__jit_equals_eager_and_vmap_equals_loop():
    rng = np.random.default_rng(8)
    model, _ = random_gaussian_model(rng, f=2, s=4, o=2, a=2)
    log_priors = jnp.log(jnp.asarray(rand_stochastic(rng, (5, 2, 4))))
    xs = jnp.asarray(rng.normal(size=(5, 2, 2)))
    batched = jax.jit(jax.vmap(log_infer_states, in_axes=(None, 0, 0)))(model, log_priors, xs)
    for i in range(5):
        eager = log_infer_states(model, log_priors[i], xs[i])
        np.testing.assert_allclose(batched[i], eager, rtol=1e-12, atol=1e-12)
        np.testing.assert_allclose(
            jax.jit(log_infer_states)(model, log_priors[i], xs[i]), eager, rtol=1e-12, atol=1e-12
        )


_prob = st.lists(st.floats(0.0, 1.0), min_size=4, max_size=4).filter(lambda x: sum(x) > 1e-3)
_ll = st.lists(st.floats(-50.0, 50.0), min_size=4, max_size=4)


@settings(max_examples=25, deadline=None)
@given(_prob, _ll)
def test_update__stays_normalised(p, ll):
    prior = np.asarray(p) / np.sum(p)
    post = _update(jnp.asarray(prior), jnp.asarray(ll))
    assert np.all(post >= 0)
    np.testing.assert_allclose(post.sum(), 1.0, atol=1e-12)
    np.testing.assert_array_equal(np.asarray(post)[prior == 0], 0.0)


@settings(max_examples=25, deadline=None)
@given(_prob, _ll, _ll)
def test_update__order_invariant(p, ll1, ll2):
    prior = jnp.asarray(np.asarray(p) / np.sum(p))
    a = _update(_update(prior, jnp.asarray(ll1)), jnp.asarray(ll2))
    b = _update(_update(prior, jnp.asarray(ll2)), jnp.asarray(ll1))
    np.testing.assert_allclose(a, b, atol=1e-10)
