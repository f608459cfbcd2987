"""The published rule-based controller (SPEC 5), in two light policies.

State: the phase the controller believes is shown and k, the evaluations since the last switch
(starts at ``min_evals`` = 2 with EW green). At each tick k += 1; if k < min_evals hold; else if
k >= max_evals switch; else with S_NS = n_NS + bus_bonus B_NS and S_EW = n_EW + bus_bonus B_EW +
main_bonus, switch if the other direction's score is strictly larger. On a switch k = 0.

``rule_based`` touches the light only on a switch ("on_switch"), so SUMO's static program may run
out a green while the controller keeps logging the old phase, as published; ``rule_based_fixed``
makes the bridge re-assert the logged phase at every tick, so the light shown is the light logged.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from traffic_control.controller import Controller
from traffic_control.types import ACTION_EW_GREEN, ACTION_NS_GREEN, EW, NS, Observation

Array = jax.Array


class RuleBasedParams(NamedTuple):
    """Thresholds and bonuses of SPEC 5 (leaves, so a sweep may vmap over them)."""

    min_evals: Array | int = 2
    max_evals: Array | int = 6
    bus_bonus: Array | float = 5.0
    main_bonus: Array | float = 2.0  # added to the EW (main road) score


class RuleBasedState(NamedTuple):
    phase: Array  # () int32 action index currently logged
    evals: Array  # () int32 evaluations in this phase, k


class RuleBasedTrace(NamedTuple):
    score: Array  # (D,) S_NS, S_EW at this tick
    evals: Array  # () k after the increment, before a switch resets it
    switched: Array  # () bool


def init(params: RuleBasedParams) -> RuleBasedState:
    return RuleBasedState(
        phase=jnp.asarray(ACTION_EW_GREEN, jnp.int32),
        evals=jnp.asarray(params.min_evals, jnp.int32),
    )


def step(
    key: Array, params: RuleBasedParams, state: RuleBasedState, obs: Observation
) -> tuple[RuleBasedState, Array, RuleBasedTrace]:
    """One decision (SPEC 5). ``key`` is unused: the rule is deterministic."""
    del key
    count = jnp.asarray(obs.count)
    bus = jnp.asarray(obs.bus)
    if count.shape != (2,) or bus.shape != (2,):
        raise ValueError(
            f"rule_based: obs.count and obs.bus must have shape (2,), got {count.shape} and "
            f"{bus.shape}"
        )
    dtype = jnp.result_type(float)
    score = count.astype(dtype) + params.bus_bonus * bus.astype(dtype)
    score = score.at[EW].add(params.main_bonus)
    k = state.evals + 1
    other = jnp.where(state.phase == ACTION_NS_GREEN, ACTION_EW_GREEN, ACTION_NS_GREEN)
    other_better = jnp.where(
        state.phase == ACTION_NS_GREEN, score[EW] > score[NS], score[NS] > score[EW]
    )
    switch = (k >= params.min_evals) & ((k >= params.max_evals) | other_better)
    phase = jnp.where(switch, other, state.phase).astype(jnp.int32)
    new_state = RuleBasedState(phase=phase, evals=jnp.where(switch, 0, k).astype(jnp.int32))
    return new_state, phase, RuleBasedTrace(score=score, evals=k, switched=switch)


def make_rule_based() -> Controller:
    """SPEC 5 as published: the light is touched only on a switch."""
    return Controller(name="rule_based", light_policy="on_switch", init=init, step=step)


def make_rule_based_fixed() -> Controller:
    """SPEC 5 with the light shown equal to the light logged (re-asserted every tick)."""
    return Controller(name="rule_based_fixed", light_policy="every_tick", init=init, step=step)


def default_params() -> RuleBasedParams:
    """SPEC 5's thresholds and bonuses (the registry's params for both rule-based controllers)."""
    return RuleBasedParams()
