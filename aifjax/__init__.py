"""aifjax: a pure-functional JAX core for active inference.

Generic maths at the top level (factorised discrete-state models with Gaussian or categorical
observations, log-space filtering, pragmatic and epistemic value, expected free energy by
enumeration or greedy rollout, an optax-like ``Agent``, fitting); the paper's traffic instance
lives in ``aifjax.traffic``. The top level holds what a model is built and run with; variants and
performance knobs stay in the submodules: ``aifjax.observation``, ``aifjax.filtering`` (update,
predict, log-space forms), ``aifjax.preference``, ``aifjax.epistemic`` (MI estimators and
tables), ``aifjax.efe`` (one-step terms, score functions, enumerated policies, contractions),
``aifjax.rollout`` (greedy rollouts and their cycle check), ``aifjax.agent``, ``aifjax.types``.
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
from aifjax.model import make_model
from aifjax.observation import categorical_obs, gaussian_obs, log_likelihood
from aifjax.preference import categorical_log_preference, gaussian_log_preference
from aifjax.rollout import OneStep, RolloutConfig, ScoreFn, greedy_efe
from aifjax.types import CategoricalObs, EFEComponents, GaussianObs, Model

__all__ = [
    "Agent",
    "AgentConfig",
    "AgentTrace",
    "CategoricalObs",
    "EFEComponents",
    "GaussianObs",
    "Model",
    "OneStep",
    "RolloutConfig",
    "ScoreFn",
    "categorical_log_preference",
    "categorical_obs",
    "enumerate_policies",
    "exhaustive_efe",
    "fit_gaussians",
    "gaussian_log_preference",
    "gaussian_obs",
    "greedy_efe",
    "infer_states",
    "information_gain",
    "log_likelihood",
    "make_agent",
    "make_model",
    "model_score_fn",
    "one_step_efe",
]
