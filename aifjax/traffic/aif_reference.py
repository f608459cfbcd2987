"""Reference-compatible active-inference controller (SPEC 6.2): the published decisions, exactly.

Float64 is required (the 1e-300 guards underflow in float32); the caller enables x64. Per tick, with
the carried prior p (D, S) and observation o_d = (n_d, co2_d / 1000, B_d):

1. l = Eq. 7 log preference, l -= max(l), l /= |min(l)|.
2. r_d = softmax_j(log N(o_d; mu_j, Sigma_j) + log(p_dj + 1e-300)).
3. One-step score E(b, q, w): g^a_d = b_d T^a_d (not normalised), s^a_d = g^a_d . l,
   D = w_NS + w_EW + 1e-300, PV_NS = (w_NS s^NS_NS + w_EW s^NS_EW) / D and, crossed as published,
   PV_EW = (w_EW s^EW_NS + w_NS s^EW_EW) / D, both divided by |PV_NS + PV_EW + 1e-300|;
   KL_a = sum c(g^a) (log c(g^a) - log c(q)), c = clip(., 1e-6, 1), both divided by
   |KL_NS + KL_EW + 1e-300|; E_a = -PV_a - lambda KL_a (lambda = 0.5).
4. R(a0) = sum_t gamma^t E_{a_t}(b_t, q_t, w_t) over the greedy rollout b_0 = r, q_0 = p, w_0 = n,
   b_{t+1} = q_{t+1} = normalise(g^{a_t}), a_{t+1} = NS iff E_NS <= E_EW,
   w_{t+1} = (b_NS . MEANS[:, 0], b_EW . MEANS[:, 0]).
5. Decide NS iff R(NS) <= R(EW); the light is set at every tick.
6. Next prior: normalise(r_d T^decision_d).

Shapes: D = 2 directions, A = 2 actions, S states.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from aifjax.observation import gaussian_obs, mvn_log_pdf
from aifjax.rollout import OneStep, Rollout, greedy_efe
from aifjax.traffic.controller import Controller
from aifjax.traffic.model import (
    TrafficModel,
    controller_rollout,
    log_preference,
    transitions,
)
from aifjax.traffic.model import observation_matrix as _observation_matrix
from aifjax.traffic.types import (
    ACTION_EW_GREEN,
    ACTION_NS_GREEN,
    Observation,
    check_observation,
)
from aifjax.types import EFEComponents

Array = jax.Array

_GUARD = 1e-300
_CLIP = 1e-6


class ReferenceState(NamedTuple):
    prior: Array  # (D, S) carried prior, pre-observation


class AIFTrace(NamedTuple):
    """One decision of an AIF controller (SPEC 6.4). Index a = first action (0 NS, 1 EW).

    ``pv``, ``ev`` are the discounted sums along the policy that starts with a, so that
    G = -(pv + lam * ev) exactly; ``pv_first``, ``ev_first`` are the first step's terms.
    """

    posterior: Array  # (D, S) belief after this tick's observation
    predicted: Array  # (A, D, S) one-step predicted belief under each first action
    pv_first: Array  # (A,)
    ev_first: Array  # (A,)
    pv: Array  # (A,)
    ev: Array  # (A,)
    G: Array  # (A,) expected free energy per first action; the decision is its argmin
    lam: Array  # () weight of ev in G
    action: Array  # () int32 decision


def reference_preference(model: TrafficModel) -> Array:
    """(S,) SPEC 6.2 step 1: Eq. 7, shifted to max 0 and scaled so that min = -1."""
    l = log_preference(model)
    l = l - jnp.max(l)
    return l / jnp.abs(jnp.min(l))


def log_clip(x: Array) -> Array:
    """log c(x), c = clip(., 1e-6, 1): the log terms of SPEC 6.2's KL."""
    return jnp.log(jnp.clip(x, _CLIP, 1.0))


def one_step(
    belief: Array, log_cq: Array, weights: Array, l: Array, trans: Array, lam: Array
) -> tuple[Array, Array, Array, Array, Array]:
    """SPEC 6.2 step 3 for both actions, with the comparison belief given as log c(q) (D, S):
    returns (E (A,), g (A, D, S), PV (A,), KL (A,), log c(g) (A, D, S))."""
    g = jnp.einsum("ds,adst->adt", belief, trans)
    s = g @ l  # (A, D)
    w_ns, w_ew = weights[0], weights[1]
    denom = w_ns + w_ew + _GUARD
    pv_ns = (w_ns / denom) * s[0, 0] + (w_ew / denom) * s[0, 1]
    pv_ew = (w_ew / denom) * s[1, 0] + (w_ns / denom) * s[1, 1]  # crossed, as published
    norm = jnp.abs(pv_ns + pv_ew + _GUARD)
    pv = jnp.stack([pv_ns / norm, pv_ew / norm])
    cg = jnp.clip(g, _CLIP, 1.0)
    log_cg = jnp.log(cg)
    kl = jnp.sum(cg * (log_cg - log_cq[None]), axis=(1, 2))
    kl = kl / jnp.abs(kl[0] + kl[1] + _GUARD)
    return -pv - lam * kl, g, pv, kl, log_cg


def score_fn(params: tuple[Array, Array, Array, Array], belief: Array, aux: tuple[Array, Array]):
    """SPEC 6.2 step 3 as an `aifjax.ScoreFn`: params = (l, trans, count_means, lam), belief = b,
    aux = (log c(q), w); the next step's b = q = normalise(g^a) and w = (b_NS . MEANS[:, 0], ...).

    The next log c(q) is this step's log c(g^a): g^a's rows sum to 1 up to rounding (b is
    normalised, T stochastic), so normalising changes them by an ulp at most; reusing the logs
    saves a third of the rollout's logarithms (its main cost on CPU). Decisions are checked against
    the published traces (0 mismatches)."""
    l, trans, count_means, lam = params
    log_cq, weights = aux
    e, g, pv, kl, log_cg = one_step(belief, log_cq, weights, l, trans, lam)
    nxt = g / jnp.sum(g, axis=2, keepdims=True)  # (A, D, S)
    return OneStep(
        g=e,
        components=EFEComponents(pv=pv, ev=kl, g=e),
        next_belief=nxt,
        next_aux=(log_cg, nxt @ count_means),
    )


def rollout(
    model: TrafficModel,
    posterior: Array,
    prior: Array,
    weights: Array,
    horizon: int,
    cycle: bool = True,
) -> Rollout:
    """SPEC 6.2 step 4 for both first actions, on the core's greedy rollout: the applied action
    after the first is the argmin of the previous step's scores (``lagged``), ties to NS."""
    params = (reference_preference(model), transitions(model), model.means[:, 0], model.lam)
    cfg = controller_rollout(horizon, cycle)
    discounts = model.gamma ** jnp.arange(horizon)  # gamma is a model leaf, not structure
    return greedy_efe(score_fn, cfg, params, posterior, (log_clip(prior), weights), 2, discounts)


def posterior(model: TrafficModel, prior: Array, obs: Observation) -> Array:
    """(D, S) SPEC 6.2 step 2, with the published 1e-300 guard and max-shift."""
    o = _observation_matrix(model, obs.count, obs.co2, obs.bus)
    obs = gaussian_obs(model.means, model.sigmas)
    loglik = jax.vmap(lambda x: mvn_log_pdf(obs, x))(o)
    logpost = loglik + jnp.log(prior + _GUARD)
    logpost = logpost - jnp.max(logpost, axis=1, keepdims=True)
    post = jnp.exp(logpost)
    return post / jnp.sum(post, axis=1, keepdims=True)


def make_aif_reference(horizon: int = 500, cycle: bool = True) -> Controller:
    """The SPEC 6.2 controller; params is a `TrafficModel` (float64), state a `ReferenceState`.

    ``cycle``: stop scoring a rollout once its carry repeats (``controller_rollout``); False
    scores every step (performance only: the same decisions, G to rounding).
    """
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"aif_reference: horizon must be an integer >= 1, got {horizon!r}")
    if not isinstance(cycle, bool):
        raise ValueError(f"aif_reference: cycle must be a bool, got {cycle!r}")

    def init(params: TrafficModel) -> ReferenceState:
        return ReferenceState(prior=jnp.asarray(params.initial_belief))

    def step(
        key: Array, params: TrafficModel, state: ReferenceState, obs: Observation
    ) -> tuple[ReferenceState, Array, AIFTrace]:
        del key  # deterministic
        check_observation("aif_reference", obs)
        dtype = jnp.asarray(params.means).dtype
        if dtype != jnp.float64:
            raise ValueError(
                "aif_reference needs float64 (its 1e-300 guards underflow in float32): "
                f"params.means has dtype {dtype}; enable jax_enable_x64 before building the model"
            )
        r = posterior(params, state.prior, obs)
        weights = jnp.asarray(obs.count).astype(r.dtype)
        out = rollout(params, r, state.prior, weights, horizon, cycle)
        G, pv, kl = out.g, out.components.pv, out.components.ev
        action = jnp.where(G[0] <= G[1], ACTION_NS_GREEN, ACTION_EW_GREEN).astype(jnp.int32)
        trans = transitions(params)
        l = reference_preference(params)
        _, g, pv0, kl0, _ = one_step(r, log_clip(state.prior), weights, l, trans, params.lam)
        predicted = g / jnp.sum(g, axis=2, keepdims=True)
        nxt = predicted[action]
        trace = AIFTrace(
            posterior=r,
            predicted=predicted,
            pv_first=pv0,
            ev_first=kl0,
            pv=pv,
            ev=kl,
            G=G,
            lam=jnp.asarray(params.lam, r.dtype),
            action=action,
        )
        return ReferenceState(prior=nxt), action, trace

    return Controller(name="aif_reference", light_policy="every_tick", init=init, step=step)
