"""Observation models behind one interface: ``log_likelihood(obs_model, o) -> (S,)``.

Gaussian with full covariance (S means, S covariances; log-pdf via Cholesky factors computed from
the covariances at each call, so an edited model and ``jax.grad`` w.r.t. the covariances are
right) and categorical (an O x S matrix). An outcome index out of range is a ``ValueError`` on
concrete input; under ``jit`` it gives a NaN log-likelihood (never a clamped index), and
``aifjax.validation.check_observation`` names it under ``checkify``.
Shapes: S states, O observation dimensions (Gaussian) or outcomes (categorical).
"""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.linalg import solve_triangular

from aifjax import validation as v
from aifjax.types import Array, CategoricalObs, GaussianObs, ObsModel


def gaussian_obs(means: Array, covs: Array) -> GaussianObs:
    """Validate and factor a Gaussian observation model o | s=j ~ N(means[j], covs[j]).

    Args:
      means: (S, O) state-conditional means.
      covs: (S, O, O) state-conditional covariances, symmetric positive definite.

    Raises:
      ValueError: shapes disagree, values are not finite, or a covariance is not positive definite
        (value checks on concrete input; under ``jit`` see ``aifjax.validation.check_model``).
    """
    v.check_ndim("means", means, 2, "S, O")
    s, o = np.shape(means)
    v.check_shape("covs", covs, (s, o, o), "S, O, O")
    v.check_floating("means", means)
    v.check_floating("covs", covs)
    if v.is_concrete(means, covs):
        v.check_finite("means", means)
        v.check_positive_definite("covs", covs)
    means = jnp.asarray(means)
    return GaussianObs(means=means, covs=jnp.asarray(covs, dtype=means.dtype))


def cholesky_factors(covs: Array) -> tuple[Array, Array]:
    """Lower Cholesky factors L (..., O, O) of covariances and their log-determinants (...,),
    log |Sigma| = 2 sum_i log L_ii (derived on use; a non-PD covariance gives NaN)."""
    chol = jnp.linalg.cholesky(covs)
    log_det = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return chol, log_det


def categorical_obs(matrix: Array) -> CategoricalObs:
    """Validate a categorical observation model p(o | s=j) = matrix[o, j].

    Args:
      matrix: (O, S), every column a probability distribution over the O outcomes.

    Raises:
      ValueError: not 2-d, not floating, negative entries, or a column that does not sum to 1.
    """
    v.check_ndim("matrix", matrix, 2, "O, S")
    v.check_floating("matrix", matrix)
    if v.is_concrete(matrix):
        v.check_stochastic("matrix", matrix, axis=0)
    return CategoricalObs(matrix=jnp.asarray(matrix))


def mvn_log_pdf(obs: GaussianObs, o: Array) -> Array:
    """log N(o; means[j], covs[j]) for every state j, via the Cholesky factors.

    log N = -1/2 (O log 2 pi + log|Sigma_j| + ||L_j^-1 (o - mu_j)||^2).

    Args:
      obs: a ``GaussianObs`` of S states in O dimensions.
      o: (O,) one observation.

    Returns:
      (S,) log-densities.
    """
    d = obs.means.shape[-1]
    if np.shape(o) != (d,):
        raise ValueError(f"a Gaussian observation must have shape (O,) = ({d},), got {np.shape(o)}")
    chol, log_det = cholesky_factors(obs.covs)
    diff = o[None, :] - obs.means  # (S, O)
    z = jax.vmap(lambda l, r: solve_triangular(l, r, lower=True))(chol, diff)
    maha = jnp.sum(z * z, axis=-1)
    return -0.5 * (d * math.log(2.0 * math.pi) + log_det + maha)


def categorical_row(matrix: Array, o: Array) -> Array:
    """A[o, ...] of an integer outcome o (shape ()): a ``ValueError`` naming o when it is
    concrete and out of [0, O); NaN under ``jit`` (a gather that fills, never clamps)."""
    n_out = matrix.shape[0]
    if np.ndim(o) != 0:
        raise ValueError(
            f"a categorical observation must be one outcome index, shape (), got {np.shape(o)}"
        )
    if v.is_concrete(o):
        oi = np.asarray(o)
        if not np.issubdtype(oi.dtype, np.integer) or not 0 <= int(oi) < n_out:
            raise ValueError(f"categorical outcome {oi} is not an integer in [0, {n_out})")
    return jnp.take(matrix, jnp.asarray(o, jnp.int32), axis=0, mode="fill", fill_value=jnp.nan)


def log_likelihood(obs: ObsModel, o: Array) -> Array:
    """log p(o | s = j) for every state j: one interface for both observation kinds.

    Args:
      obs: ``GaussianObs`` (then ``o`` is an (O,) float vector) or ``CategoricalObs`` (then ``o``
        is an integer outcome index, shape ()).

    Returns:
      (S,) log-likelihoods; log 0 = -inf for impossible categorical outcomes.
    """
    if isinstance(obs, GaussianObs):
        return mvn_log_pdf(obs, jnp.asarray(o, dtype=obs.means.dtype))
    if isinstance(obs, CategoricalObs):
        return jnp.log(categorical_row(obs.matrix, o))
    raise TypeError(f"unknown observation model type {type(obs).__name__}")


def predictive(obs: CategoricalObs, belief: Array) -> Array:
    """Predicted outcome distribution p(o) = matrix @ belief, (O,), for a categorical model."""
    return obs.matrix @ belief


def stack_obs(models: list[ObsModel] | tuple[ObsModel, ...]) -> ObsModel:
    """Stack per-factor observation models of one kind and shape into one with a leading F axis."""
    if not models:
        raise ValueError("models must hold at least one observation model, got 0")
    kinds = {type(m) for m in models}
    if len(kinds) != 1:
        raise ValueError(f"models must all be one kind, got {sorted(k.__name__ for k in kinds)}")
    shapes = {tuple(np.shape(leaf) for leaf in m) for m in models}
    if len(shapes) != 1:
        raise ValueError(f"models must share leaf shapes, got {sorted(shapes)}")
    return jax.tree.map(lambda *xs: jnp.stack(xs), *models)
