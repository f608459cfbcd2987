"""Exact inference in hidden Markov models, parallel in time, in log space.

For states s_1..s_T with initial p(s_1) = pi, transitions B_t(i, j) = p(s_{t+1} = j | s_t = i)
(row = from, as everywhere in the core) and emission log-likelihoods l_t(j) = log p(o_t | s_t = j):

  E_1(i, j) = log pi(j) + l_1(j),   E_t(i, j) = log B_{t-1}(i, j) + l_t(j)   (t > 1)
  alpha_t = row of E_1 (x) ... (x) E_t,   beta_t = E_{t+1} (x) ... (x) E_T (x) 0

with (x) the log-semiring matrix product (X (x) Y)(i, j) = logsumexp_k X(i, k) + Y(k, j), which
is associative, so both passes are a ``lax.associative_scan`` (depth log T; Sarkka and
Garcia-Fernandez 2021, "Temporal parallelization of Bayesian smoothers", for HMMs as in
Yaghoobi et al. 2021). Then log p(o_{1:T}) = logsumexp alpha_T, the filter q(s_t | o_{1:t}) =
softmax alpha_t, the smoother q(s_t | o_{1:T}) = softmax(alpha_t + beta_t) and the pairs
q(s_t, s_{t+1} | o_{1:T}) = exp(alpha_t(i) + E_{t+1}(i, j) + beta_{t+1}(j) - log p(o_{1:T})).
Zeros stay exact (log 0 = -inf); each product holds an (S, S, S) sum, so this is for the
moderate S of a categorical model (a joint of several factors included, ``smooth_discrete``).
An impossible sequence (log evidence -inf) has no posterior: its beliefs are NaN.

Emissions may be anything with a log-likelihood: categorical (``log A[o_t]``), Gaussian
(``aifjax.observation.log_likelihood``), the factors of a ``Model`` (``smooth_model``) or the
joint of a categorical POMDP's factors (``smooth_discrete``). Shapes: T steps, S states, F
factors, M modalities, C control factors, N = prod S_f joint states.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import logsumexp

from aifjax import mdp
from aifjax.observation import mvn_log_pdf
from aifjax.smoothing import window_log_lik
from aifjax.types import Array, GaussianObs, Model

_TINY = float(np.finfo(np.float64).eps)


class HMMFilter(NamedTuple):
    log_evidence: Array  # () log p(o_{1:T})
    filtered: Array  # (T, S) q(s_t | o_{1:t})
    predicted: Array  # (T, S) p(s_t | o_{1:t-1}), predicted[0] = the initial belief


class HMMPosterior(NamedTuple):
    log_evidence: Array  # () log p(o_{1:T})
    filtered: Array  # (T, S) q(s_t | o_{1:t})
    predicted: Array  # (T, S) p(s_t | o_{1:t-1})
    smoothed: Array  # (T, S) q(s_t | o_{1:T})
    pairs: Array  # (T-1, S, S) q(s_t = i, s_{t+1} = j | o_{1:T})


def _log_matmul(x: Array, y: Array) -> Array:
    # (..., S, S) (x) (..., S, S): the log-semiring product, batched as associative_scan needs
    return logsumexp(x[..., :, :, None] + y[..., None, :, :], axis=-2)


def _log(x: Array) -> Array:
    return jnp.log(x)  # exact zeros: -inf, handled by logsumexp and softmax


def _elements(initial: Array, transitions: Array, log_lik: Array) -> tuple[Array, Array]:
    t_len, s = np.shape(log_lik)
    if np.shape(initial) != (s,):
        raise ValueError(f"initial must have shape (S,) = ({s},), got {np.shape(initial)}")
    if np.shape(transitions) not in ((s, s), (t_len - 1, s, s)):
        raise ValueError(
            f"transitions must have shape (S, S) or (T-1, S, S) = {(t_len - 1, s, s)}, "
            f"got {np.shape(transitions)}"
        )
    first = jnp.broadcast_to(_log(initial) + log_lik[0], (s, s))
    rest = jnp.broadcast_to(_log(transitions), (t_len - 1, s, s)) + log_lik[1:, None, :]
    return first, rest


def _check_log_lik(log_lik: Array) -> None:
    if np.ndim(log_lik) != 2 or np.shape(log_lik)[0] < 1:
        raise ValueError(f"log_lik must have shape (T, S) with T >= 1, got {np.shape(log_lik)}")


def _forward(first: Array, rest: Array) -> Array:
    elems = jnp.concatenate([first[None], rest], axis=0)
    return jax.lax.associative_scan(_log_matmul, elems)[:, 0, :]  # (T, S) log p(s_t, o_{1:t})


def _predicted(initial: Array, filtered: Array, transitions: Array) -> Array:
    if np.ndim(transitions) == 2:
        nxt = filtered[:-1] @ transitions
    else:
        nxt = jnp.einsum("ti,tij->tj", filtered[:-1], transitions)
    return jnp.concatenate([initial[None], nxt], axis=0)


def hmm_filter(initial: Array, transitions: Array, log_lik: Array) -> HMMFilter:
    """Exact filtering and log evidence of an HMM (parallel prefix, log space).

    Args:
      initial: (S,) p(s_1) (zeros allowed).
      transitions: (S, S) stationary or (T-1, S, S) per step, row-stochastic, row = from.
      log_lik: (T, S) log p(o_t | s_t); -inf allowed.
    """
    _check_log_lik(log_lik)
    initial = jnp.asarray(initial)
    log_alpha = _forward(*_elements(initial, transitions, log_lik))
    filtered = jax.nn.softmax(log_alpha, axis=-1)
    return HMMFilter(
        log_evidence=logsumexp(log_alpha[-1]),
        filtered=filtered,
        predicted=_predicted(initial, filtered, jnp.asarray(transitions)),
    )


def hmm_smooth(initial: Array, transitions: Array, log_lik: Array) -> HMMPosterior:
    """Exact filtering, smoothing, pairwise posteriors and log evidence of an HMM.

    Arguments as ``hmm_filter``. The backward messages are a reversed associative scan of the
    same elements, so the whole posterior costs two scans of depth log T.
    """
    _check_log_lik(log_lik)
    initial = jnp.asarray(initial)
    first, rest = _elements(initial, transitions, log_lik)
    log_alpha = _forward(first, rest)
    s = np.shape(log_lik)[1]
    if np.shape(log_lik)[0] == 1:
        log_beta = jnp.zeros((1, s), log_alpha.dtype)
    else:
        # suffix products E_{t+1} (x) ... (x) E_T, summed over the last state: log beta_t
        suffix = jax.lax.associative_scan(lambda x, y: _log_matmul(y, x), rest, reverse=True)
        log_beta = jnp.concatenate(
            [logsumexp(suffix, axis=-1), jnp.zeros((1, s), log_alpha.dtype)], axis=0
        )
    log_ev = logsumexp(log_alpha[-1])
    filtered = jax.nn.softmax(log_alpha, axis=-1)
    log_pairs = log_alpha[:-1, :, None] + rest + log_beta[1:, None, :] - log_ev
    return HMMPosterior(
        log_evidence=log_ev,
        filtered=filtered,
        predicted=_predicted(initial, filtered, jnp.asarray(transitions)),
        smoothed=jax.nn.softmax(log_alpha + log_beta, axis=-1),
        pairs=jnp.exp(log_pairs),
    )


def categorical_log_lik(likelihood: Array, obs: Array) -> Array:
    """(T, S) log A[o_t, :] of a categorical likelihood A (O, S) and outcomes obs (T,) int."""
    if np.ndim(likelihood) != 2 or np.ndim(obs) != 1:
        raise ValueError(
            f"likelihood must have shape (O, S) and obs (T,), got "
            f"{np.shape(likelihood)} and {np.shape(obs)}"
        )
    return _log(jnp.asarray(likelihood)[jnp.asarray(obs, jnp.int32)])


def gaussian_log_lik(obs_model: GaussianObs, obs: Array) -> Array:
    """(T, S) log N(o_t; means[j], covs[j]) of Gaussian emissions and observations (T, O)."""
    if np.ndim(obs) != 2 or np.shape(obs)[1] != np.shape(obs_model.means)[1]:
        raise ValueError(
            f"obs must have shape (T, O) = (T, {np.shape(obs_model.means)[1]}), got {np.shape(obs)}"
        )
    return jax.vmap(lambda o: mvn_log_pdf(obs_model, o))(jnp.asarray(obs, obs_model.means.dtype))


def smooth_model(model: Model, prior: Array, obs: Array, actions: Array) -> HMMPosterior:
    """``hmm_smooth`` of every (independent) factor of a ``Model``: Gaussian or categorical.

    Args:
      prior: (F, S) belief before the first observation.
      obs: (T, F, O) Gaussian or (T, F) categorical observations.
      actions: (T-1,) int joint actions between consecutive observations.

    Returns:
      An ``HMMPosterior`` with a factor axis after time (filtered (T, F, S), pairs (T-1, F, S,
      S), as ``aifjax.smoothing.Smoothed``) and log_evidence (F,) per factor (their sum is the
      model's).
    """
    lls = window_log_lik(model, prior, obs, actions)  # (T, F, S)
    trans = model.transitions[:, jnp.asarray(actions, jnp.int32)]  # (F, T-1, S, S)
    post = jax.vmap(hmm_smooth, in_axes=(0, 0, 1))(jnp.asarray(prior), trans, lls)
    return post._replace(
        filtered=jnp.swapaxes(post.filtered, 0, 1),
        predicted=jnp.swapaxes(post.predicted, 0, 1),
        smoothed=jnp.swapaxes(post.smoothed, 0, 1),
        pairs=jnp.swapaxes(post.pairs, 0, 1),
    )


class JointPosterior(NamedTuple):
    """``smooth_discrete``: the posterior over the joint state and each factor's marginals."""

    joint: HMMPosterior  # over N = prod S_f joint states (C order: the last factor fastest)
    marginals: tuple[Array, ...]  # (T, S_f) q(s_f,t | o_{1:T}) per factor


def _structure(model: mdp.DiscreteModel, structure: mdp.Structure | None) -> mdp.Structure:
    st = getattr(model, "structure", None) if structure is None else structure
    if not isinstance(st, mdp.Structure):
        raise ValueError("the model carries no Structure: pass structure= (its sizes and deps)")
    return st


def joint_transitions(
    model: mdp.DiscreteModel, action: Array, *, structure: mdp.Structure | None = None
) -> Array:
    """(N, N) joint transition matrix of a categorical POMDP under action (C,): the product of
    every factor's B_f[u](s[b_deps[f]], s'_f) over the joint states (C order). ``structure``
    defaults to the model's own."""
    st = _structure(model, structure)
    n_f = len(st.num_states)
    now = "abcdefghijklm"[:n_f]
    nxt = "nopqrstuvwxyz"[:n_f]
    subs, ops = [], []
    for f, b in enumerate(model.transitions):
        subs.append("".join(now[d] for d in st.b_deps[f]) + nxt[f])
        ops.append(b[tuple(action[c] for c in st.b_controls[f])])
    joint = jnp.einsum(f"{','.join(subs)}->{now}{nxt}", *ops)
    n = math.prod(st.num_states)
    return joint.reshape(n, n)


def joint_log_lik(
    model: mdp.DiscreteModel, obs, *, structure: mdp.Structure | None = None
) -> Array:
    """(N,) log p(o | s) over the joint states of one outcome per modality (categorical or
    Gaussian modalities, as ``aifjax.mdp.infer_states`` takes them)."""
    st = _structure(model, structure)
    n_f = len(st.num_states)
    total = jnp.zeros(st.num_states, jnp.asarray(model.initial[0]).dtype)
    for a, deps, o in zip(model.likelihoods, st.a_deps, obs, strict=True):
        if isinstance(a, GaussianObs):
            ll = mvn_log_pdf(a, jnp.asarray(o, a.means.dtype))
        else:
            ll = jnp.log(jnp.clip(a[o], _TINY))  # as mdp.infer_states (pymdp's log_stable)
        order = sorted(range(len(deps)), key=lambda k: deps[k])
        ll = jnp.transpose(ll, order)
        shape = [st.num_states[f] if f in deps else 1 for f in range(n_f)]
        total = total + ll.reshape(shape)
    return total.reshape(-1)


def smooth_discrete(
    model: mdp.DiscreteModel,
    obs: Array,
    actions: Array,
    *,
    max_states: int = 4096,
    structure: mdp.Structure | None = None,
) -> JointPosterior:
    """Exact smoothing of a categorical POMDP over the joint of its factors (where small).

    Mean-field inference (``aifjax.mdp.infer_states``) approximates q(s) by a product over
    factors; with N = prod S_f at most ``max_states`` the joint is one HMM and the answer is
    exact, the factors' dependencies included.

    Args:
      obs: (T, M) int outcomes (categorical modalities; or a tuple over modalities of (T,) or
        (T, O) arrays, where some are Gaussian).
      actions: (T-1, C) int actions between consecutive outcomes.
      structure: the model's ``Structure`` (default: the model's own).
    """
    st = _structure(model, structure)
    n = math.prod(st.num_states)
    if n > max_states:
        raise ValueError(
            f"the joint of num_states {st.num_states} has {n} states, more than max_states = "
            f"{max_states}: exact joint smoothing would not fit; use aifjax.mdp.infer_states"
        )
    per_modality = (
        tuple(obs) if isinstance(obs, (tuple, list)) else tuple(jnp.asarray(obs).T)
    )  # (T,) or (T, O) each
    t_len = np.shape(per_modality[0])[0]
    if np.shape(actions) != (t_len - 1, len(st.num_controls)):
        raise ValueError(
            f"actions must have shape (T-1, C) = {(t_len - 1, len(st.num_controls))}, got "
            f"{np.shape(actions)}"
        )
    ll = jax.vmap(lambda *o: joint_log_lik(model, o, structure=st))(*per_modality)  # (T, N)
    acts = jnp.asarray(actions, jnp.int32)
    trans = jax.vmap(lambda a: joint_transitions(model, a, structure=st))(acts)  # (T-1, N, N)
    initial = model.initial[0]
    for d in model.initial[1:]:
        initial = jnp.multiply.outer(initial, d)
    post = hmm_smooth(initial.reshape(-1), trans, ll)
    grid = post.smoothed.reshape(t_len, *st.num_states)
    marginals = tuple(
        jnp.sum(grid, axis=tuple(1 + g for g in range(len(st.num_states)) if g != f))
        for f in range(len(st.num_states))
    )
    return JointPosterior(joint=post, marginals=marginals)
