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
  b_tau,d . MEANS[:, 0] after (equal shares if both are 0): the core's ``load_score_fn``. The
  greedy continuation applies, at each step, the action of least one-step -(PV + lambda EV) of
  the step before (lagged, ties to NS). With ``rescale`` PV and EV are divided at every step by
  |PV_NS + PV_EW| and |EV_NS + EV_EW| across the two actions, as the published code does.
- Decide the first action of the least-G policy (ties to NS); next log prior = log(r T^decision).

The information gain uses the Kolchinsky-Tracey pairwise-distance estimator of ``aifjax.epistemic``
(its pairwise kernel is constant for the model, computed once per step call outside the scans).

Shapes: D = 2 directions, A = 2 actions, S states, P = 2^depth policies, H horizon.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.efe import load_score_fn, load_shares, one_step_efe
from aifjax.filtering import log_infer_states, log_predict_model
from aifjax.rollout import greedy_rollout
from aifjax.traffic.aif_reference import AIFTrace
from aifjax.traffic.controller import Controller
from aifjax.traffic.model import (
    PaperSettings,
    TrafficModel,
    controller_rollout,
    core_model,
    observation_matrix,
)
from aifjax.traffic.types import (
    ACTION_EW_GREEN,
    ACTION_NS_GREEN,
    Observation,
    check_observation,
)

Array = jax.Array


class PaperState(NamedTuple):
    log_prior: Array  # (D, S) carried log prior (may hold -inf)


def make_aif(
    horizon: int = 500,
    depth: int = 1,
    rescale: bool = False,
    mi_estimator: str = "kl",
    cycle: bool = True,
) -> Controller:
    """The SPEC 6.3 controller; params is a `TrafficModel`, state a `PaperState`.

    ``mi_estimator``: "kl" (upper bound), "bhattacharyya" (lower bound) or "mean". ``cycle``: stop
    scoring a rollout once its carry repeats (performance only, see ``controller_rollout``).
    """
    # validates every option, naming it
    PaperSettings(horizon=horizon, depth=depth, rescale=rescale, mi_estimator=mi_estimator)
    if not isinstance(cycle, bool):
        raise ValueError(f"aif: cycle must be a bool, got {cycle!r}")
    config = controller_rollout(horizon, cycle)
    prefixes = jnp.asarray(
        np.array(np.meshgrid(*[[0, 1]] * depth, indexing="ij")).reshape(depth, -1).T, jnp.int32
    )  # (P, k), lexicographic: the first half starts with NS

    def init(params: TrafficModel) -> PaperState:
        return PaperState(log_prior=jnp.log(jnp.asarray(params.initial_belief)))

    def step(
        key: Array, params: TrafficModel, state: PaperState, obs: Observation
    ) -> tuple[PaperState, Array, AIFTrace]:
        del key  # deterministic
        check_observation("aif", obs)
        model = core_model(params, mi_estimator)
        o = observation_matrix(params, obs.count, obs.co2, obs.bus)
        log_post = log_infer_states(model, state.log_prior, o)
        post = jnp.exp(log_post)
        loads = jnp.asarray(obs.count).astype(post.dtype)
        score = load_score_fn(params.lam, rescale=rescale)
        score_params = (model, params.means[:, 0])  # the load of a state: its mean count
        discounts = params.gamma ** jnp.arange(horizon)  # gamma is a model leaf, not structure

        def policy(prefix: Array):
            out = greedy_rollout(score, config, score_params, post, loads, prefix, discounts)
            return out.components

        comps = jax.vmap(policy)(prefixes)
        pv, ev = comps.pv, comps.ev
        g = -(pv + params.lam * ev)  # (P,)
        half = prefixes.shape[0] // 2
        best = jnp.stack([jnp.argmin(g[:half]), half + jnp.argmin(g[half:])])  # per first action
        g_a, pv_a, ev_a = g[best], pv[best], ev[best]
        action = jnp.where(g_a[0] <= g_a[1], ACTION_NS_GREEN, ACTION_EW_GREEN).astype(jnp.int32)
        first, predicted = one_step_efe(model, post, load_shares(loads), params.lam, "dot", rescale)
        trace = AIFTrace(
            posterior=post,
            predicted=predicted,
            pv_first=first.pv,
            ev_first=first.ev,
            pv=pv_a,
            ev=ev_a,
            G=g_a,
            lam=jnp.asarray(params.lam, post.dtype),
            action=action,
        )
        return PaperState(log_prior=log_predict_model(model, log_post, action)), action, trace

    return Controller(name="aif", light_policy="every_tick", init=init, step=step)
