"""Paper-faithful active-inference controller (SPEC 6.3, the paper's Eqs. 1-7), on the aifjax core.

Per tick, per direction d, with the carried log prior log p_d (D, S):

- Exact Bayesian filtering in log space: log r_d = normalise(log p_d + log N(o_d; mu, Sigma)).
- A policy is a first action sequence of length ``depth`` (all 2^depth of them) followed by the
  greedy continuation to ``horizon`` steps. Along it, from belief b_tau (b_0 = r) and action a_tau,
  q_tau = b_tau T^{a_tau} (per direction) and

      PV_tau = sum_d w~_d E_{q_tau,d}[log P(s)]     (log P by Eq. 7, each direction its own share)
      EV_tau = sum_d I(S_d; O_d) under q_tau,d     (expected information gain, pairwise estimator)
      G(pi)  = -sum_tau gamma^tau (PV_tau + lambda EV_tau)

  with w~_d = w_d / (w_NS + w_EW): the observed counts at the first step, the expected counts
  b_tau,d . MEANS[:, 0] after (equal shares if both are 0). The greedy continuation picks, at each
  step, the action of least one-step -(PV + lambda EV) (ties to NS). With ``rescale`` PV and EV are
  divided at every step by |PV_NS + PV_EW| and |EV_NS + EV_EW| across the two actions, as the
  published code does (a reported setting).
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

import aifjax as ax
from aifjax.epistemic import gaussian_mi_table, kernel_mixture_mi
from aifjax.filtering import log_predict, log_update
from aifjax.observation import mvn_log_pdf
from aifjax.preference import gaussian_log_preference, pragmatic_value
from aifjax.traffic.aif_reference import AIFTrace
from aifjax.traffic.controller import Controller
from aifjax.traffic.model import (
    PaperSettings,
    TrafficModel,
    controller_rollout,
    observation_matrix,
    transitions,
)
from aifjax.traffic.types import ACTION_EW_GREEN, ACTION_NS_GREEN, Observation
from aifjax.types import GaussianObs

Array = jax.Array


class PaperState(NamedTuple):
    log_prior: Array  # (D, S) carried log prior (may hold -inf)


class Planner(NamedTuple):
    """Model-derived constants of one step (pure functions of the TrafficModel)."""

    trans: Array  # (A, D, S, S)
    log_pref: Array  # (S,) Eq. 7
    kernel: Array  # (S, S) exp(-D_ij) of the MI estimator
    count_means: Array  # (S,)
    gamma: Array
    lam: Array


def _gaussian_obs(model: TrafficModel) -> GaussianObs:
    # The TrafficModel was validated when it was built; factor it directly (this runs under jit,
    # where the core's construction-time value checks do not apply).
    chol = jnp.linalg.cholesky(model.sigmas)
    log_det = 2.0 * jnp.sum(jnp.log(jnp.diagonal(chol, axis1=-2, axis2=-1)), axis=-1)
    return GaussianObs(means=model.means, covs=model.sigmas, chol=chol, log_det=log_det)


def planner(model: TrafficModel, mi_estimator: str = "kl") -> Planner:
    obs = _gaussian_obs(model)
    return Planner(
        trans=transitions(model),
        log_pref=gaussian_log_preference(obs, model.pref_mean, model.pref_cov),
        kernel=gaussian_mi_table(obs, mi_estimator).kernel,
        count_means=model.means[:, 0],
        gamma=model.gamma,
        lam=model.lam,
    )


def load_shares(weights: Array) -> Array:
    """(D,) w / sum(w), equal shares when the total load is 0."""
    total = jnp.sum(weights)
    safe = jnp.where(total > 0, total, 1.0)
    return jnp.where(total > 0, weights / safe, jnp.full_like(weights, 1.0 / weights.shape[0]))


def one_step_terms(p: Planner, belief: Array, weights: Array, rescale: bool):
    """(PV (A,), EV (A,), q (A, D, S)) of one step from ``belief`` (D, S) under each action."""
    q = jnp.einsum("ds,adst->adt", belief, p.trans)
    share = load_shares(weights)
    pv_dir = jax.vmap(jax.vmap(lambda b: pragmatic_value(b, p.log_pref)))(q)  # (A, D)
    pv = pv_dir @ share
    ev = jnp.sum(jax.vmap(jax.vmap(lambda b: kernel_mixture_mi(b, p.kernel)))(q), axis=1)
    if rescale:
        pv = pv / _nonzero(jnp.abs(jnp.sum(pv)))
        ev = ev / _nonzero(jnp.abs(jnp.sum(ev)))
    return pv, ev, q


def _nonzero(x: Array) -> Array:
    return jnp.where(x > 0, x, 1.0)


def score_fn(rescale: bool) -> ax.ScoreFn:
    """The one-step scoring as an ``aifjax.ScoreFn``: params = Planner, belief (D, S), aux = the
    weights w (D,); components (PV, EV); the next weights: expected counts q . MEANS[:, 0]."""

    def score(p: Planner, belief: Array, weights: Array) -> ax.OneStep:
        pv, ev, q = one_step_terms(p, belief, weights, rescale)
        return ax.OneStep(
            g=-(pv + p.lam * ev), components=(pv, ev), next_belief=q, next_aux=q @ p.count_means
        )

    return score


def policy_value(
    p: Planner,
    posterior: Array,
    weights: Array,
    prefix: Array,
    horizon: int,
    rescale: bool,
) -> tuple[Array, Array]:
    """Discounted (PV sum, EV sum) of the policy ``prefix`` (k,) + greedy continuation: the
    core's lagged greedy rollout (the greedy action at step t is the least-G action of step t-1),
    which stops scoring once its carry repeats (``RolloutConfig.cycle``)."""
    discounts = p.gamma ** jnp.arange(horizon)
    cfg = controller_rollout(horizon)
    out = ax.greedy_rollout(score_fn(rescale), cfg, p, posterior, weights, prefix, discounts)
    return out.components


def filter_posterior(model: TrafficModel, log_prior: Array, obs: Observation) -> Array:
    """(D, S) exact log posterior of each direction (SPEC 6.3 filtering)."""
    gobs = _gaussian_obs(model)
    o = observation_matrix(model, obs.count, obs.co2, obs.bus)
    loglik = jax.vmap(lambda x: mvn_log_pdf(gobs, x))(o)
    return jax.vmap(log_update)(log_prior, loglik)


def make_aif(
    horizon: int = 500, depth: int = 1, rescale: bool = False, mi_estimator: str = "kl"
) -> Controller:
    """The SPEC 6.3 controller; params is a `TrafficModel`, state a `PaperState`.

    ``mi_estimator``: "kl" (upper bound), "bhattacharyya" (lower bound) or "mean".
    """
    # validates every option, naming it
    PaperSettings(horizon=horizon, depth=depth, rescale=rescale, mi_estimator=mi_estimator)
    prefixes = jnp.asarray(
        np.array(np.meshgrid(*[[0, 1]] * depth, indexing="ij")).reshape(depth, -1).T, jnp.int32
    )  # (P, k), lexicographic: the first half starts with NS

    def init(params: TrafficModel) -> PaperState:
        return PaperState(log_prior=jnp.log(jnp.asarray(params.initial_belief)))

    def step(
        key: Array, params: TrafficModel, state: PaperState, obs: Observation
    ) -> tuple[PaperState, Array, AIFTrace]:
        del key  # deterministic
        for field in ("count", "co2", "bus"):
            shape = jnp.shape(getattr(obs, field))
            if shape != (2,):
                raise ValueError(f"aif: obs.{field} must have shape (2,), got {shape}")
        p = planner(params, mi_estimator)
        log_post = filter_posterior(params, state.log_prior, obs)
        post = jnp.exp(log_post)
        weights = jnp.asarray(obs.count).astype(post.dtype)
        pv, ev = jax.vmap(lambda pre: policy_value(p, post, weights, pre, horizon, rescale))(
            prefixes
        )
        g = -(pv + p.lam * ev)  # (P,)
        half = prefixes.shape[0] // 2
        best = jnp.stack([jnp.argmin(g[:half]), half + jnp.argmin(g[half:])])  # per first action
        g_a, pv_a, ev_a = g[best], pv[best], ev[best]
        action = jnp.where(g_a[0] <= g_a[1], ACTION_NS_GREEN, ACTION_EW_GREEN).astype(jnp.int32)
        pv0, ev0, q0 = one_step_terms(p, post, weights, rescale)
        log_next = jax.vmap(log_predict)(log_post, p.trans[action])
        trace = AIFTrace(
            posterior=post,
            predicted=q0,
            pv_first=pv0,
            ev_first=ev0,
            pv=pv_a,
            ev=ev_a,
            G=g_a,
            lam=jnp.asarray(p.lam, post.dtype),
            action=action,
        )
        return PaperState(log_prior=log_next), action, trace

    return Controller(name="aif", light_policy="every_tick", init=init, step=step)
