"""An optax-like active-inference agent: ``init`` / ``step`` as pure functions in a NamedTuple.

One step: infer states (log-space Bayes update of the carried prior with the
observation), plan (expected free energy of every policy: exhaustive to depth K, or each first
action followed by a greedy continuation to horizon H), act (``aifjax.policy.choose_actions``
on q(pi) = softmax(-gamma G + log E): pymdp's "marginal" or "full" sampling mode, argmax or a
draw at action precision alpha), optionally learn the transitions (Dirichlet counts from the
pair of posteriors around the last action, ``aifjax.learning``), and carry the prior for the
next step (the posterior predicted through the chosen action).

Interface (STYLE): ``init(model) -> state``; ``step(key, model, state, obs) -> (state, action,
trace)``, key first. Write it for one simulation and batch with ``jax.vmap`` (``in_axes=None`` for
a shared model). ``init`` and ``step`` are module-level functions bound to the config with
``functools.partial``, so an agent pickles: ``save(path, agent, state)`` / ``load(path)``
(either agent class). Shapes: F factors, S states, A joint actions, P policies.
"""

from __future__ import annotations

import functools
import pickle
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Literal, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax import validation as v
from aifjax.efe import (
    Contraction,
    enumerated_efe,
    model_score_fn,
    one_step_efe,
)
from aifjax.epistemic import MIEstimator, mi_tables
from aifjax.filtering import infer_states
from aifjax.learning import dirichlet_mean, learn_model_transitions
from aifjax.policy import SamplingMode, choose_actions, enumerate_policies, policy_posterior
from aifjax.rollout import RolloutConfig, greedy_efe
from aifjax.types import Array, EFETerms, Model


@dataclass(frozen=True)
class AgentConfig:
    """Structure and hyperparameters of an ``Agent`` (static; holds no arrays).

    planner: "greedy" (each first action then a greedy continuation to ``horizon``) or
      "exhaustive" (all A^depth action sequences).
    horizon: H of the greedy planner. depth: K of the exhaustive planner.
    discount: step t of a policy weighted discount^t. lam: epistemic weight lambda in
      G = -(utility + lam info_gain).
    gamma: policy precision of q(pi) = softmax(-gamma G + log E) (pymdp's gamma, 16).
    selection, sampling_mode, alpha: how the action is chosen from q(pi) (``aifjax.policy``):
      "deterministic" (argmax) or "stochastic" (a draw at action precision alpha, 16 as pymdp),
      from the first-action marginal ("marginal") or from q(pi) itself ("full").
    mi_estimator: the Gaussian information-gain estimator (``aifjax.epistemic``).
    learn_transitions: learn ``transitions`` from the agent's own posteriors: the state then
      carries Dirichlet counts ``p_b`` (F, A, S, S) (``init(model, p_b)``; default: the model's
      transitions times ``prior_counts``) and the model's transitions are replaced by their
      mean each step. lr, forget: learning rate eta and forgetting factor omega
      (``aifjax.learning.learn_transitions``).
    validate: check the model and each observation under ``jit`` with ``checkify`` (wrap the
      step with ``aifjax.checked``); shapes and concrete values are checked always.
    unroll: scan unroll of the greedy rollout (performance only).
    cycle, cycle_from: stop scoring a greedy rollout once its carry repeats (see
      ``RolloutConfig.cycle``; 0 = off; performance only: the same actions, sums to rounding).
    contract: lowering of the small contractions, "dot" or "fused" (performance only; see
      ``aifjax.efe.Contraction``: "fused" is faster for unbatched calls on CPU, "dot" in batches).
    """

    planner: Literal["greedy", "exhaustive"] = "greedy"
    horizon: int = 500
    depth: int = 1
    discount: float = 0.99
    lam: float = 0.5
    gamma: float = 16.0
    selection: Literal["deterministic", "stochastic"] = "deterministic"
    sampling_mode: SamplingMode = "marginal"
    alpha: float = 16.0
    mi_estimator: MIEstimator = "kl"
    unroll: int = 5
    cycle: int = 0
    cycle_from: int = 0
    contract: Contraction = "dot"
    learn_transitions: bool = False
    lr: float = 1.0
    forget: float = 1.0
    prior_counts: float = 1.0
    validate: bool = False

    def __post_init__(self) -> None:
        if self.planner not in ("greedy", "exhaustive"):
            raise ValueError(f"planner must be 'greedy' or 'exhaustive', got {self.planner!r}")
        if self.selection not in ("deterministic", "stochastic"):
            raise ValueError(
                f"selection must be 'deterministic' or 'stochastic', got {self.selection!r}"
            )
        if self.sampling_mode not in ("marginal", "full"):
            raise ValueError(
                f"sampling_mode must be 'marginal' or 'full', got {self.sampling_mode!r}"
            )
        if self.mi_estimator not in ("kl", "bhattacharyya", "mean"):
            raise ValueError(
                f"mi_estimator must be 'kl', 'bhattacharyya' or 'mean', got {self.mi_estimator!r}"
            )
        if self.contract not in ("dot", "fused"):
            raise ValueError(f"contract must be 'dot' or 'fused', got {self.contract!r}")
        if int(self.depth) < 1:
            raise ValueError(f"depth must be >= 1, got {self.depth}")
        if not float(self.gamma) > 0:
            raise ValueError(f"gamma (the policy precision) must be > 0, got {self.gamma}")
        if not float(self.alpha) > 0 or not float(self.prior_counts) > 0:
            raise ValueError(
                f"alpha and prior_counts must be > 0, got {self.alpha}, {self.prior_counts}"
            )
        if not 0.0 < float(self.forget) <= 1.0:
            raise ValueError(f"forget must lie in (0, 1], got {self.forget}")
        if not float(self.lam) >= 0:
            raise ValueError(f"lam must be >= 0, got {self.lam}")
        self.rollout()  # horizon, discount, unroll and the cycle check are checked by RolloutConfig

    def rollout(self) -> RolloutConfig:
        """The greedy planner's rollout structure."""
        return RolloutConfig(
            horizon=self.horizon,
            discount=self.discount,
            unroll=self.unroll,
            cycle=self.cycle,
            cycle_from=self.cycle_from,
        )


class AgentState(NamedTuple):
    """What an ``Agent`` carries from one step to the next (``init`` builds it)."""

    prior: Array  # (F, S) belief before the next observation
    step: Array  # () int32 number of steps taken
    log_habit: Array | None = None  # (P,) log E over the planner's policies; None: flat
    p_b: Array | None = None  # (F, A, S, S) Dirichlet counts when learning transitions
    posterior: Array | None = None  # (F, S) last posterior (learning transitions)
    action: Array | None = None  # () int32 last action, -1 before the first (learning)


class AgentTrace(NamedTuple):
    """Everything needed to read off why an action was chosen."""

    prior: Array  # (F, S) belief before the observation
    posterior: Array  # (F, S) belief after it
    predicted: Array  # (A, F, S) one-step predicted belief under each action
    one_step: EFETerms  # (A,) leaves: one-step utility, info gain, G of each action
    policies: Array  # (P, K) int32 first actions (greedy: (A, 1)) or action sequences
    policy_efe: EFETerms  # (P,) leaves: utility, info gain, G of each policy (discounted sums)
    action_probs: Array  # (A,) first-action marginal of q(pi)
    action: Array  # () int32 the chosen joint action
    q_pi: Array | None = None  # (P,) q(pi) = softmax(-gamma G + log E)


class Agent(NamedTuple):
    """``init(model, p_b=None) -> AgentState``; ``step(key, model, state, obs) -> (state,
    action, AgentTrace)``, bound to an ``AgentConfig`` by ``make_agent``."""

    init: Callable[..., AgentState]
    step: Callable[[Array, Model, AgentState, Array], tuple[AgentState, Array, AgentTrace]]


def _select(predicted: Array, action: Array) -> Array:
    # predicted (A, F, S) already holds every action's one-step prediction of the posterior
    onehot = jnp.arange(predicted.shape[0], dtype=jnp.int32) == action
    return jnp.sum(jnp.where(onehot[:, None, None], predicted, 0.0), axis=0)


def make_agent(config: AgentConfig = AgentConfig()) -> Agent:
    """Build an ``Agent`` whose ``init``/``step`` are bound to ``config`` (and pickle).

    The pragmatic weights of the factors are equal (the utility is the plain sum over factors);
    a caller that needs other weights or another continuation composes the pieces itself:
    ``aifjax.filtering.log_infer_states``, a ``ScoreFn`` written on ``one_step_efe`` (weights
    carried along the rollout in its aux, for instance) and ``greedy_rollout`` with its
    ``ChoiceFn``.
    """
    return Agent(init=functools.partial(_init, config), step=functools.partial(_step, config))


def _init(config: AgentConfig, model: Model, p_b: Array | None = None) -> AgentState:
    state = AgentState(prior=model.initial, step=jnp.zeros((), jnp.int32))
    if not config.learn_transitions:
        return state
    if p_b is None:
        p_b = model.transitions * config.prior_counts
    if np.shape(p_b) != np.shape(model.transitions):
        raise ValueError(
            f"p_b must have the shape of transitions (F, A, S, S) = "
            f"{np.shape(model.transitions)}, got shape {np.shape(p_b)}"
        )
    return state._replace(
        p_b=jnp.asarray(p_b, model.transitions.dtype),
        posterior=model.initial,
        action=jnp.full((), -1, jnp.int32),
    )


def _plan(
    config: AgentConfig,
    model: Model,
    belief: Array,
    weights: Array,
    table: Any,
    first: tuple[EFETerms, Array],
) -> tuple[np.ndarray, EFETerms]:
    n_act = model.transitions.shape[1]
    if config.planner == "greedy":
        score = model_score_fn(config.lam, config.contract)
        r = greedy_efe(score, config.rollout(), (model, weights, table), belief, None, n_act)
        return np.arange(n_act, dtype=np.int32)[:, None], r.components
    pols = enumerate_policies(n_act, config.depth)
    terms = enumerated_efe(
        model,
        belief,
        config.depth,
        weights,
        discount=config.discount,
        lam=config.lam,
        how=config.contract,
        first=first,
        table=table,
    )
    return pols, terms


def _step(
    config: AgentConfig, key: Array, model: Model, state: AgentState, obs: Array
) -> tuple[AgentState, Array, AgentTrace]:
    n_act = model.transitions.shape[1]
    if config.validate:
        v.check_step(model, obs)
    if config.learn_transitions:
        model = model._replace(transitions=dirichlet_mean(state.p_b, -1))
    posterior = infer_states(model, state.prior, obs)
    weights = jnp.ones(model.transitions.shape[:1], posterior.dtype)
    table = mi_tables(model.obs, config.mi_estimator)  # once per step, shared by every policy
    one, predicted = one_step_efe(
        model, posterior, weights, config.lam, config.contract, table=table
    )
    pols, terms = _plan(config, model, posterior, weights, table, (one, predicted))
    q_pi = policy_posterior(terms.g, config.gamma, state.log_habit)
    action, (probs,) = choose_actions(
        key, q_pi, pols, n_act, config.selection, config.alpha, config.sampling_mode
    )
    action = action[0]
    new_state = state._replace(prior=_select(predicted, action), step=state.step + 1)
    if config.learn_transitions:
        p_b = learn_model_transitions(
            state.p_b,
            state.posterior,
            posterior,
            state.action,
            lr=config.lr,
            forget=config.forget,
        )
        # the prior moves through the updated transitions (as pymdp's rollout does)
        prior = jnp.einsum("fs,fst->ft", posterior, dirichlet_mean(p_b, -1)[:, action])
        new_state = new_state._replace(prior=prior, p_b=p_b, posterior=posterior, action=action)
    trace = AgentTrace(
        prior=state.prior,
        posterior=posterior,
        predicted=predicted,
        one_step=one,
        policies=jnp.asarray(pols),
        policy_efe=terms,
        action_probs=probs,
        action=action,
        q_pi=q_pi,
    )
    return new_state, action, trace


_FORMAT = "aifjax-agent-1"


def save(path: str | Path, agent: Any, state: Any) -> None:
    """Pickle an agent (``Agent`` or ``aifjax.mdp_agent.DiscreteAgent``: its config is in its
    bound ``init``/``step``) and its state (arrays as numpy) to ``path``. A pickle runs code when
    loaded: load only files you trust."""
    payload = {"format": _FORMAT, "agent": agent, "state": jax.device_get(state)}
    with open(path, "wb") as fh:
        pickle.dump(payload, fh, protocol=pickle.HIGHEST_PROTOCOL)


def load(path: str | Path) -> tuple[Any, Any]:
    """(agent, state) saved by ``save``, the state's arrays back on the default device.

    Raises:
      ValueError: the file is not an agent saved by ``save``.
    """
    with open(path, "rb") as fh:
        payload = pickle.load(fh)
    if not isinstance(payload, dict) or payload.get("format") != _FORMAT:
        raise ValueError(f"{path} is not an agent saved by aifjax.save (format {_FORMAT})")
    state = jax.tree.map(jnp.asarray, payload["state"])
    return payload["agent"], state
