"""aifjax: a pure-functional JAX core for active inference.

Generic maths at the top level (factorised discrete-state models with Gaussian or categorical
observations, log-space filtering, pragmatic and epistemic value, expected free energy by exhaustive
enumeration or greedy rollout, an optax-like ``Agent``); the paper's traffic instance lives in
``aifjax.traffic``.
"""

from aifjax.agent import Agent, AgentConfig, AgentState, AgentTrace, make_agent
from aifjax.efe import (
    OneStep,
    Rollout,
    RolloutConfig,
    ScoreFn,
    enumerate_policies,
    exhaustive_efe,
    expected_trajectory,
    greedy_efe,
    greedy_rollout,
    model_score_fn,
    one_step_efe,
    policy_efe,
)
from aifjax.epistemic import (
    MIEstimator,
    categorical_mi,
    entropy,
    gaussian_mi_table,
    gaussian_pairwise_chernoff,
    gaussian_pairwise_kl,
    information_gain,
    kernel_mixture_mi,
    mi_table,
    pairwise_mixture_mi,
)
from aifjax.filtering import (
    infer_states,
    log_normalise,
    log_predict,
    log_update,
    model_log_likelihood,
    predict,
    predict_all_actions,
    predict_model,
    update,
)
from aifjax.fitting import fit_gaussians
from aifjax.model import make_model, num_actions
from aifjax.observation import (
    categorical_obs,
    gaussian_obs,
    log_likelihood,
    mvn_log_pdf,
    predictive,
    stack_obs,
)
from aifjax.preference import (
    categorical_log_preference,
    gaussian_log_preference,
    pragmatic_value,
)
from aifjax.types import (
    CategoricalMITable,
    CategoricalObs,
    EFEComponents,
    GaussianMITable,
    GaussianObs,
    MITable,
    Model,
    ObsModel,
)

__all__ = [
    "Agent",
    "AgentConfig",
    "AgentState",
    "AgentTrace",
    "CategoricalMITable",
    "CategoricalObs",
    "EFEComponents",
    "GaussianMITable",
    "GaussianObs",
    "MIEstimator",
    "MITable",
    "Model",
    "ObsModel",
    "OneStep",
    "Rollout",
    "RolloutConfig",
    "ScoreFn",
    "categorical_log_preference",
    "categorical_mi",
    "categorical_obs",
    "entropy",
    "enumerate_policies",
    "exhaustive_efe",
    "expected_trajectory",
    "fit_gaussians",
    "gaussian_log_preference",
    "gaussian_mi_table",
    "gaussian_obs",
    "gaussian_pairwise_chernoff",
    "gaussian_pairwise_kl",
    "greedy_efe",
    "greedy_rollout",
    "infer_states",
    "information_gain",
    "kernel_mixture_mi",
    "log_likelihood",
    "log_normalise",
    "log_predict",
    "log_update",
    "make_agent",
    "make_model",
    "mi_table",
    "model_log_likelihood",
    "model_score_fn",
    "mvn_log_pdf",
    "num_actions",
    "one_step_efe",
    "pairwise_mixture_mi",
    "policy_efe",
    "pragmatic_value",
    "predict",
    "predict_all_actions",
    "predict_model",
    "predictive",
    "stack_obs",
    "update",
]
