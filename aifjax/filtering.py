"""Bayesian belief filtering over discrete states, in log space.

predict: b' = b @ B (row-vector convention, row i = from state i).
update:  log q(s | o) = log p(s) + log p(o | s) - log Z.

Zero-probability states carry log 0 = -inf through the update without producing NaN: the
normaliser is taken over the finite entries only. An observation that is impossible under every
state of nonzero prior mass (only possible with a categorical model that has zeros) carries no
usable evidence; the update then returns the prior unchanged rather than NaN.
Shapes: S states, F factors, A joint actions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jax.scipy.special import logsumexp

from aifjax.observation import log_likelihood
from aifjax.types import Array, Model


def _safe_normalise_log(z: Array, fallback: Array) -> Array:
    m = jnp.max(z)
    ok = jnp.isfinite(m)
    z = jnp.where(ok, z, fallback)
    m = jnp.max(z)
    shifted = z - jnp.where(jnp.isfinite(m), m, 0.0)
    return shifted - jnp.log(jnp.sum(jnp.exp(shifted)))


def log_normalise(log_p: Array) -> Array:
    """Normalise unnormalised log-probabilities (S,) so that logsumexp = 0; -inf stays -inf."""
    return _safe_normalise_log(log_p, log_p)


def log_update(log_prior: Array, log_lik: Array) -> Array:
    """Log-space Bayes update of one factor.

    Args:
      log_prior: (S,) log p(s), entries may be -inf.
      log_lik: (S,) log p(o | s), entries may be -inf.

    Returns:
      (S,) normalised log posterior; the normalised prior if the observation is impossible under
      every state of nonzero prior mass.
    """
    return _safe_normalise_log(log_prior + log_lik, log_prior)


def update(prior: Array, log_lik: Array) -> Array:
    """Bayes update of one factor in probability space, computed in log space.

    Args:
      prior: (S,) probabilities (zeros allowed).
      log_lik: (S,) log-likelihood of the observation per state.

    Returns:
      (S,) posterior probabilities, summing to 1, with exact zeros where the prior is zero; the
      prior itself if the observation is impossible under every state of nonzero prior mass.
    """
    z = jnp.log(prior) + log_lik
    m = jnp.max(z)
    ok = jnp.isfinite(m)
    e = jnp.exp(z - jnp.where(ok, m, 0.0))
    return jnp.where(ok, e / jnp.sum(e), prior)


def predict(belief: Array, transition: Array) -> Array:
    """One-step prediction of one factor: b @ B with B (S, S) row-stochastic (row = from)."""
    return belief @ transition


def log_predict(log_belief: Array, transition: Array) -> Array:
    """``predict`` in log space: log b'_j = logsumexp_i(log b_i + log B_ij)."""
    return logsumexp(log_belief[:, None] + jnp.log(transition), axis=0)


def predict_model(model: Model, belief: Array, action: Array) -> Array:
    """Predict every factor through joint action ``action``: (F, S) -> (F, S)."""
    return jnp.einsum("fs,fst->ft", belief, model.transitions[:, action])


def predict_all_actions(model: Model, belief: Array) -> Array:
    """Predicted beliefs under every joint action: (F, S) -> (A, F, S)."""
    return jnp.einsum("fs,fast->aft", belief, model.transitions)


def model_log_likelihood(model: Model, obs: Array) -> Array:
    """Per-factor log-likelihoods (F, S) of one observation per factor.

    Args:
      obs: (F, O) float for Gaussian factors; (F,) int outcome indices for categorical factors.
    """
    return jax.vmap(log_likelihood)(model.obs, obs)


def infer_states(model: Model, prior: Array, obs: Array) -> Array:
    """Posterior (F, S) of every factor given its prior (F, S) and its observation."""
    return jax.vmap(update)(prior, model_log_likelihood(model, obs))


def log_infer_states(model: Model, log_prior: Array, obs: Array) -> Array:
    """``infer_states`` in log space: normalised log posterior (F, S) from a log prior (F, S)."""
    return jax.vmap(log_update)(log_prior, model_log_likelihood(model, obs))


def log_predict_model(model: Model, log_belief: Array, action: Array) -> Array:
    """``predict_model`` in log space: log beliefs (F, S) through joint action ``action``."""
    return jax.vmap(log_predict)(log_belief, model.transitions[:, action])
