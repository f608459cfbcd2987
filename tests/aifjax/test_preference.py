"""Pragmatic value: SPEC Eq. 7 closed form and the categorical expectation of log C."""

import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

import aifjax as ax
from aifjax.preference import pragmatic_value
from tests.aifjax.randmodels import SIZES, np_gauss_kl, rand_spd, rand_stochastic


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("s", SIZES)
@pytest.mark.parametrize("o", [1, 3])
def test_gaussian_log_preference__is_minus_cross_entropy(s, o, dtype):
    # E_{N_j}[log N*] = -(H[N_j] + KL(N_j || N*)), an independent route to Eq. 7.
    rng = np.random.default_rng(s + 7 * o)
    means = rng.normal(size=(s, o))
    covs = rand_spd(rng, (s,), o)
    mu_star = rng.normal(size=(o,))
    cov_star = rand_spd(rng, (), o)
    obs = ax.gaussian_obs(means.astype(dtype), covs.astype(dtype))
    got = ax.gaussian_log_preference(obs, mu_star.astype(dtype), cov_star.astype(dtype))
    assert got.shape == (s,) and got.dtype == dtype
    want = [
        -(
            multivariate_normal(means[j], covs[j]).entropy()
            + np_gauss_kl(means[j], covs[j], mu_star, cov_star)
        )
        for j in range(s)
    ]
    tol = 2e-4 if dtype == np.float32 else 1e-10
    np.testing.assert_allclose(got, want, rtol=tol, atol=tol)


def test_gaussian_log_preference__monte_carlo():
    rng = np.random.default_rng(0)
    means = rng.normal(size=(2, 2))
    covs = rand_spd(rng, (2,), 2)
    mu_star, cov_star = np.array([0.5, -0.5]), rand_spd(rng, (), 2)
    got = ax.gaussian_log_preference(ax.gaussian_obs(means, covs), mu_star, cov_star)
    for j in range(2):
        x = rng.multivariate_normal(means[j], covs[j], size=200_000)
        vals = multivariate_normal(mu_star, cov_star).logpdf(x)
        assert abs(vals.mean() - got[j]) < 5 * vals.std() / np.sqrt(x.shape[0])


def test_gaussian_log_preference__paper_scores(reference_dir):
    # SPEC 6.2 step 1: Eq. 7 with mu* = (5, 14, 0), Sigma* = SIGMAS[0], then l -= max, l /= |min|.
    params = np.load(reference_dir / "frozen_params.npz")
    obs = ax.gaussian_obs(params["MEANS"], params["SIGMAS"])
    lp = np.asarray(
        ax.gaussian_log_preference(obs, np.array([5.0, 14.0, 0.0]), params["SIGMAS"][0])
    )
    lp = lp - lp.max()
    lp = lp / abs(lp.min())
    np.testing.assert_allclose(lp, [0, -0.01220, -0.08087, -0.19058, -0.40481, -1], atol=5e-6)


def test_gaussian_log_preference__rejects_bad_preference():
    obs = ax.gaussian_obs(np.zeros((2, 2)), np.broadcast_to(np.eye(2), (2, 2, 2)).copy())
    with pytest.raises(ValueError, match=r"pref_mean must have shape"):
        ax.gaussian_log_preference(obs, np.zeros(3), np.eye(2))
    with pytest.raises(ValueError, match=r"pref_cov .* not positive definite"):
        ax.gaussian_log_preference(obs, np.zeros(2), -np.eye(2))


@pytest.mark.parametrize("s", SIZES)
def test_categorical_log_preference__brute_force(s):
    rng = np.random.default_rng(s)
    mat = np.swapaxes(rand_stochastic(rng, (s, 4), zeros=True), 0, 1)
    log_c = rng.normal(size=(4,))
    got = ax.categorical_log_preference(ax.categorical_obs(mat), log_c)
    want = [sum(mat[o, j] * log_c[o] for o in range(4)) for j in range(s)]
    np.testing.assert_allclose(got, want, atol=1e-12)


def test_categorical_log_preference__forbidden_outcome_without_nan():
    mat = np.array([[0.0, 0.5], [1.0, 0.5]])
    got = ax.categorical_log_preference(ax.categorical_obs(mat), jnp.array([-np.inf, -1.0]))
    np.testing.assert_allclose(got[0], -1.0)
    assert got[1] == -np.inf


def test_pragmatic_value__zero_belief_ignores_minus_inf():
    lp = jnp.array([-np.inf, -2.0, -1.0])
    np.testing.assert_allclose(pragmatic_value(jnp.array([0.0, 0.5, 0.5]), lp), -1.5)
