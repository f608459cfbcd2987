"""Paper-faithful active-inference controller (SPEC 6.3, the paper's Eqs. 1-7), on the aifjax core.

The traffic model is the core's factorised model with one factor per direction d
(``core_model``). Per tick, with the carried log prior log p_d (D, S):

- Exact Bayesian filtering in log space (``aifjax.filtering.log_infer_states``):
  log r_d = normalise(log p_d + log N(o_d; mu, Sigma)).
- A policy is a first action sequence of length ``depth`` (all 2^depth of them) followed by the
  greedy continuation to ``horizon`` steps. Along it, from belief b_tau (b_0 = r) and action a_tau,
  q_tau = b_tau T^{a_tau} (per direction) and

      PV_tau = sum_d w~_d E_{q_tau,d}[log P(s)]     (log P by Eq. 7, each direction its own share)
      EV_tau = sum_d I(S_d; O_d) under q_tau,d     (expected information gain, pairwise estimator)
      G(pi)  = -sum_tau gamma^tau (PV_tau + lambda EV_tau)

  with w~_d = w_d / (w_NS + w_EW): the observed counts at the first step, the expected counts
  b_tau,d . MEANS[:, 0] after (equal shares if both are 0): ``aif_scoring.load_score_fn``. The
  greedy continuation applies, at each step, the action of least one-step -(PV + lambda EV) at
  the current belief (ties to NS), or with ``lagged`` that of the step before
  (``aif_scoring.lagged_choice``). With ``rescale`` PV and EV are divided at every step by
  |PV_NS + PV_EW| and |EV_NS + EV_EW| across the two actions, as the published code does.
- Decide the first action of the least-G policy (ties to NS); next log prior = log(r T^decision).

Settings beyond the paper's (``traffic_control.model.PaperSettings``): each SPEC 8 difference can
be turned toward the published code (``weights="crossed"``, ``ev="kl_prior"`` with the carried
prior, ``rescale``, ``guards``; ``lagged`` is the continuation's choice), ``loads="observed"``
holds this tick's observed shares along the rollout, ``gamma`` replaces the model's discount and
``switch_cost`` c moves the direction given green by a switch with (1 - c) T_green + c T_red in
that predicted step. With the paper's differences (own weights, information gain, exact filtering,
no switch cost) the scoring is the core's one-step EFE: ``aif_scoring.load_score_fn`` with
expected loads, the core's ``model_score_fn`` with the observed shares held (unless rescaled);
otherwise it is ``aif_reference``'s one-step score with these settings and the raw Eq. 7
preference.

The continuation's default is greedy at the current belief (``lagged=False``). With the
published lag (``lagged=True``) the junction gridlocks: the action at step 1 is the step-0 argmin
for both first actions, which sets the two rollouts out of phase in the model's period-4 cycle;
the model maps 0 and 3 vehicles to the same state, so after the first step the expected-count
shares no longer say which direction is waiting, the continuation outweighs the first step, and
the same observation gives the same decision every tick (docs/controllers.md, "Why `aif`'s
continuation is not lagged"). Holding the observed shares (``loads="observed"``) also removes it.

The information gain uses the Kolchinsky-Tracey pairwise-distance estimator of ``aifjax.epistemic``
(its pairwise kernel is constant for the model, computed once per step call outside the scans).

Shapes: D = 2 directions, A = 2 actions, S states, P = 2^depth policies, H horizon.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.efe import model_score_fn
from aifjax.epistemic import mi_tables
from aifjax.filtering import log_infer_states, log_predict
from aifjax.rollout import OneStep, greedy_rollout
from aifjax.types import EFETerms
from traffic_control.aif_reference import (
    AIFTrace,
    info_gain_kernel,
    log_clip,
    one_step,
    posterior,
)
from traffic_control.aif_scoring import continuation, load_score_fn, load_shares, one_step_terms
from traffic_control.controller import Controller
from traffic_control.model import (
    PaperSettings,
    TrafficModel,
    controller_rollout,
    core_model,
    observation_matrix,
    transitions,
)
from traffic_control.types import (
    ACTION_EW_GREEN,
    ACTION_NS_GREEN,
    Observation,
    check_observation,
)

Array = jax.Array


class PaperState(NamedTuple):
    log_prior: Array  # (D, S) carried log prior (may hold -inf)
    last_action: Array  # () int32 the previous decision (the light shown; EW green at t = 0)


def _core_scoring(settings: PaperSettings) -> str | None:
    """Which ScoreFn on the core's one-step EFE scores the rollout with the paper's differences:
    ``load_score_fn`` (loads carried as expected counts) or ``model_score_fn`` (the observed
    shares held); None: the settings' own (``settings_score_fn``)."""
    paper = (
        settings.weights == "own"
        and settings.ev == "info_gain"
        and not settings.guards
        and settings.switch_cost == 0.0
    )
    if not paper:
        return None
    if settings.loads == "expected":
        return "load"
    return None if settings.rescale else "model"


def _switch_transitions(trans: Array, cost: float) -> Array:
    """(A_prev, A, D, S, S): T^a, except that after a switch (a != a_prev) the direction given
    green moves with (1 - cost) T_green + cost T_red (its lost time)."""
    red_of = trans[::-1]  # action 1 - a: the direction green under a has red there
    eye = jnp.eye(trans.shape[0], trans.shape[1], dtype=bool)[:, :, None, None]
    lost = jnp.where(eye, (1.0 - cost) * trans + cost * red_of, trans)  # (A, D, S, S)
    same = jnp.eye(trans.shape[0], dtype=bool)[:, :, None, None, None]
    return jnp.where(same, trans[None], lost[None])


def settings_score_fn(settings: PaperSettings):
    """The one-step ScoreFn of non-core settings: params = (l, trans (A_prev, A, D, S, S),
    count_means, lam, kernel), aux = (log c(q), loads, previous action one-hot (A,))."""

    def score(params, belief, aux) -> OneStep:
        l, trans, count_means, lam, kernel = params
        log_cq, loads, prev = aux
        t = jnp.einsum("p,padst->adst", prev, trans)  # exact: a one-hot selection
        e, g, pv, ev, log_cg = one_step(belief, log_cq, loads, l, t, lam, settings, kernel)
        nxt = g / jnp.sum(g, axis=2, keepdims=True)
        nl = nxt @ count_means if settings.loads == "expected" else jnp.stack([loads] * 2)
        acts = jnp.eye(2, dtype=belief.dtype)
        return OneStep(
            g=e, components=EFETerms(utility=pv, info_gain=ev, g=e), next_belief=nxt,
            next_aux=(log_cg, nl, acts),
        )  # fmt: skip

    return score


def make_aif(
    horizon: int = 500,
    depth: int = 1,
    rescale: bool = False,
    mi_estimator: str = "kl",
    cycle: bool = True,
    **settings,
) -> Controller:
    """The SPEC 6.3 controller; params is a `TrafficModel`, state a `PaperState`.

    ``mi_estimator``: "kl" (upper bound), "bhattacharyya" (lower bound) or "mean". ``cycle``: stop
    scoring a rollout once its carry repeats (performance only, see ``controller_rollout``).
    ``settings``: the other fields of `PaperSettings` (weights, ev, lagged, guards,
    carried_prior, loads, gamma, switch_cost).
    """
    try:  # validates every option, naming it
        cfg = PaperSettings(
            horizon=horizon, depth=depth, rescale=rescale, mi_estimator=mi_estimator, **settings
        )
    except TypeError as err:
        raise ValueError(f"aif: {err}") from None
    if not isinstance(cycle, bool):
        raise ValueError(f"aif: cycle must be a bool, got {cycle!r}")
    config = controller_rollout(horizon, cycle)
    choose = continuation(cfg.lagged)
    core = _core_scoring(cfg)
    prefixes = jnp.asarray(
        np.array(np.meshgrid(*[[0, 1]] * depth, indexing="ij")).reshape(depth, -1).T, jnp.int32
    )  # (P, k), lexicographic: the first half starts with NS

    def init(params: TrafficModel) -> PaperState:
        return PaperState(
            log_prior=jnp.log(jnp.asarray(params.initial_belief)),
            last_action=jnp.asarray(ACTION_EW_GREEN, jnp.int32),
        )

    def step(
        key: Array, params: TrafficModel, state: PaperState, obs: Observation
    ) -> tuple[PaperState, Array, AIFTrace]:
        del key  # deterministic
        check_observation("aif", obs)
        model = core_model(params)
        if cfg.guards:
            post = posterior(params, jnp.exp(state.log_prior), obs)
            log_post = jnp.log(post)
        else:
            o = observation_matrix(params, obs.count, obs.co2, obs.bus)
            log_post = log_infer_states(model, state.log_prior, o)
            post = jnp.exp(log_post)
        loads = jnp.asarray(obs.count).astype(post.dtype)
        gamma = params.gamma if cfg.gamma is None else jnp.asarray(cfg.gamma, post.dtype)
        discounts = gamma ** jnp.arange(horizon)  # gamma is a model leaf, not structure
        if core == "load":
            score = load_score_fn(params.lam, rescale=rescale)
            table = mi_tables(model.obs, mi_estimator)
            score_params = (model, params.means[:, 0], table)  # a state's load: its mean count
            aux = loads
        elif core == "model":
            score = model_score_fn(params.lam)
            table = mi_tables(model.obs, mi_estimator)
            score_params = (model, load_shares(loads), table)  # this tick's shares, held
            aux = None
        else:
            score = settings_score_fn(cfg)
            l = model.log_preference[0]  # Eq. 7 (the same for both directions)
            trans = _switch_transitions(transitions(params), cfg.switch_cost)
            kernel = info_gain_kernel(params, cfg)
            score_params = (l, trans, params.means[:, 0], params.lam, kernel)
            q0 = jnp.exp(state.log_prior) if cfg.carried_prior else post
            aux = (log_clip(q0), loads, jax.nn.one_hot(state.last_action, 2, dtype=post.dtype))

        def policy(prefix: Array):
            out = greedy_rollout(score, config, score_params, post, aux, prefix, discounts, choose)
            return out.components

        comps = jax.vmap(policy)(prefixes)
        pv, ev = comps.utility, comps.info_gain
        g = -(pv + params.lam * ev)  # (P,)
        half = prefixes.shape[0] // 2
        best = jnp.stack([jnp.argmin(g[:half]), half + jnp.argmin(g[half:])])  # per first action
        g_a, pv_a, ev_a = g[best], pv[best], ev[best]
        action = jnp.where(g_a[0] <= g_a[1], ACTION_NS_GREEN, ACTION_EW_GREEN).astype(jnp.int32)
        if core is not None:
            first, predicted = one_step_terms(
                model, post, load_shares(loads), params.lam, "dot", rescale, table=table
            )
            pv0, ev0 = first.utility, first.info_gain
        else:
            _, g0, pv0, ev0, _ = one_step(
                post, aux[0], loads, l, trans[state.last_action], params.lam, cfg, kernel
            )
            predicted = g0 / jnp.sum(g0, axis=2, keepdims=True)
        trace = AIFTrace(
            posterior=post,
            predicted=predicted,
            pv_first=pv0,
            ev_first=ev0,
            pv=pv_a,
            ev=ev_a,
            G=g_a,
            lam=jnp.asarray(params.lam, post.dtype),
            action=action,
        )
        new = PaperState(log_prior=log_predict(model, log_post, action), last_action=action)
        return new, action, trace

    return Controller(name="aif", light_policy="every_tick", init=init, step=step)
