"""Bayesian belief filtering over discrete states, in log space.

predict: b' = b @ B (row-vector convention, row i = from state i).
update:  log q(s | o) = log p(s) + log p(o | s) - log Z.

Zero-probability states carry log 0 = -inf through the update without producing NaN: the
normaliser is taken over the finite entries only. An observation that is impossible under every
state of nonzero prior mass (only possible with a categorical model that has zeros) carries no
usable evidence; the update then returns the prior unchanged rather than NaN. A NaN
log-likelihood (an outcome index out of range under jit, a covariance that is not positive
definite) gives a NaN posterior: it is never mistaken for an impossible observation.

``infer_states``, ``predict``, ``free_energy`` and ``log_evidence`` take either model class: a
factorised ``Model`` here, a categorical POMDP (``aifjax.mdp.DiscreteModel``) in ``aifjax.mdp``.
Variational free energy of a belief q given an observation o and a prior p (Friston 2010; Da
Costa et al. 2020, Eq. 3): F[q] = E_q[log q(s) - log p(o, s)] = KL(q || p) - E_q[log p(o | s)]
>= -log p(o), with equality at the exact posterior.
Shapes: S states, F factors, A joint actions, O observation dimensions.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from aifjax.observation import log_likelihood
from aifjax.types import Array, CategoricalObs, Model
from aifjax.validation import is_concrete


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
    out = _safe_normalise_log(log_prior + log_lik, log_prior)
    return jnp.where(jnp.any(jnp.isnan(log_lik)), jnp.nan, out)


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
    out = jnp.where(ok, e / jnp.sum(e), prior)
    return jnp.where(jnp.any(jnp.isnan(log_lik)), jnp.nan, out)


def predict_factor(belief: Array, transition: Array) -> Array:
    """One-step prediction of one factor: b @ B with B (S, S) row-stochastic (row = from)."""
    return belief @ transition


def log_predict_factor(log_belief: Array, transition: Array) -> Array:
    """``predict_factor`` in log space: log b'_j = logsumexp_i(log b_i + log B_ij)."""
    return logsumexp(log_belief[:, None] + jnp.log(transition), axis=0)


def predict(model, belief, action: Array):
    """Predict every factor through an action: ``Model``, (F, S) and a joint action () ->
    (F, S); ``DiscreteModel``, a tuple of (S_f,) and (C,) actions -> ``aifjax.mdp.predict``."""
    if not isinstance(model, Model):
        from aifjax import mdp  # the other model class (imported here: mdp is the larger module)

        return mdp.predict(model, belief, action)
    return jnp.einsum("fs,fst->ft", belief, model.transitions[:, action])


def predict_all_actions(model: Model, belief: Array) -> Array:
    """Predicted beliefs under every joint action: (F, S) -> (A, F, S)."""
    return jnp.einsum("fs,fast->aft", belief, model.transitions)


def model_log_likelihood(model: Model, obs: Array) -> Array:
    """Per-factor log-likelihoods (F, S) of one observation per factor.

    Args:
      obs: (F, O) float for Gaussian factors; (F,) int outcome indices for categorical factors.

    Raises:
      ValueError: ``obs`` has the wrong shape, or (concrete) a categorical outcome out of range.
    """
    f = model.transitions.shape[0]
    want = (f,) if isinstance(model.obs, CategoricalObs) else (f, model.obs.means.shape[-1])
    if np.shape(obs) != want:
        kind = "(F,) outcome indices" if len(want) == 1 else "(F, O)"
        raise ValueError(f"obs must have shape {kind} = {want}, got shape {np.shape(obs)}")
    if isinstance(model.obs, CategoricalObs) and is_concrete(obs):
        o, n = np.asarray(obs), model.obs.matrix.shape[-2]
        bad = ~np.isin(o, np.arange(n))
        if np.any(bad):
            i = int(np.argmax(bad))
            raise ValueError(f"obs[{i}] = {o[i]} is not a categorical outcome in [0, {n})")
    return jax.vmap(log_likelihood)(model.obs, obs)


def infer_states(model, prior, obs, *, num_iter: int = 16):
    """Posterior beliefs given the prior and one observation.

    ``Model``: (F, S) posterior of every factor from its prior (F, S) and observation (exact
    Bayes per factor; ``num_iter`` unused). ``DiscreteModel``: ``aifjax.mdp.infer_states``
    (exact for one factor, mean-field fixed-point iteration of ``num_iter`` sweeps otherwise).
    """
    if not isinstance(model, Model):
        from aifjax import mdp

        return mdp.infer_states(model, prior, obs, num_iter)
    return jax.vmap(update)(prior, model_log_likelihood(model, obs))


def log_evidence(model, prior, obs):
    """log p(o) = log sum_s p(o | s) p(s) under the prior, shape () (summed over the
    independent factors of a ``Model``; ``aifjax.mdp.log_evidence`` for a ``DiscreteModel``)."""
    if not isinstance(model, Model):
        from aifjax import mdp

        return mdp.log_evidence(model, prior, obs)
    ll = model_log_likelihood(model, obs)
    return jnp.sum(logsumexp(jnp.log(prior) + ll, axis=-1))


def free_energy(model, belief, prior, obs):
    """Variational free energy F[q] = KL(q || prior) - E_q[log p(o | s)], shape () (the module
    docstring); >= -log_evidence, equal at the exact posterior. ``Model``: belief and prior
    (F, S), summed over factors; ``DiscreteModel``: ``aifjax.mdp.free_energy`` (mean field)."""
    if not isinstance(model, Model):
        from aifjax import mdp

        return mdp.free_energy(model, belief, prior, obs)
    ll = model_log_likelihood(model, obs)
    pos = belief > 0
    kl = jnp.where(pos, belief * (jnp.log(jnp.where(pos, belief, 1.0)) - jnp.log(prior)), 0.0)
    accuracy = jnp.where(pos, belief * ll, 0.0)
    return jnp.sum(kl) - jnp.sum(accuracy)


def log_infer_states(model: Model, log_prior: Array, obs: Array) -> Array:
    """``infer_states`` in log space: normalised log posterior (F, S) from a log prior (F, S)."""
    return jax.vmap(log_update)(log_prior, model_log_likelihood(model, obs))


def log_predict(model: Model, log_belief: Array, action: Array) -> Array:
    """``predict`` in log space: log beliefs (F, S) of a ``Model`` through a joint action."""
    return jax.vmap(log_predict_factor)(log_belief, model.transitions[:, action])
