"""The greedy DQN controller (SPEC 7: greedy at evaluation) behind the common interface."""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp

from traffic_control.controller import Controller
from traffic_control.dqn.network import OBS_DIM, obs_vector, q_values
from traffic_control.types import ACTION_EW_GREEN, Observation

Array = jax.Array


class DQNControllerState(NamedTuple):
    last_action: Array  # () int32, the last greedy action (EW green before the first tick)


class DQNTrace(NamedTuple):
    q: Array  # (A,) Q-values of this observation
    action: Array  # () int32 greedy action


def controller_init(params: Any) -> DQNControllerState:
    del params
    return DQNControllerState(last_action=jnp.asarray(ACTION_EW_GREEN, jnp.int32))


def controller_step(
    key: Array, params: Any, state: DQNControllerState, obs: Observation
) -> tuple[DQNControllerState, Array, DQNTrace]:
    """argmax_a Q(s, a) for one simulation; ``params`` are a policy checkpoint's network
    variables, ``key`` is unused (the policy is greedy)."""
    del key, state
    vec = obs_vector(obs)
    if vec.shape != (OBS_DIM,):
        raise ValueError(
            f"dqn: obs fields must have shape (2,) (one simulation; vmap for more), got {vec.shape}"
        )
    q = q_values(params, vec)
    action = jnp.argmax(q).astype(jnp.int32)
    return DQNControllerState(action), action, DQNTrace(q, action)


def make_dqn() -> Controller:
    """The "dqn" controller of the registry: greedy policy, light re-asserted every tick."""
    return Controller(
        name="dqn", light_policy="every_tick", init=controller_init, step=controller_step
    )
