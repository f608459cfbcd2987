"""Epistemic value: expected information gain I(S; O) under a predicted belief q.

I(S; O) = E_{q(o)}[KL(q(s | o) || q(s))], the mutual information between the hidden state and
the observation when s ~ q and o | s ~ p(o | s).

- Categorical: exact, I = H[A q] - sum_j q_j H[A[:, j]].
- Gaussian: p(o) = sum_j q_j N(mu_j, Sigma_j) is a Gaussian mixture with no closed-form entropy.
  Kolchinsky and Tracey (2017, "Estimating Mixture Entropy with Pairwise Distances") show that for
  any pairwise divergence D, I_D(q) = -sum_i q_i log sum_j q_j exp(-D(p_i || p_j)) satisfies
  0 <= I_D <= H(q); with D = KL it is an upper bound on I(S; O) and with D = the Chernoff
  alpha-divergence (alpha = 1/2: Bhattacharyya) a lower bound. The pairwise matrix depends only on
  the model, so a planner computes it once per call from the covariances (``mi_tables``; never
  stored in the model, so it follows an edited model and ``jax.grad``) and each belief costs one
  (S, S) log-sum-exp.

Shapes: S states, O observation dimensions.
"""

from __future__ import annotations

from typing import Literal

import jax
import jax.numpy as jnp
from jax.scipy.linalg import cho_solve
from jax.scipy.special import logsumexp, xlogy

from aifjax.observation import cholesky_factors
from aifjax.types import (
    Array,
    CategoricalMITable,
    CategoricalObs,
    GaussianMITable,
    GaussianObs,
    MITable,
    ObsModel,
)

MIEstimator = Literal["kl", "bhattacharyya", "mean"]
"""Gaussian-mixture MI estimator: "kl" (upper bound), "bhattacharyya" (lower bound), or "mean"
(the average of the two pairwise estimates, a point estimate between the bounds)."""


def entropy(p: Array) -> Array:
    """Shannon entropy (nats) of a distribution over the last axis, 0 log 0 = 0."""
    return -jnp.sum(xlogy(p, p), axis=-1)


def gaussian_pairwise_kl(obs: GaussianObs) -> Array:
    """D[i, j] = KL(N_i || N_j) for all state pairs, (S, S); zero on the diagonal.

    KL = 1/2 (tr(Sigma_j^-1 Sigma_i) + (mu_j - mu_i)^T Sigma_j^-1 (mu_j - mu_i) - O
              + log|Sigma_j| - log|Sigma_i|).
    """
    d = obs.means.shape[-1]
    chol, log_det = cholesky_factors(obs.covs)

    def row(mu_i: Array, cov_i: Array, ld_i: Array) -> Array:
        def one(mu_j: Array, chol_j: Array, ld_j: Array) -> Array:
            tr = jnp.trace(cho_solve((chol_j, True), cov_i))
            diff = mu_j - mu_i
            maha = diff @ cho_solve((chol_j, True), diff)
            return 0.5 * (tr + maha - d + ld_j - ld_i)

        return jax.vmap(one)(obs.means, chol, log_det)

    kl = jax.vmap(row)(obs.means, obs.covs, log_det)
    return kl * (1.0 - jnp.eye(kl.shape[0], dtype=kl.dtype))


def gaussian_pairwise_chernoff(obs: GaussianObs, alpha: float = 0.5) -> Array:
    """D[i, j] = Chernoff alpha-divergence -log int N_i^alpha N_j^(1-alpha) do, (S, S).

    With Sigma_a = (1 - alpha) Sigma_i + alpha Sigma_j:
    D = alpha (1-alpha)/2 dmu^T Sigma_a^-1 dmu
        + 1/2 (log|Sigma_a| - (1-alpha) log|Sigma_i| - alpha log|Sigma_j|).
    alpha = 1/2 is the Bhattacharyya distance.
    """
    if not 0.0 < alpha < 1.0:
        raise ValueError(f"alpha must lie in (0, 1), got {alpha}")

    def one(mu_i: Array, cov_i: Array, ld_i: Array, mu_j: Array, cov_j: Array, ld_j: Array):
        cov_a = (1.0 - alpha) * cov_i + alpha * cov_j
        chol_a = jnp.linalg.cholesky(cov_a)
        ld_a = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol_a)))
        diff = mu_i - mu_j
        maha = diff @ cho_solve((chol_a, True), diff)
        return 0.5 * alpha * (1.0 - alpha) * maha + 0.5 * (
            ld_a - (1.0 - alpha) * ld_i - alpha * ld_j
        )

    row = jax.vmap(one, in_axes=(None, None, None, 0, 0, 0))
    full = jax.vmap(row, in_axes=(0, 0, 0, None, None, None))
    _, log_det = cholesky_factors(obs.covs)
    dmat = full(obs.means, obs.covs, log_det, obs.means, obs.covs, log_det)
    return dmat * (1.0 - jnp.eye(dmat.shape[0], dtype=dmat.dtype))


def pairwise_mixture_mi(weights: Array, divergence: Array) -> Array:
    """Pairwise-distance MI estimate -sum_i q_i log sum_j q_j exp(-D[i, j]), shape ().

    Args:
      weights: (S,) mixture weights (the predicted belief); zeros allowed.
      divergence: (S, S) pairwise divergences with a zero diagonal.
    """
    log_w = jnp.log(weights)
    inner = logsumexp(log_w[None, :] - divergence, axis=-1)  # (S,)
    # States of zero weight contribute 0; their inner term may be -inf and must not give NaN.
    return -jnp.sum(jnp.where(weights > 0, weights * inner, 0.0))


def kernel_mixture_mi(weights: Array, kernel: Array) -> Array:
    """``pairwise_mixture_mi`` from the precomputed kernel K = exp(-D): -sum_i q_i log (K q)_i.

    (K q)_i >= q_i because K has a unit diagonal, so every state of nonzero weight has a positive
    argument; this form costs one (S, S) matmul and is what the planners use.
    """
    kq = kernel @ weights
    safe = jnp.where(weights > 0, kq, 1.0)
    return -jnp.sum(jnp.where(weights > 0, weights * jnp.log(safe), 0.0))


def categorical_mi(weights: Array, matrix: Array, column_entropy: Array | None = None) -> Array:
    """Exact I(S; O) = H[A q] - sum_j q_j H[A[:, j]] for a categorical model, shape ()."""
    if column_entropy is None:
        column_entropy = entropy(matrix.T)
    return entropy(matrix @ weights) - weights @ column_entropy


def gaussian_mi_table(obs: GaussianObs, estimator: MIEstimator = "kl") -> GaussianMITable:
    """Precompute the pairwise divergence matrix of ``estimator`` for one Gaussian model.

    For "mean" the table holds -log of the average of the two kernels exp(-KL) and
    exp(-Bhattacharyya), which yields the average of the two bounds' kernels.
    """
    if estimator == "kl":
        div = gaussian_pairwise_kl(obs)
    elif estimator == "bhattacharyya":
        div = gaussian_pairwise_chernoff(obs, 0.5)
    elif estimator == "mean":
        kl = gaussian_pairwise_kl(obs)
        bh = gaussian_pairwise_chernoff(obs, 0.5)
        div = -jnp.logaddexp(-kl, -bh) + jnp.log(2.0)
    else:
        raise ValueError(f"estimator must be 'kl', 'bhattacharyya' or 'mean', got {estimator!r}")
    return GaussianMITable(divergence=div, kernel=jnp.exp(-div))


def categorical_mi_table(obs: CategoricalObs) -> CategoricalMITable:
    """Precompute the likelihood column entropies of one categorical model."""
    return CategoricalMITable(column_entropy=entropy(obs.matrix.T))


def mi_table(obs: ObsModel, estimator: MIEstimator = "kl") -> MITable:
    """The epistemic table of one observation model (``estimator`` is used for Gaussians only)."""
    if isinstance(obs, GaussianObs):
        return gaussian_mi_table(obs, estimator)
    if isinstance(obs, CategoricalObs):
        return categorical_mi_table(obs)
    raise TypeError(f"unknown observation model type {type(obs).__name__}")


def mi_tables(obs: ObsModel, estimator: MIEstimator = "kl") -> MITable:
    """``mi_table`` of every factor of a stacked observation model (leaves with a leading F axis,
    as ``Model.obs``): what a planner computes once per call and passes to ``one_step_efe``."""
    return jax.vmap(lambda o: mi_table(o, estimator))(obs)


def information_gain(obs: ObsModel, table: MITable, belief: Array) -> Array:
    """Expected information gain I(S; O) of one factor under predicted belief (S,), shape ().

    Exact for categorical models; the pairwise estimator chosen in ``table`` for Gaussians.
    """
    if isinstance(obs, CategoricalObs):
        return categorical_mi(belief, obs.matrix, table.column_entropy)
    if isinstance(obs, GaussianObs):
        return kernel_mixture_mi(belief, table.kernel)
    raise TypeError(f"unknown observation model type {type(obs).__name__}")
