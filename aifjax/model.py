"""Construction of a validated factorised ``Model`` (F factors, S states, A joint actions)."""

from __future__ import annotations

from collections.abc import Sequence

import jax.numpy as jnp
import numpy as np

from aifjax import validation as v
from aifjax.observation import stack_obs
from aifjax.types import Array, CategoricalObs, GaussianObs, Model, ObsModel


def _num_states(obs: ObsModel) -> int:
    if isinstance(obs, GaussianObs):
        return obs.means.shape[-2]
    if isinstance(obs, CategoricalObs):
        return obs.matrix.shape[-1]
    raise TypeError(f"unknown observation model type {type(obs).__name__}")


def make_model(
    obs: ObsModel | Sequence[ObsModel],
    transitions: Array,
    log_preference: Array,
    initial: Array,
) -> Model:
    """Validate and assemble a factorised generative model.

    Args:
      obs: one observation model per factor (a sequence, stacked here), or an already stacked one
        whose leaves have a leading F axis (build each with ``gaussian_obs``/``categorical_obs``).
      transitions: (F, A, S, S); ``transitions[f, a]`` moves factor f under joint action a, rows
        (from-states) sum to 1.
      log_preference: (F, S) log P(s) per state (e.g. ``gaussian_log_preference``).
      initial: (F, S) initial belief, rows sum to 1.

    The Gaussian information-gain estimator is a planning choice, not part of the model
    (``AgentConfig.mi_estimator``, ``aifjax.epistemic.mi_tables``).

    Raises:
      ValueError: naming the field whose shape or values are wrong.
    """
    if isinstance(obs, (list, tuple)) and not isinstance(obs, (GaussianObs, CategoricalObs)):
        obs = stack_obs(list(obs))
    if not isinstance(obs, (GaussianObs, CategoricalObs)):
        raise TypeError(f"obs must be GaussianObs or CategoricalObs, got {type(obs).__name__}")
    lead = np.shape(obs[0])
    if isinstance(obs, GaussianObs) and len(lead) != 3:
        raise ValueError(f"obs.means must have shape (F, S, O) (stacked), got shape {lead}")
    if isinstance(obs, CategoricalObs) and len(lead) != 3:
        raise ValueError(f"obs.matrix must have shape (F, O, S) (stacked), got shape {lead}")
    f = lead[0]
    s = _num_states(obs)
    v.check_ndim("transitions", transitions, 4, "F, A, S, S")
    a = np.shape(transitions)[1]
    v.check_shape("transitions", transitions, (f, a, s, s), "F, A, S, S")
    if a < 1:
        shape = np.shape(transitions)
        raise ValueError(f"transitions must have at least one action, got shape {shape}")
    v.check_shape("log_preference", log_preference, (f, s), "F, S")
    v.check_shape("initial", initial, (f, s), "F, S")
    for name, x in (
        ("transitions", transitions),
        ("log_preference", log_preference),
        ("initial", initial),
    ):
        v.check_floating(name, x)
    if v.is_concrete(transitions, log_preference, initial):
        v.check_stochastic("transitions", transitions, axis=-1)
        v.check_stochastic("initial", initial, axis=-1)
        lp = np.asarray(log_preference)
        if np.any(np.isnan(lp)) or np.any(lp == np.inf):
            raise ValueError(f"log_preference (shape {lp.shape}) contains NaN or +inf")
    dtype = obs[0].dtype
    return Model(
        obs=obs,
        transitions=jnp.asarray(transitions, dtype=dtype),
        log_preference=jnp.asarray(log_preference, dtype=dtype),
        initial=jnp.asarray(initial, dtype=dtype),
    )


def num_actions(model: Model) -> int:
    """A, the number of joint actions (static)."""
    return model.transitions.shape[1]
