"""aifjax: a pure-functional JAX core for active inference.

Generic maths at the top level (factorised discrete-state models with Gaussian or categorical
observations, log-space filtering, pragmatic and epistemic value, expected free energy by
enumeration or greedy rollout, an optax-like ``Agent``, fitting); the paper's traffic instance
lives in ``traffic_control``. Beside it, pymdp 1.0's model class: categorical POMDPs with several
modalities per factor and factor / control dependencies (``aifjax.mdp``, its learning agent
``aifjax.mdp_agent``); the policy posterior and action selection (``aifjax.policy``); learning
(``aifjax.learning``: Dirichlet counts of likelihoods and transitions with a rate and forgetting,
novelty, Normal-Inverse-Wishart learning of Gaussians); smoothing over a window
(``aifjax.smoothing``). Concept pages: docs/. The top level holds what a model is built and run
with; variants and performance knobs stay in the submodules: ``aifjax.observation``,
``aifjax.filtering`` (update, predict, log-space forms), ``aifjax.preference``,
``aifjax.epistemic`` (MI estimators and tables), ``aifjax.efe`` (one-step terms, score
functions, enumerated policies, contractions), ``aifjax.rollout`` (greedy rollouts and their
cycle check), ``aifjax.agent``, ``aifjax.types``.
"""

from aifjax.agent import Agent, AgentConfig, AgentTrace, make_agent
from aifjax.efe import (
    enumerate_policies,
    exhaustive_efe,
    model_score_fn,
    one_step_efe,
)
from aifjax.epistemic import information_gain
from aifjax.filtering import infer_states
from aifjax.fitting import fit_gaussians
from aifjax.learning import dirichlet_mean, learn_likelihood, learn_transitions
from aifjax.mdp import make_discrete_model
from aifjax.mdp_agent import DiscreteAgentConfig, make_discrete_agent
from aifjax.model import make_model
from aifjax.observation import categorical_obs, gaussian_obs, log_likelihood
from aifjax.policy import policy_posterior, select_actions
from aifjax.preference import categorical_log_preference, gaussian_log_preference
from aifjax.rollout import OneStep, RolloutConfig, ScoreFn, greedy_efe
from aifjax.smoothing import smooth
from aifjax.types import CategoricalObs, EFEComponents, GaussianObs, Model

__all__ = [
    "Agent",
    "AgentConfig",
    "AgentTrace",
    "CategoricalObs",
    "DiscreteAgentConfig",
    "EFEComponents",
    "GaussianObs",
    "Model",
    "OneStep",
    "RolloutConfig",
    "ScoreFn",
    "categorical_log_preference",
    "categorical_obs",
    "dirichlet_mean",
    "enumerate_policies",
    "exhaustive_efe",
    "fit_gaussians",
    "gaussian_log_preference",
    "gaussian_obs",
    "greedy_efe",
    "infer_states",
    "information_gain",
    "learn_likelihood",
    "learn_transitions",
    "log_likelihood",
    "make_agent",
    "make_discrete_agent",
    "make_discrete_model",
    "make_model",
    "model_score_fn",
    "one_step_efe",
    "policy_posterior",
    "select_actions",
    "smooth",
]
