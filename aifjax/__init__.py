"""aifjax: a pure-functional JAX core for active inference.

Two model classes with one vocabulary. ``Model`` (``make_model``): factorised discrete-state
models, F independent factors with Gaussian or categorical observations, stacked so that the
per-factor maths is vmapped (the fast path). ``DiscreteModel`` (``make_discrete_model``,
``from_pymdp``): pymdp 1.0's class, categorical POMDPs with several modalities, factor and
control dependencies, Gaussian modalities allowed; a ``Model`` is its special case
(``aifjax.mdp.from_model``). Both constructors return a model; the functions at the top level
take either (``infer_states``, ``predict``, ``free_energy``, ``log_evidence``), and every planner
returns ``EFETerms`` (utility, info_gain, g, novelty). ``gamma`` is the policy precision,
``alpha`` the action precision (16 as pymdp), ``discount`` the weight of later steps.

Beside them: expected free energy by enumeration (``aifjax.efe``) or greedy rollout
(``aifjax.rollout``), the policy posterior and action selection (``aifjax.policy``), the agents
(``aifjax.agent``, ``aifjax.mdp_agent``; ``save``/``load``), learning (``aifjax.learning``),
smoothing (``aifjax.smoothing``), checks under jit (``checked``, ``aifjax.validation``).
Variants and performance knobs stay in the submodules: ``aifjax.observation``,
``aifjax.filtering`` (log-space forms), ``aifjax.preference``, ``aifjax.epistemic`` (MI
estimators and tables), ``aifjax.types``. The API reference is docs/api.md.
"""

from aifjax.agent import Agent, AgentConfig, AgentState, AgentTrace, load, make_agent, save
from aifjax.efe import (
    enumerated_efe,
    exhaustive_efe,
    model_score_fn,
    one_step_efe,
)
from aifjax.epistemic import information_gain, mi_tables
from aifjax.filtering import free_energy, infer_states, log_evidence, log_infer_states, predict
from aifjax.fitting import fit_gaussians
from aifjax.learning import (
    NIW,
    dirichlet_mean,
    learn_gaussian,
    learn_likelihood,
    learn_model_transitions,
    learn_transitions,
    niw_prior,
)
from aifjax.mdp import (
    DiscreteModel,
    Learned,
    Structure,
    all_policies_efe,
    from_model,
    from_pymdp,
    make_discrete_model,
)
from aifjax.mdp_agent import (
    DiscreteAgent,
    DiscreteAgentConfig,
    DiscreteState,
    DiscreteTrace,
    make_discrete_agent,
)
from aifjax.model import make_model
from aifjax.observation import categorical_obs, gaussian_obs, log_likelihood
from aifjax.policy import (
    action_marginals,
    choose_actions,
    enumerate_policies,
    policy_posterior,
    select_actions,
)
from aifjax.preference import categorical_log_preference, gaussian_log_preference
from aifjax.rollout import (
    ChoiceFn,
    OneStep,
    Rollout,
    RolloutConfig,
    ScoreFn,
    argmin_choice,
    greedy_efe,
    greedy_rollout,
)
from aifjax.smoothing import Smoothed, smooth
from aifjax.types import CategoricalObs, EFETerms, GaussianObs, Model
from aifjax.validation import check_model, check_observation, checked

__all__ = [
    "NIW",
    "Agent",
    "AgentConfig",
    "AgentState",
    "AgentTrace",
    "CategoricalObs",
    "ChoiceFn",
    "DiscreteAgent",
    "DiscreteAgentConfig",
    "DiscreteModel",
    "DiscreteState",
    "DiscreteTrace",
    "EFETerms",
    "GaussianObs",
    "Learned",
    "Model",
    "OneStep",
    "Rollout",
    "RolloutConfig",
    "ScoreFn",
    "Smoothed",
    "Structure",
    "action_marginals",
    "all_policies_efe",
    "argmin_choice",
    "categorical_log_preference",
    "categorical_obs",
    "check_model",
    "check_observation",
    "checked",
    "choose_actions",
    "dirichlet_mean",
    "enumerate_policies",
    "enumerated_efe",
    "exhaustive_efe",
    "fit_gaussians",
    "free_energy",
    "from_model",
    "from_pymdp",
    "gaussian_log_preference",
    "gaussian_obs",
    "greedy_efe",
    "greedy_rollout",
    "infer_states",
    "information_gain",
    "learn_gaussian",
    "learn_likelihood",
    "learn_model_transitions",
    "learn_transitions",
    "load",
    "log_evidence",
    "log_infer_states",
    "log_likelihood",
    "make_agent",
    "make_discrete_agent",
    "make_discrete_model",
    "make_model",
    "mi_tables",
    "model_score_fn",
    "niw_prior",
    "one_step_efe",
    "policy_posterior",
    "predict",
    "save",
    "select_actions",
    "smooth",
]

# C, D and E learning, exact HMM inference in parallel time, the agent-environment loop
from aifjax import envs, hmm, loop
from aifjax.hmm import HMMFilter, HMMPosterior, hmm_filter, hmm_smooth
from aifjax.inductive import all_policies_inductive_value, inductive_value, reachability
from aifjax.learning import (
    PriorCounts,
    learn_habits,
    learn_initial,
    learn_preferences,
    log_dirichlet_mean,
)
from aifjax.mcts import MCTSConfig, MCTSResult, mcts_search
from aifjax.sophisticated import SIConfig, SIResult, sophisticated_search

__all__ += [
    "HMMFilter",
    "HMMPosterior",
    "PriorCounts",
    "envs",
    "hmm",
    "hmm_filter",
    "hmm_smooth",
    "learn_habits",
    "learn_initial",
    "learn_preferences",
    "log_dirichlet_mean",
    "loop",
]

__all__ += [
    "MCTSConfig",
    "MCTSResult",
    "SIConfig",
    "SIResult",
    "all_policies_inductive_value",
    "inductive_value",
    "mcts_search",
    "reachability",
    "sophisticated_search",
]
