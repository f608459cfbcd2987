"""aifjax: a pure-functional JAX core for active inference.

Generic maths at the top level (factorised discrete-state models with Gaussian or categorical
observations, log-space filtering, pragmatic and epistemic value, expected free energy by
enumeration or greedy rollout, an optax-like ``Agent``, fitting). Beside it, pymdp 1.0's model
class: categorical POMDPs with several modalities per factor and factor / control dependencies
(``aifjax.mdp``, its learning agent ``aifjax.mdp_agent``); the policy posterior and action
selection (``aifjax.policy``); learning (``aifjax.learning``: Dirichlet counts of likelihoods and
transitions with a rate and forgetting, novelty, Normal-Inverse-Wishart learning of Gaussians);
smoothing over a window (``aifjax.smoothing``). The top level holds what a model is built, run and
learned with; variants and performance knobs stay in the submodules: ``aifjax.observation``,
``aifjax.filtering`` (update, predict, log-space forms), ``aifjax.preference``,
``aifjax.epistemic`` (MI estimators and tables), ``aifjax.efe`` (one-step terms, score
functions, enumerated policies, contractions), ``aifjax.rollout`` (greedy rollouts, their choice
rule and cycle check), ``aifjax.agent``, ``aifjax.types``. Names that the factorised and the
categorical-POMDP modules share (``infer_states``, ``enumerate_policies``, ``policy_efe``) are
the factorised ones here; the POMDP ones stay in ``aifjax.mdp``.
"""

from aifjax.agent import Agent, AgentConfig, AgentState, AgentTrace, make_agent
from aifjax.efe import (
    enumerate_policies,
    enumerated_efe,
    exhaustive_efe,
    model_score_fn,
    one_step_efe,
)
from aifjax.epistemic import information_gain
from aifjax.filtering import infer_states, log_infer_states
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
    PolicyTerms,
    Structure,
    all_policies_efe,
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
from aifjax.policy import action_marginals, policy_posterior, select_actions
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
from aifjax.types import CategoricalObs, EFEComponents, GaussianObs, Model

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
    "EFEComponents",
    "GaussianObs",
    "Learned",
    "Model",
    "OneStep",
    "PolicyTerms",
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
    "dirichlet_mean",
    "enumerate_policies",
    "enumerated_efe",
    "exhaustive_efe",
    "fit_gaussians",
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
    "log_infer_states",
    "log_likelihood",
    "make_agent",
    "make_discrete_agent",
    "make_discrete_model",
    "make_model",
    "model_score_fn",
    "niw_prior",
    "one_step_efe",
    "policy_posterior",
    "select_actions",
    "smooth",
]

# C, D and E learning, exact HMM inference in parallel time, the agent-environment loop
from aifjax import envs, hmm, loop
from aifjax.hmm import HMMFilter, HMMPosterior, hmm_filter, hmm_smooth
from aifjax.learning import (
    PriorCounts,
    learn_habits,
    learn_initial,
    learn_preferences,
    log_dirichlet_mean,
)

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
