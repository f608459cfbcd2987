"""The agent-environment loop as one compiled ``lax.scan`` (pymdp 1.0's ``envs.rollout``).

Each step: the agent takes the current observation (``agent.step(key, model, state, obs) ->
(state, action, trace)``, the interface of ``aifjax.agent`` and ``aifjax.mdp_agent``: infer,
plan, learn, act), and the environment answers the action (``env.step(key, env_state, action,
params) -> (obs, env_state)``, ``aifjax.envs``). Keys follow pymdp's rollout at batch size 1: the
root key splits into (carry, reset); each step splits the carry into (carry, agent, env), so an
environment that uses its key as pymdp's does sees the same draws. Written for one agent in one
world; ``jax.vmap`` over keys (and agent states or env params) runs a batch.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax

from aifjax.envs import Env
from aifjax.types import Array


class LoopState(NamedTuple):
    """The scan's carry: what the next step starts from (pass it back to continue a run)."""

    agent: Any  # the agent's state (AgentState / DiscreteState)
    env: Any  # the environment's state
    obs: Any  # the observation the agent sees next
    key: Array


class Trajectory(NamedTuple):
    """Per-step records, every leaf with a leading (T,) axis."""

    obs: Any  # the observation the agent saw at step t
    env_state: Any  # the environment state that emitted it
    action: Array  # the action taken at step t
    trace: Any  # the agent's trace (posteriors, q(pi), ...)
    agent: Any  # the agent's state after step t (learned parameters included); None if not kept


def start(
    agent, model, env: Env, env_params: Any, key: Array, agent_state: Any = None
) -> LoopState:
    """The loop's first carry: reset the environment; the agent's ``init(model)`` unless given."""
    k_carry, k_reset = jax.random.split(key)
    obs, env_state = env.reset(k_reset, env_params)
    state = agent.init(model) if agent_state is None else agent_state
    return LoopState(agent=state, env=env_state, obs=obs, key=k_carry)


def rollout(
    agent,
    model,
    env: Env,
    env_params: Any,
    num_steps: int,
    key: Array,
    *,
    agent_state: Any = None,
    carry: LoopState | None = None,
    keep_states: bool = True,
) -> tuple[LoopState, Trajectory]:
    """Run ``num_steps`` agent-environment steps as one ``lax.scan``.

    Args:
      agent: an ``Agent`` or ``DiscreteAgent`` (``init``/``step``).
      model: the agent's generative model (what ``agent.step`` takes; learned parameters travel
        in the agent's state).
      env, env_params: the environment (``aifjax.envs``) and the generative process's params.
      num_steps: T (static).
      key: the run's key (used only when ``carry`` is None).
      agent_state: the agent's initial state (default ``agent.init(model)``), e.g. with learned
        counts from an earlier episode.
      carry: continue from the ``LoopState`` an earlier call returned.
      keep_states: record the agent's state at every step (``Trajectory.agent``); False keeps
        only the last (in the returned carry), for long runs with large learned parameters.

    Returns:
      (the final carry, the trajectory).
    """
    if int(num_steps) < 1:
        raise ValueError(f"num_steps must be >= 1, got {num_steps}")
    if carry is None:
        carry = start(agent, model, env, env_params, key, agent_state)

    def body(c: LoopState, _):
        k_carry, k_agent, k_env = jax.random.split(c.key, 3)
        state, action, trace = agent.step(k_agent, model, c.agent, c.obs)
        obs, env_state = env.step(k_env, c.env, action, env_params)
        rec = Trajectory(c.obs, c.env, action, trace, state if keep_states else None)
        return LoopState(agent=state, env=env_state, obs=obs, key=k_carry), rec

    return jax.lax.scan(body, carry, None, length=int(num_steps))
