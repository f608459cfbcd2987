"""Pragmatic value: log preference per state and its expectation under a belief.

For a Gaussian preference N(mu*, Sigma*) over Gaussian observations o | s_j ~ N(mu_j, Sigma_j), the
expected log preference of state j is the negative cross-entropy of the two Gaussians, in closed
form by E[(o - m)^T M (o - m)] = (mu_j - m)^T M (mu_j - m) + tr(M Sigma_j) for o ~ N(mu_j, Sigma_j)
(Petersen & Pedersen, The Matrix Cookbook, 2012, Sec. 8.2):

  log P(s_j) = E_{o ~ N(mu_j, Sigma_j)}[log N(o; mu*, Sigma*)]
             = -1/2 (d log 2 pi + log|Sigma*| + tr(Sigma*^-1 Sigma_j)
                     + (mu* - mu_j)^T Sigma*^-1 (mu* - mu_j)).

For categorical observations, log P(s_j) = sum_o A[o, j] log C[o] (the expectation of log C under
the likelihood; with pymdp's convention C is already a log preference).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_solve, solve_triangular

from aifjax import validation as v
from aifjax.types import Array, CategoricalObs, GaussianObs


def gaussian_log_preference(obs: GaussianObs, pref_mean: Array, pref_cov: Array) -> Array:
    """Expected Gaussian log preference E_{o ~ N(mu_j, Sigma_j)}[log N(o; mu*, Sigma*)] of every
    state j, (S,) (the module docstring's closed form).

    Args:
      obs: Gaussian observation model (S states, O dims).
      pref_mean: (O,) preferred observation mu*.
      pref_cov: (O, O) preference covariance Sigma*, positive definite.
    """
    d = obs.means.shape[-1]
    v.check_shape("pref_mean", pref_mean, (d,), "O")
    v.check_shape("pref_cov", pref_cov, (d, d), "O, O")
    if v.is_concrete(pref_mean, pref_cov):
        v.check_finite("pref_mean", pref_mean)
        v.check_positive_definite("pref_cov", pref_cov)
    dtype = obs.means.dtype
    mu = jnp.asarray(pref_mean, dtype=dtype)
    cov = jnp.asarray(pref_cov, dtype=dtype)
    chol = jnp.linalg.cholesky(cov)
    log_det = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol)))
    # tr(Sigma*^-1 Sigma_j) for all j at once
    sol = jax.vmap(lambda c: cho_solve((chol, True), c))(obs.covs)  # (S, O, O)
    trace = jnp.trace(sol, axis1=-2, axis2=-1)
    z = solve_triangular(chol, (mu[None, :] - obs.means).T, lower=True)  # (O, S)
    maha = jnp.sum(z * z, axis=0)
    return -0.5 * (d * math.log(2.0 * math.pi) + log_det + trace + maha)


def categorical_log_preference(obs: CategoricalObs, log_c: Array) -> Array:
    """Expected log preference per state, sum_o A[o, j] log_c[o], (S,).

    ``log_c`` (O,) may hold -inf for forbidden outcomes; 0 * -inf is taken as 0.
    """
    n_out = obs.matrix.shape[0]
    v.check_shape("log_c", log_c, (n_out,), "O")
    log_c = jnp.asarray(log_c, dtype=obs.matrix.dtype)
    terms = jnp.where(obs.matrix > 0, obs.matrix * log_c[:, None], 0.0)
    return jnp.sum(terms, axis=0)


def pragmatic_value(belief: Array, log_pref: Array) -> Array:
    """E_q[log P(s)] = sum_j q_j log P(s_j) for one factor, with 0 * -inf taken as 0."""
    return jnp.sum(jnp.where(belief > 0, belief * log_pref, 0.0))
