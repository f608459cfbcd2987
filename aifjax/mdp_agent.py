"""An active-inference agent for categorical POMDPs (``aifjax.mdp``), with learning.

One step, in pymdp 1.0's order (``pymdp.envs.rollout.infer_and_plan``):
  1. infer: q(s) from the carried prior and the outcomes (exact or FPI, ``mdp.infer_states``);
  2. plan: G of every policy under the current parameters, q(pi) = softmax(-gamma G + log E);
  3. learn: Dirichlet steps of the learned likelihoods (every step) and transitions (from the
     second step: they need the previous posterior and action), with rate and forgetting;
  4. act: first-action marginals per control factor, argmax or a draw at precision alpha
     (``aifjax.policy.choose_actions``: pymdp's "marginal" or "full" sampling mode);
  5. carry the prior: q(s) predicted through the action by the updated transitions.

Interface as ``aifjax.agent``: ``init(model, learned=None) -> state``;
``step(key, model, state, obs) -> (state, action, trace)``. The model passed to ``step`` holds
what is not learned (C, D, fixed A and B); learned parameters travel in the state, so a batch of
agents shares one model (``in_axes=None``) and learns apart. ``init`` and ``step`` are
module-level functions bound to the config (``functools.partial``), so an agent pickles
(``aifjax.agent.save`` / ``load``).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax.numpy as jnp
import numpy as np

from aifjax import learning, mdp
from aifjax import validation as v
from aifjax.policy import (
    SamplingMode,
    Selection,
    choose_actions,
    enumerate_policies,
    policy_posterior,
)
from aifjax.types import Array, EFETerms


@dataclass(frozen=True)
class DiscreteAgentConfig:
    """Hyperparameters (static), pymdp's names and defaults. gamma: policy precision; alpha:
    action precision (stochastic selection); selection and sampling_mode: see
    ``aifjax.policy``; novelty: add the parameter information gain of the learned parameters to
    G; validate: check each step's outcomes and model under ``jit`` with ``checkify`` (wrap the
    step with ``aifjax.checked``; shapes are checked always, concrete values always)."""

    depth: int = 1
    gamma: float = 16.0
    alpha: float = 16.0
    selection: Selection = "deterministic"
    sampling_mode: SamplingMode = "marginal"
    num_iter: int = 16
    use_utility: bool = True
    use_info_gain: bool = True
    novelty: bool = False
    lr_a: float = 1.0
    lr_b: float = 1.0
    lr_c: float = 1.0  # rates of C, D, E learning (state.counts, aifjax.learning.PriorCounts)
    lr_d: float = 1.0
    lr_e: float = 1.0
    forget: float = 1.0
    validate: bool = False

    def __post_init__(self) -> None:
        if self.selection not in ("deterministic", "stochastic"):
            raise ValueError(
                f"selection must be 'deterministic' or 'stochastic', got {self.selection!r}"
            )
        if self.sampling_mode not in ("marginal", "full"):
            raise ValueError(
                f"sampling_mode must be 'marginal' or 'full', got {self.sampling_mode!r}"
            )
        if int(self.depth) < 1 or int(self.num_iter) < 1:
            raise ValueError(f"depth and num_iter must be >= 1, got {self.depth}, {self.num_iter}")
        if not 0.0 < float(self.forget) <= 1.0:
            raise ValueError(f"forget must lie in (0, 1], got {self.forget}")


class DiscreteState(NamedTuple):
    """What a ``DiscreteAgent`` carries from one step to the next (``init`` builds it)."""

    prior: tuple[Array, ...]  # (S_f,) belief before the next outcome
    posterior: tuple[Array, ...]  # (S_f,) last posterior (for transition learning)
    action: Array  # (C,) int32 last action, -1 before the first
    learned: mdp.Learned  # Dirichlet concentrations (None where not learned)
    step: Array  # () int32
    counts: learning.PriorCounts | None = None  # C, D, E concentrations (None: not learned)


class DiscreteTrace(NamedTuple):
    """Why an action was chosen: beliefs, every policy's EFE terms, q(pi), the marginals."""

    prior: tuple[Array, ...]
    posterior: tuple[Array, ...]
    terms: EFETerms  # (P,) leaves
    q_pi: Array  # (P,)
    marginals: tuple[Array, ...]  # (U_c,) first-action marginal of each control factor
    action: Array  # (C,) int32


class DiscreteAgent(NamedTuple):
    """``init(model, learned=None) -> DiscreteState``; ``step(key, model, state, obs) ->
    (state, action (C,), DiscreteTrace)``; ``policies`` (P, K, C) the policies it scores."""

    init: Callable[..., DiscreteState]
    step: Callable[..., tuple[DiscreteState, Array, DiscreteTrace]]
    policies: np.ndarray  # (P, K, C)


def make_discrete_agent(
    st: mdp.Structure | mdp.DiscreteModel,
    config: DiscreteAgentConfig = DiscreteAgentConfig(),
    policies: Array | None = None,
    log_habit: Array | None = None,
) -> DiscreteAgent:
    """Build the agent for models of structure ``st`` (a ``Structure`` or a model); ``policies``
    default to every (depth, C) sequence, ``log_habit`` (P,) to a flat habit E."""
    if isinstance(st, mdp.DiscreteModel):
        st = st.structure
    pols = enumerate_policies(st.num_controls, config.depth) if policies is None else policies
    pols = np.asarray(pols, np.int32)
    if pols.ndim != 3 or pols.shape[2] != len(st.num_controls):
        raise ValueError(
            f"policies must have shape (P, K, C = {len(st.num_controls)}), got shape {pols.shape}"
        )
    if log_habit is not None and np.shape(log_habit) != (pols.shape[0],):
        raise ValueError(
            f"log_habit must have shape (P,) = ({pols.shape[0]},), got shape {np.shape(log_habit)}"
        )
    habit = None if log_habit is None else np.asarray(log_habit)
    return DiscreteAgent(
        init=functools.partial(_init, st),
        step=functools.partial(_step, st, config, pols, habit),
        policies=pols,
    )


def _init(
    st: mdp.Structure,
    model: mdp.DiscreteModel,
    learned: mdp.Learned | None = None,
    counts: learning.PriorCounts | None = None,
) -> DiscreteState:
    if learned is None:
        learned = mdp.Learned((None,) * len(model.likelihoods), (None,) * len(model.initial))
    initial = learning.apply_prior_counts(model, counts).initial  # D from p_D where learned
    return DiscreteState(
        prior=tuple(initial),
        posterior=tuple(initial),
        action=jnp.full((len(st.num_controls),), -1, jnp.int32),
        learned=learned,
        step=jnp.zeros((), jnp.int32),
        counts=counts,
    )


def _step(
    st: mdp.Structure,
    config: DiscreteAgentConfig,
    pols: np.ndarray,
    log_habit: np.ndarray | None,
    key: Array,
    model: mdp.DiscreteModel,
    state: DiscreteState,
    obs: Array,
) -> tuple[DiscreteState, Array, DiscreteTrace]:
    if dataclasses.replace(model.structure, contract=st.contract) != st:
        raise ValueError(f"model.structure {model.structure} is not the agent's structure {st}")
    model = model._replace(structure=st)  # the agent's lowering of the contractions
    if config.validate:
        v.check_step(model, obs)
    flags = {"use_utility": config.use_utility, "use_info_gain": config.use_info_gain}
    current = learning.apply_prior_counts(mdp.learned_model(model, state.learned), state.counts)
    qs = mdp.infer_states(current, state.prior, obs, config.num_iter)
    novelty = state.learned if config.novelty else None
    terms = mdp.all_policies_efe(current, qs, pols, novelty, **flags)
    habit = None if log_habit is None else jnp.asarray(log_habit, terms.g.dtype)
    if state.counts is not None and state.counts.p_e is not None:
        habit = learning.log_dirichlet_mean(state.counts.p_e)  # the learned habit replaces E
    q_pi = policy_posterior(terms.g, config.gamma, habit)
    learned = mdp.learn(
        model,
        state.learned,
        obs,
        qs,
        state.posterior,
        state.action,
        lr_a=config.lr_a,
        lr_b=config.lr_b,
        forget=config.forget,
    )
    action, marginals = choose_actions(
        key, q_pi, pols, st.num_controls, config.selection, config.alpha, config.sampling_mode
    )
    if state.counts is not None:  # C and E every step, D at the first (aifjax.learning)
        rates = {"lr_c": config.lr_c, "lr_d": config.lr_d, "lr_e": config.lr_e}
        counts = learning.learn_prior_counts(
            state.counts, obs, qs, q_pi, state.step == 0, **rates, forget=config.forget
        )
    updated = mdp.learned_model(model, learned)
    new_state = DiscreteState(
        prior=mdp.predict(updated, qs, action),
        posterior=qs,
        action=action,
        learned=learned,
        step=state.step + 1,
        counts=None if state.counts is None else counts,
    )
    trace = DiscreteTrace(state.prior, qs, terms, q_pi, marginals, action)
    return new_state, action, trace
