"""Observation models: MVN log-pdf and categorical log-likelihood against scipy/numpy."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import aifjax as ax
from aifjax.filtering import model_log_likelihood
from aifjax.observation import stack_obs
from tests.aifjax.randmodels import SIZES, np_mvn_logpdf, rand_spd, rand_stochastic


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("s", SIZES)
@pytest.mark.parametrize("o", [1, 3])
def test_mvn_log_pdf__matches_scipy(s, o, dtype):
    rng = np.random.default_rng(s * 10 + o)
    means = rng.normal(size=(s, o))
    covs = rand_spd(rng, (s,), o)
    x = rng.normal(size=(o,))
    obs = ax.gaussian_obs(means.astype(dtype), covs.astype(dtype))
    got = ax.log_likelihood(obs, jnp.asarray(x, dtype))
    assert got.shape == (s,)
    assert got.dtype == dtype
    tol = 1e-4 if dtype == np.float32 else 1e-10
    np.testing.assert_allclose(got, np_mvn_logpdf(means, covs, x), rtol=tol, atol=tol)


def test_cholesky_factors__reproduce_the_covariances_and_log_det():
    from aifjax.observation import cholesky_factors

    rng = np.random.default_rng(0)
    covs = rand_spd(rng, (4,), 3)
    obs = ax.gaussian_obs(rng.normal(size=(4, 3)), covs)
    assert obs._fields == ("means", "covs")  # nothing derived is a leaf
    chol, log_det = cholesky_factors(obs.covs)
    np.testing.assert_allclose(chol @ np.swapaxes(chol, -1, -2), covs, atol=1e-12)
    np.testing.assert_allclose(log_det, np.linalg.slogdet(covs)[1], atol=1e-12)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
def test_categorical_log_likelihood__is_log_of_row(dtype):
    rng = np.random.default_rng(1)
    mat = np.swapaxes(rand_stochastic(rng, (5, 4), zeros=True), 0, 1).astype(dtype)  # (O=4, S=5)
    obs = ax.categorical_obs(mat)
    for o in range(4):
        got = ax.log_likelihood(obs, o)
        assert got.dtype == dtype
        with np.errstate(divide="ignore"):
            np.testing.assert_allclose(got, np.log(mat[o]), rtol=1e-6)
    assert not np.any(np.isnan(ax.log_likelihood(obs, 0)))


def test_model_log_likelihood__vmaps_over_factors():
    rng = np.random.default_rng(2)
    means = rng.normal(size=(2, 3, 2))
    covs = rand_spd(rng, (2, 3), 2)
    obs = stack_obs([ax.gaussian_obs(means[f], covs[f]) for f in range(2)])
    trans = rand_stochastic(rng, (2, 2, 3, 3))
    model = ax.make_model(obs, trans, np.zeros((2, 3)), rand_stochastic(rng, (2, 3)))
    x = rng.normal(size=(2, 2))
    got = jax.jit(model_log_likelihood)(model, x)
    want = np.stack([np_mvn_logpdf(means[f], covs[f], x[f]) for f in range(2)])
    np.testing.assert_allclose(got, want, rtol=1e-10)


def test_gaussian_obs__builds_under_jit_equal_to_eager():
    # under jit the value checks are skipped (tracers), the shape and dtype checks still run
    rng = np.random.default_rng(4)
    means, covs = rng.normal(size=(3, 2)), rand_spd(rng, (3,), 2)
    eager = ax.gaussian_obs(means, covs)
    jitted = jax.jit(ax.gaussian_obs)(means, covs)
    for e, j in zip(eager, jitted, strict=True):
        np.testing.assert_allclose(j, e, rtol=1e-12, atol=1e-12)
    with pytest.raises(ValueError, match=r"covs must have shape"):
        jax.jit(ax.gaussian_obs)(means, covs[:2])
    with pytest.raises(ValueError, match="floating-point"):
        jax.jit(ax.gaussian_obs)(np.zeros((3, 2), np.int32), covs)


def test_gaussian_obs__rejects_bad_input():
    rng = np.random.default_rng(3)
    covs = rand_spd(rng, (3,), 2)
    with pytest.raises(ValueError, match=r"covs must have shape"):
        ax.gaussian_obs(np.zeros((3, 2)), covs[:2])
    with pytest.raises(ValueError, match=r"means must have shape \(S, O\)"):
        ax.gaussian_obs(np.zeros(3), covs)
    bad = covs.copy()
    bad[1] = np.array([[1.0, 2.0], [2.0, 1.0]])  # eigenvalues 3, -1
    with pytest.raises(ValueError, match=r"covs .* not positive definite at index \(1,\)"):
        ax.gaussian_obs(np.zeros((3, 2)), bad)
    asym = covs.copy()
    asym[2, 0, 1] += 0.5
    with pytest.raises(ValueError, match=r"covs .* not symmetric at index \(2,\)"):
        ax.gaussian_obs(np.zeros((3, 2)), asym)
    with pytest.raises(ValueError, match=r"means .* non-finite"):
        ax.gaussian_obs(np.full((3, 2), np.nan), covs)


def test_categorical_obs__rejects_columns_not_summing_to_one():
    mat = np.array([[0.5, 0.2], [0.4, 0.8]])
    with pytest.raises(ValueError, match=r"matrix .* must sum to 1 along axis 0.*index \(0,\)"):
        ax.categorical_obs(mat)
    with pytest.raises(ValueError, match=r"matrix .* negative entry"):
        ax.categorical_obs(np.array([[1.5, 0.2], [-0.5, 0.8]]))


def test_stack_obs__rejects_mixed_kinds():
    g = ax.gaussian_obs(np.zeros((2, 1)), np.ones((2, 1, 1)))
    c = ax.categorical_obs(np.full((2, 2), 0.5))
    with pytest.raises(ValueError, match="one kind"):
        stack_obs([g, c])
