"""Active inference on any network: one agent per light, with a generative model learned from the
network (`traffic_control.aif_net_fit`, fitted by `closedloop.netfit`).

Per light, one factor per green phase p (the demand that phase serves), K congestion levels each:

- Observation o_p = the phase's lane measurements summed over the lanes it serves (its features:
  RESCO queue, wait, detected count, ...), o_p | s_p = j ~ N(mu_j, Sigma_j), one likelihood per
  map (SPEC 6.1's Gaussian form, through the sensor channel); level j = a bin of the phase's
  queue (or count) in the recorded ticks.
- Transitions per factor conditioned on its phase's fate at a decision from the shown green c to
  the chosen green a (`aif_net_fit.transition_condition`): green (stays), entering (RESCO's yellow
  first, then green), leaving (yellow, then red), red. So a switch's yellow cost is in the model:
  an entering phase drains less than one that stays green.
- Preference: Eq. 7, log P(s_j) = E_{N(mu_j, Sigma_j)}[log N(o; mu*, Sigma*)], Sigma* = a multiple
  of level 0's covariance (the paper's Sigma* = SIGMAS[0]).
- Policies: each first action (or each of the P^depth prefixes) followed by the greedy
  continuation to the horizon (`aifjax.rollout.greedy_rollout`); at each step, from the belief b
  (P, K) and the current green c (carried along the rollout), G_a = -(PV_a + lambda EV_a) by
  `aifjax.efe.one_step_efe` with PV weighted by the phases' load shares (the observed label
  measurement, then its expectation under the predicted belief) or equally; phases that are
  padding or serve no observed lane are never chosen.
- Online (`make_aif_net_online`): the transition concentrations are carried in the state, start
  at ``strength`` x the fitted kernel, and learn from the agent's own posteriors around each
  decision (`aifjax.learning.learn_transitions` per factor, with its condition as the action,
  learning rate and forgetting); the planner uses their Dirichlet means.

Params (one light; a map's params have a leading L): `AifNetParams`. Shapes: P phases (factors
and actions), N lanes, K levels, O features, C = 4 conditions.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax.efe import one_step_efe
from aifjax.epistemic import mi_tables
from aifjax.filtering import log_infer_states
from aifjax.learning import dirichlet_mean, learn_transitions
from aifjax.model import make_model
from aifjax.observation import gaussian_obs
from aifjax.preference import gaussian_log_preference
from aifjax.rollout import OneStep, RolloutConfig, greedy_rollout
from aifjax.types import EFETerms, MITable, Model
from traffic_control.aif_net_config import (
    DEFAULT_CONFIG,
    AifNetSettings,
    load_settings,
    settings_from_dict,
)
from traffic_control.aif_net_fit import transition_condition
from traffic_control.aif_scoring import load_shares
from traffic_control.controller import Controller
from traffic_control.network import LaneObs, PhasePlan

Array = jax.Array
NUM_CONDITIONS = 4


class AifNetParams(NamedTuple):
    """One light's model (leaves; a map's have a leading L)."""

    model: Model  # F = P factors: Gaussian obs (P, K, O), log_preference (P, K), initial (P, K)
    transitions: Array  # (P, C, K, K) the fitted kernels, row = from level
    counts: Array  # (P, C, K, K) initial Dirichlet concentrations (online learning)
    served: Array  # (P, N) 1 where phase p serves observed lane n
    choice: Array  # (P,) bool the agent may pick the phase
    yellow: Array  # (P, P) bool the switch i -> j shows a yellow
    state_load: Array  # (K,) mean label measurement (queue) of each level


class AifNetState(NamedTuple):
    log_prior: Array  # (P, K) carried log prior
    prev: Array  # (P, K) posterior at the last decision
    cond: Array  # (P,) int32 each factor's condition since the last decision (-1: none yet)
    counts: Array  # (P, C, K, K) online: the learned concentrations; else (0,)


class AifNetTrace(NamedTuple):
    posterior: Array  # (P, K)
    level: Array  # (P,) posterior mean level
    pv: Array  # (P,) discounted PV of the best policy starting with each action
    ev: Array  # (P,) its EV
    G: Array  # (P,) its G (+inf: not choosable)
    action: Array  # () int32


def phase_features(served: Array, obs: LaneObs, names: tuple[str, ...]) -> Array:
    """(P, O) each phase's features: the named lane measurements summed over its served lanes."""
    dtype = jnp.result_type(float)
    return jnp.stack([served @ jnp.asarray(getattr(obs, n)).astype(dtype) for n in names], axis=-1)


def _conditions(current: Array, yellow: Array, num: int) -> Array:
    """(A, F) the condition of factor f when the light goes from ``current`` to action a."""
    a = jnp.arange(num)
    yca = yellow[jnp.maximum(current, 0)]  # (A,)
    return transition_condition(jnp, current, a[:, None], a[None, :], yca[:, None])


def score_fn(lam: float, weights: str):
    """The one-step ScoreFn of the rollout: params (model, transitions (P, C, K, K), yellow,
    choice, state_load, the information-gain tables of the model's factors), belief (P, K), aux
    (current green () as a float, loads (P,)).

    Each factor's one-step terms are computed once per condition, by the core's `one_step_efe`
    on the factor alone with the C conditions as its actions (PV_fc, EV_fc, q_fc), and an action
    a takes from factor f the terms of f's condition under a: G_a = -(sum_f w_f PV_f,c(a,f)
    + lambda sum_f EV_f,c(a,f)), the same as predicting every factor through its kernel under a,
    at C x F one-factor predictions a step instead of A x F gathered kernels."""

    def per_factor(model_f: Model, table_f: MITable, belief_f: Array):
        one = jax.tree.map(lambda x: x[None], model_f)  # a one-factor model, actions = conditions
        w = jnp.ones((1,), belief_f.dtype)
        comps, q = one_step_efe(one, belief_f[None], w, lam, table=jax.tree.map(
            lambda x: x[None], table_f))  # fmt: skip
        return comps.utility, comps.info_gain, q[:, 0]  # (C,), (C,), (C, K)

    def score(params, belief: Array, aux) -> OneStep:
        model, trans, yellow, choice, state_load, table = params
        current, loads = aux  # the green as a float: the rollout selects carries by sums
        current = current.astype(jnp.int32)
        n = belief.shape[0]
        pick = jax.nn.one_hot(_conditions(current, yellow, n), NUM_CONDITIONS, dtype=belief.dtype)
        pv_fc, ev_fc, q_fc = jax.vmap(per_factor)(model._replace(transitions=trans), table, belief)
        if weights == "load":
            w = load_shares(jnp.where(choice, loads, 0.0))
        else:
            w = choice / jnp.maximum(jnp.sum(choice), 1)
        pv = jnp.einsum("afc,fc->a", pick, pv_fc * w.astype(belief.dtype)[:, None])
        ev = jnp.einsum("afc,fc->a", pick, ev_fc)
        g = jnp.where(choice, -(pv + lam * ev), jnp.inf)
        q = jnp.einsum("afc,fck->afk", pick, q_fc)
        nxt = (jnp.arange(n, dtype=belief.dtype), q @ state_load)
        return OneStep(g=g, components=EFETerms(utility=pv, info_gain=ev, g=g), next_belief=q,
                       next_aux=nxt)  # fmt: skip

    return score


def score_fn_gathered(lam: float, weights: str):
    """`score_fn` by gathering each action's kernels (A, F, K, K) (the direct form; a test
    oracle)."""

    def score(params, belief: Array, aux) -> OneStep:
        model, trans, yellow, choice, state_load, table = params
        current, loads = aux
        current = current.astype(jnp.int32)
        n = belief.shape[0]
        cond = _conditions(current, yellow, n)  # (A, F)
        per_action = trans[jnp.arange(n)[None, :], cond]  # (A, F, K, K)
        m = model._replace(transitions=jnp.swapaxes(per_action, 0, 1))
        if weights == "load":
            w = load_shares(jnp.where(choice, loads, 0.0))
        else:
            w = choice / jnp.maximum(jnp.sum(choice), 1)
        comps, q = one_step_efe(m, belief, w.astype(belief.dtype), lam, table=table)
        g = jnp.where(choice, comps.g, jnp.inf)
        nxt = (jnp.arange(n, dtype=belief.dtype), q @ state_load)
        return OneStep(g=g, components=comps._replace(g=g), next_belief=q, next_aux=nxt)

    return score


def make_aif_net(
    online: bool = False,
    settings: AifNetSettings | str | Path | None = None,
    *,
    gathered: bool = False,
) -> Controller:
    """The network AIF controller for one light; params `AifNetParams`, state `AifNetState`.

    ``settings``: the aif_net settings (default configs/models/aif_net.toml): [fit] features,
    [model] horizon, depth, lam, gamma, weights, [online] lr, forget."""
    if not isinstance(settings, AifNetSettings):
        settings = load_settings(settings or DEFAULT_CONFIG)
    names = tuple(settings.fit.features)
    ms, on = settings.model, settings.online
    config = RolloutConfig(horizon=ms.horizon, discount=ms.gamma)
    score = (score_fn_gathered if gathered else score_fn)(ms.lam, ms.weights)
    label = settings.fit.label
    count_dim = names.index(label) if label in names else None

    def init(params: AifNetParams) -> AifNetState:
        p = params.model.initial.shape[0]
        return AifNetState(
            log_prior=jnp.log(params.model.initial),
            prev=params.model.initial,
            cond=jnp.full((p,), -1, jnp.int32),
            counts=params.counts if online else jnp.zeros((0,), params.counts.dtype),
        )

    def step(key: Array, params: AifNetParams, state: AifNetState, obs: LaneObs):
        del key  # deterministic
        n_p = params.choice.shape[0]
        o = phase_features(params.served, obs, names)
        log_post = log_infer_states(params.model, state.log_prior, o)
        post = jnp.exp(log_post)
        if online:
            learn = jax.vmap(lambda c, q0, q1, a: learn_transitions(
                c, q0, q1, a, lr=on.lr, forget=on.forget))  # fmt: skip
            counts = learn(state.counts, state.prev, post, state.cond)
            trans = dirichlet_mean(counts, -1)
        else:
            counts, trans = state.counts, params.transitions
        if count_dim is None:
            loads = post @ params.state_load
        else:
            loads = o[:, count_dim]
        current = jnp.asarray(obs.phase, jnp.int32)
        tables = mi_tables(params.model.obs, ms.mi_estimator)  # once a decision, every step's
        sp = (params.model, trans, params.yellow, params.choice, params.state_load, tables)
        prefixes = _prefixes(n_p, ms.depth)

        def policy(prefix):
            aux = (current.astype(post.dtype), loads)
            return greedy_rollout(score, config, sp, post, aux, prefix).components

        comps = jax.vmap(policy)(prefixes)
        ok = jnp.all(params.choice[prefixes], axis=1)
        g = jnp.where(ok, comps.g, jnp.inf)  # (P^depth,)
        per_first = g.reshape(n_p, -1)
        best = jnp.argmin(per_first, axis=1) + jnp.arange(n_p) * per_first.shape[1]
        g_a = jnp.where(params.choice, g[best], jnp.inf)
        action = jnp.argmin(g_a).astype(jnp.int32)
        cond = _conditions(current, params.yellow, n_p)[action]
        cond = jnp.where(jnp.any(params.served > 0, axis=1), cond, -1).astype(jnp.int32)
        kernel = trans[jnp.arange(n_p), jnp.maximum(cond, 0)]  # (P, K, K)
        predicted = jnp.einsum("pk,pkj->pj", post, kernel)
        new = AifNetState(log_prior=jnp.log(predicted), prev=post, cond=cond, counts=counts)
        levels = jnp.arange(post.shape[1], dtype=post.dtype)
        trace = AifNetTrace(
            posterior=post, level=post @ levels, pv=comps.utility[best],
            ev=comps.info_gain[best], G=g_a, action=action,
        )  # fmt: skip
        return new, action, trace

    return Controller(
        name="aif_net_online" if online else "aif_net", light_policy="every_tick", init=init,
        step=step,
    )  # fmt: skip


def make_aif_net_online(settings: AifNetSettings | str | Path | None = None) -> Controller:
    """`make_aif_net` with online Dirichlet learning of the transitions."""
    return make_aif_net(online=True, settings=settings)


def _prefixes(num: int, depth: int) -> Array:
    """(num^depth, depth) every action prefix, lexicographic (first action major)."""
    grid = np.stack(np.meshgrid(*[np.arange(num)] * depth, indexing="ij"), -1)
    return jnp.asarray(grid.reshape(-1, depth), jnp.int32)


# --- the fitted model file -------------------------------------------------------------------


def write_model_file(path: str | Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]):
    """The fitted arrays and how they were made (``meta``, JSON) as one .npz, written atomically."""
    path = Path(path)
    tmp = path.with_suffix(".tmp.npz")
    np.savez(tmp, meta=np.asarray(json.dumps(meta, sort_keys=True)), **arrays)
    tmp.replace(path)


def read_model_file(path: str | Path) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
    """(arrays, meta) of a fitted model file."""
    with np.load(Path(path), allow_pickle=False) as z:
        arrays = {k: z[k] for k in z.files if k != "meta"}
        meta = json.loads(str(z["meta"]))
    return arrays, meta


def light_params(
    plans: PhasePlan, arrays: dict[str, np.ndarray], settings: AifNetSettings
) -> AifNetParams:
    """Every light's `AifNetParams` (leading L) from the map's plans and the fitted arrays."""
    inbound = np.asarray(plans.inbound)
    n_l, n_p, _ = inbound.shape
    trans = np.asarray(arrays["transitions"], np.float64)
    if trans.shape[:2] != (n_l, n_p):
        raise ValueError(
            f"fitted model: transitions are for {trans.shape[:2]} (lights, phases), the map's "
            f"plans have {(n_l, n_p)}"
        )
    means, covs = np.asarray(arrays["means"]), np.asarray(arrays["covs"])
    k, o = means.shape
    if o != len(settings.fit.features):
        raise ValueError(f"fitted model: {o} features, settings name {settings.fit.features}")
    served = ((inbound > 0) & np.asarray(plans.lane_mask)[:, None, :]).astype(np.float64)
    choice = np.asarray(plans.valid, bool) & (served.sum(axis=-1) > 0)
    obs = gaussian_obs(means, covs)
    pref_mean = np.asarray(settings.model.pref_mean or np.zeros(o), np.float64)
    log_pref = np.asarray(
        gaussian_log_preference(obs, pref_mean, settings.model.pref_cov_scale * covs[0])
    )
    initial = np.asarray(arrays["initial"], np.float64)
    models = []
    for light in range(n_l):
        init = np.where(choice[light][:, None], initial[None], np.eye(k)[0][None])
        models.append(
            make_model(
                [obs] * n_p,
                np.broadcast_to(np.eye(k), (n_p, n_p, k, k)),
                np.broadcast_to(log_pref, (n_p, k)),
                init,
            )
        )
    model = jax.tree.map(lambda *xs: np.stack([np.asarray(x) for x in xs]), *models)
    return AifNetParams(
        model=model,
        transitions=trans,
        counts=settings.online.strength * trans,
        served=served,
        choice=choice,
        yellow=np.asarray(arrays["yellow"], bool),
        state_load=np.broadcast_to(np.asarray(arrays["state_load"], np.float64), (n_l, k)),
    )


def network_params(plans: PhasePlan, path: str | Path) -> AifNetParams:
    """The registry's hook: every light's params from the map's plans and its fitted model file
    (the settings it records)."""
    arrays, meta = read_model_file(path)
    settings = settings_from_dict(meta["settings"], f"{path} (meta.settings)")
    return light_params(plans, arrays, settings)
