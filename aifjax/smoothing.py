"""Smoothing over a short window: q(s_t | o_{1:T}) and pairwise q(s_t, s_{t+1} | o_{1:T}).

For each factor of a ``Model`` (the factors are independent), the forward pass is the log-space
filter of ``aifjax.filtering`` (alpha_t = q(s_t | o_{1:t})); the backward pass is the
Rauch-Tung-Striebel form for discrete states:

  xi_t(i, j) = alpha_t(i) B_{a_t}(i, j) gamma_{t+1}(j) / (alpha_t B_{a_t})(j),
  gamma_t(i) = sum_j xi_t(i, j),   gamma_T = alpha_T,

with B row-stochastic (row = from). The pairwise posteriors xi are what Dirichlet learning of the
transitions uses over a window (``learn_transitions_smoothed``), where the filtered pair
q_{t-1} q_t^T of the online update is a mean-field approximation.

Shapes: T window length, F factors, S states, A joint actions.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.filtering import model_log_likelihood, update
from aifjax.types import Array, Model


class Smoothed(NamedTuple):
    """A window's filtered and smoothed marginals and pairwise posteriors (``smooth``)."""

    filtered: Array  # (T, F, S) q(s_t | o_{1:t})
    marginals: Array  # (T, F, S) q(s_t | o_{1:T})
    pairs: Array  # (T-1, F, S, S) q(s_t = i, s_{t+1} = j | o_{1:T})


def window_log_lik(model: Model, prior: Array, obs: Array, actions: Array) -> Array:
    """Each step's log-likelihood per factor and state (T, F, S) of a window of T observations
    and its T-1 actions, after checking their shapes against ``prior`` (F, S)."""
    t_len = np.shape(obs)[0]
    if np.shape(actions) != (t_len - 1,):
        raise ValueError(
            f"actions must have shape (T-1,) = ({t_len - 1},), got shape {np.shape(actions)}"
        )
    if np.shape(prior) != np.shape(model.initial):
        raise ValueError(
            f"prior must have shape (F, S) = {np.shape(model.initial)}, got shape {np.shape(prior)}"
        )
    return jax.vmap(lambda o: model_log_likelihood(model, o))(obs)


def smooth(model: Model, prior: Array, obs: Array, actions: Array) -> Smoothed:
    """Filter forward and smooth backward over a window.

    Args:
      model: the generative model (its transitions and observation models).
      prior: (F, S) belief before the first observation.
      obs: (T, F, O) Gaussian or (T, F) categorical observations, one per step.
      actions: (T-1,) int joint action taken between consecutive observations.
    """
    lls = window_log_lik(model, prior, obs, actions)  # (T, F, S)
    acts = jnp.asarray(actions, jnp.int32)

    def forward(belief, xs):
        ll, a = xs
        post = jax.vmap(update)(belief, ll)
        nxt = jnp.einsum("fs,fst->ft", post, model.transitions[:, a])
        return nxt, post

    # the last step's action is a dummy (0): its prediction is not used
    pad = jnp.concatenate([acts, jnp.zeros((1,), jnp.int32)])
    _, filtered = jax.lax.scan(forward, prior, (lls, pad))

    def backward(gamma_next, xs):
        alpha, a = xs
        b = model.transitions[:, a]  # (F, S, S)
        pred = jnp.einsum("fs,fst->ft", alpha, b)
        ratio = jnp.where(pred > 0, gamma_next / jnp.where(pred > 0, pred, 1.0), 0.0)
        xi = alpha[:, :, None] * b * ratio[:, None, :]
        return jnp.sum(xi, axis=-1), xi

    gamma0, pairs = jax.lax.scan(backward, filtered[-1], (filtered[:-1], acts), reverse=True)
    marginals = jnp.concatenate([jnp.sum(pairs, axis=-1), filtered[-1:]], axis=0)
    del gamma0
    return Smoothed(filtered=filtered, marginals=marginals, pairs=pairs)


def learn_transitions_smoothed(
    p_b: Array,
    pairs: Array,
    actions: Array,
    *,
    lr: float | Array = 1.0,
    forget: float | Array = 1.0,
) -> Array:
    """p_B (F, A, S, S) <- omega^(T-1) p_B + eta sum_t omega^(T-2-t) [a_t = a] xi_t.

    The window's counts in one step, the same as T-1 online steps of
    ``aifjax.learning.learn_model_transitions`` fed the smoothed pairs.
    """
    if np.ndim(p_b) != 4 or np.shape(pairs)[1:] != (np.shape(p_b)[0], *np.shape(p_b)[2:]):
        raise ValueError(
            f"p_b (F, A, S, S) and pairs (T-1, F, S, S) disagree: shapes "
            f"{np.shape(p_b)} and {np.shape(pairs)}"
        )
    if np.shape(actions) != (np.shape(pairs)[0],):
        raise ValueError(
            f"actions must have shape (T-1,) = ({np.shape(pairs)[0]},), got "
            f"shape {np.shape(actions)}"
        )

    def body(p, xs):
        xi, a = xs
        onehot = jax.nn.one_hot(a, p.shape[1], dtype=p.dtype)  # (A,)
        return forget * p + lr * onehot[None, :, None, None] * xi[:, None], None

    p_b, _ = jax.lax.scan(body, p_b, (pairs, jnp.asarray(actions, jnp.int32)))
    return p_b
