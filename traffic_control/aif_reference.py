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

Each SPEC 8 difference is a setting (``traffic_control.model.Differences``; the defaults are the
published ones and reproduce its decisions bit for bit): ``weights="own"`` uncrosses PV_EW,
``ev="info_gain"`` replaces the KL by the expected information gain sum_d I(S_d; O_d) under g^a_d
(pairwise estimator), ``rescale=False`` drops both per-step divisions, ``lagged=False`` applies
the argmin at the current belief, ``guards=False`` filters exactly in log space (and uses equal
shares at zero load), ``carried_prior=False`` compares the first step with the posterior r,
``loads="observed"`` holds the observed shares along the rollout.

Shapes: D = 2 directions, A = 2 actions, S states.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from aifjax.epistemic import gaussian_mi_table
from aifjax.filtering import log_update
from aifjax.observation import gaussian_obs, mvn_log_pdf
from aifjax.rollout import OneStep, Rollout, greedy_efe
from aifjax.types import EFETerms
from traffic_control.aif_scoring import continuation, load_shares
from traffic_control.controller import Controller
from traffic_control.model import (
    PUBLISHED,
    Differences,
    ReferenceSettings,
    TrafficModel,
    controller_rollout,
    log_preference,
    transitions,
)
from traffic_control.model import observation_matrix as _observation_matrix
from traffic_control.types import (
    ACTION_EW_GREEN,
    ACTION_NS_GREEN,
    Observation,
    check_observation,
)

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


def _rescale(x: Array, guards: bool) -> Array:
    """x (A,) / |x_0 + x_1 (+ 1e-300)|; without the guard a zero sum is left alone."""
    if guards:
        return x / jnp.abs(x[0] + x[1] + _GUARD)
    total = jnp.abs(x[0] + x[1])
    return x / jnp.where(total > 0, total, 1.0)


def one_step(
    belief: Array,
    log_cq: Array,
    weights: Array,
    l: Array,
    trans: Array,
    lam: Array,
    settings: Differences = PUBLISHED,
    kernel: Array | None = None,
) -> tuple[Array, Array, Array, Array, Array]:
    """SPEC 6.2 step 3 for both actions, with the comparison belief given as log c(q) (D, S):
    returns (E (A,), g (A, D, S), PV (A,), EV (A,), log c(g) (A, D, S)).

    ``settings`` turns each difference toward the paper; ``kernel`` (S, S) is the pairwise
    information-gain kernel, needed with ``ev="info_gain"`` (the returned log c(g) is then
    log c(q) unchanged: nothing reads it)."""
    g = jnp.einsum("ds,adst->adt", belief, trans)
    s = g @ l  # (A, D)
    w_ns, w_ew = weights[0], weights[1]
    if settings.guards:
        denom = w_ns + w_ew + _GUARD
        a_ns, a_ew = w_ns / denom, w_ew / denom
    else:
        shares = load_shares(weights)
        a_ns, a_ew = shares[0], shares[1]
    pv_ns = a_ns * s[0, 0] + a_ew * s[0, 1]
    if settings.weights == "crossed":
        pv_ew = a_ew * s[1, 0] + a_ns * s[1, 1]  # crossed, as published
    else:
        pv_ew = a_ns * s[1, 0] + a_ew * s[1, 1]
    pv = jnp.stack([pv_ns, pv_ew])
    if settings.ev == "kl_prior":
        cg = jnp.clip(g, _CLIP, 1.0)
        log_cg = jnp.log(cg)
        ev = jnp.sum(cg * (log_cg - log_cq[None]), axis=(1, 2))
    else:
        if kernel is None:
            raise ValueError("one_step: ev='info_gain' needs the information-gain kernel")
        kq = jnp.einsum("ij,adj->adi", kernel, g)
        pos = g > 0
        ev = -jnp.sum(jnp.where(pos, g * jnp.log(jnp.where(pos, kq, 1.0)), 0.0), axis=(1, 2))
        log_cg = jnp.broadcast_to(log_cq, g.shape)
    if settings.rescale:
        pv, ev = _rescale(pv, settings.guards), _rescale(ev, settings.guards)
    return -pv - lam * ev, g, pv, ev, log_cg


def score_fn_for(settings: Differences = PUBLISHED):
    """SPEC 6.2 step 3 as an `aifjax.ScoreFn` with ``settings``: params = (l, trans, count_means,
    lam, kernel), belief = b, aux = (log c(q), w); the next step's b = q = normalise(g^a) and
    w = (b_NS . MEANS[:, 0], ...) (``loads="expected"``) or w unchanged (``"observed"``).

    The next log c(q) is this step's log c(g^a): g^a's rows sum to 1 up to rounding (b is
    normalised, T stochastic), so normalising changes them by an ulp at most; reusing the logs
    saves a third of the rollout's logarithms (its main cost on CPU). Decisions are checked against
    the published traces (0 mismatches)."""

    def score(params: tuple[Array, ...], belief: Array, aux: tuple[Array, Array]) -> OneStep:
        l, trans, count_means, lam, kernel = params
        log_cq, weights = aux
        e, g, pv, kl, log_cg = one_step(belief, log_cq, weights, l, trans, lam, settings, kernel)
        nxt = g / jnp.sum(g, axis=2, keepdims=True)  # (A, D, S)
        loads = nxt @ count_means if settings.loads == "expected" else jnp.stack([weights] * 2)
        return OneStep(
            g=e,
            components=EFETerms(utility=pv, info_gain=kl, g=e),
            next_belief=nxt,
            next_aux=(log_cg, loads),
        )

    return score


def info_gain_kernel(model: TrafficModel, settings: Differences) -> Array | None:
    """(S, S) the pairwise information-gain kernel of the likelihood (``ev="info_gain"``)."""
    if settings.ev != "info_gain":
        return None
    return gaussian_mi_table(gaussian_obs(model.means, model.sigmas), settings.mi_estimator).kernel


score_fn = score_fn_for(PUBLISHED)


def rollout(
    model: TrafficModel,
    posterior: Array,
    prior: Array,
    weights: Array,
    horizon: int,
    cycle: bool = True,
    settings: Differences = PUBLISHED,
) -> Rollout:
    """SPEC 6.2 step 4 for both first actions, on the core's greedy rollout: the applied action
    after the first is the argmin of the previous step's scores (``lagged``,
    ``aif_scoring.lagged_choice``), ties to NS. ``prior`` is the first comparison belief q_0."""
    kernel = info_gain_kernel(model, settings)
    params = (reference_preference(model), transitions(model), model.means[:, 0], model.lam, kernel)
    cfg = controller_rollout(horizon, cycle)
    discounts = model.gamma ** jnp.arange(horizon)  # gamma is a model leaf, not structure
    aux = (log_clip(prior), weights)
    choose = continuation(settings.lagged)
    return greedy_efe(score_fn_for(settings), cfg, params, posterior, aux, 2, discounts, choose)


def posterior(model: TrafficModel, prior: Array, obs: Observation) -> Array:
    """(D, S) SPEC 6.2 step 2, with the published 1e-300 guard and max-shift."""
    o = _observation_matrix(model, obs.count, obs.co2, obs.bus)
    obs = gaussian_obs(model.means, model.sigmas)
    loglik = jax.vmap(lambda x: mvn_log_pdf(obs, x))(o)
    logpost = loglik + jnp.log(prior + _GUARD)
    logpost = logpost - jnp.max(logpost, axis=1, keepdims=True)
    post = jnp.exp(logpost)
    return post / jnp.sum(post, axis=1, keepdims=True)


def exact_posterior(model: TrafficModel, prior: Array, obs: Observation) -> Array:
    """(D, S) the same update without the guard: exact Bayes in log space (a zero prior stays 0)."""
    o = _observation_matrix(model, obs.count, obs.co2, obs.bus)
    gobs = gaussian_obs(model.means, model.sigmas)
    loglik = jax.vmap(lambda x: mvn_log_pdf(gobs, x))(o)
    return jnp.exp(jax.vmap(log_update)(jnp.log(prior), loglik))


def make_aif_reference(horizon: int = 500, cycle: bool = True, **differences) -> Controller:
    """The SPEC 6.2 controller; params is a `TrafficModel` (float64), state a `ReferenceState`.

    ``differences``: the SPEC 8 settings of `traffic_control.model.Differences` (weights, ev,
    rescale, lagged, guards, carried_prior, loads, mi_estimator); the defaults are the published
    code's. ``cycle``: stop scoring a rollout once its carry repeats (``controller_rollout``);
    False scores every step (performance only: the same decisions, G to rounding).
    """
    if isinstance(horizon, bool) or not isinstance(horizon, int) or horizon < 1:
        raise ValueError(f"aif_reference: horizon must be an integer >= 1, got {horizon!r}")
    if not isinstance(cycle, bool):
        raise ValueError(f"aif_reference: cycle must be a bool, got {cycle!r}")
    try:
        settings = ReferenceSettings(horizon=horizon, **differences).differences()
    except TypeError as err:
        raise ValueError(f"aif_reference: {err}") from None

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
        if settings.guards:
            r = posterior(params, state.prior, obs)
        else:
            r = exact_posterior(params, state.prior, obs)
        weights = jnp.asarray(obs.count).astype(r.dtype)
        q0 = state.prior if settings.carried_prior else r
        out = rollout(params, r, q0, weights, horizon, cycle, settings)
        G, pv, kl = out.g, out.components.utility, out.components.info_gain
        action = jnp.where(G[0] <= G[1], ACTION_NS_GREEN, ACTION_EW_GREEN).astype(jnp.int32)
        trans = transitions(params)
        l = reference_preference(params)
        kernel = info_gain_kernel(params, settings)
        _, g, pv0, kl0, _ = one_step(
            r, log_clip(q0), weights, l, trans, params.lam, settings, kernel
        )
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
