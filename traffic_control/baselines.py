"""The standard network baselines, one light at a time (RESCO.md 6), and the paper's rule-based
controller generalised to P phases.

- `max_pressure`: action p scores sum_lanes inbound[p] queue - sum_out outbound[p] out_queue
  (RESCO's queue counts only; approaching vehicles do not enter), detection 200 m.
- `greedy` (RESCO's MAXWAVE): action p scores sum_lanes inbound[p] (queue + approach), 50 m.
- Both pick the first best among the light's choosable actions (RESCO's valid_acts).
- `random` (RESCO's STOCHASTIC): uniform over the light's actions, from the decision key.
- `fixed_time`: the network's own programs run; its step only reports the current green.
- `rule_based_net`: SPEC 5's rule with a score per phase, S_p = n_p + bus_bonus B_p + main_p
  (n_p, B_p the counts on the lanes the phase serves): hold below ``min_evals`` evaluations,
  switch to the best other phase at ``max_evals`` or when its score is strictly larger. With two
  phases it is the paper's rule.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp

from traffic_control.controller import Controller, EmptyTrace
from traffic_control.network import LaneObs, PhasePlan, first_best
from traffic_control.rule_based import RuleBasedParams

Array = jax.Array


class ScoreTrace(NamedTuple):
    score: Array  # (P,) the rule's score of each action


class Stateless(NamedTuple):
    """No carried state."""


class RuleNetState(NamedTuple):
    phase: Array  # () int32 current action
    evals: Array  # () int32 evaluations since the last switch


class RuleNetParams(NamedTuple):
    plan: PhasePlan
    rule: RuleBasedParams


def pressure_scores(plan: PhasePlan, obs: LaneObs) -> Array:
    """(P,) max-pressure score of each action."""
    return plan.inbound @ obs.queue - plan.outbound @ obs.out_queue


def wave_scores(plan: PhasePlan, obs: LaneObs) -> Array:
    """(P,) max-wave score of each action."""
    return plan.inbound @ (obs.queue + obs.approach)


def _scored(name: str, scores) -> Controller:
    def step(key: Array, plan: PhasePlan, state: Stateless, obs: LaneObs):
        del key
        s = scores(plan, _floats(obs))
        return state, first_best(s, plan.choosable & plan.valid), ScoreTrace(score=s)

    return Controller(name=name, light_policy="every_tick", init=lambda _: Stateless(), step=step)


def make_max_pressure() -> Controller:
    return _scored("max_pressure", pressure_scores)


def make_greedy() -> Controller:
    return _scored("greedy", wave_scores)


def make_random() -> Controller:
    def step(key: Array, plan: PhasePlan, state: Stateless, obs: LaneObs):
        logits = jnp.where(plan.valid, 0.0, -jnp.inf)
        return state, jax.random.categorical(key, logits).astype(jnp.int32), EmptyTrace()

    return Controller(
        name="random", light_policy="every_tick", init=lambda _: Stateless(), step=step
    )


def make_fixed_time() -> Controller:
    def step(key: Array, plan: PhasePlan, state: Stateless, obs: LaneObs):
        del key
        return state, jnp.asarray(obs.phase, jnp.int32), EmptyTrace()

    return Controller(
        name="fixed_time", light_policy="program", init=lambda _: Stateless(), step=step
    )


def rule_scores(params: RuleNetParams, obs: LaneObs) -> Array:
    """(P,) S_p = n_p + bus_bonus B_p + main_p over the lanes each phase serves."""
    served = (params.plan.inbound > 0).astype(obs.count.dtype)
    return served @ obs.count + params.rule.bus_bonus * (served @ obs.bus) + params.plan.main


def rule_net_params(plans: PhasePlan) -> RuleNetParams:
    """SPEC 5's thresholds for every light of a map (leading L, like the plans)."""
    lights = plans.valid.shape[0]
    rule = jax.tree.map(lambda x: jnp.full((lights,), x), RuleBasedParams())
    return RuleNetParams(plan=plans, rule=rule)


def make_rule_based_net() -> Controller:
    def init(params: RuleNetParams) -> RuleNetState:
        return RuleNetState(
            phase=jnp.asarray(0, jnp.int32), evals=jnp.asarray(params.rule.min_evals, jnp.int32)
        )

    def step(key: Array, params: RuleNetParams, state: RuleNetState, obs: LaneObs):
        del key
        score = rule_scores(params, _floats(obs))
        k = state.evals + 1
        others = params.plan.valid & (jnp.arange(score.shape[0]) != state.phase)
        best = first_best(score, others)
        switch = (k >= params.rule.min_evals) & (
            (k >= params.rule.max_evals) | (score[best] > score[state.phase])
        )
        switch = switch & jnp.any(others)
        phase = jnp.where(switch, best, state.phase).astype(jnp.int32)
        new = RuleNetState(phase=phase, evals=jnp.where(switch, 0, k).astype(jnp.int32))
        return new, phase, ScoreTrace(score=score)

    return Controller(name="rule_based_net", light_policy="every_tick", init=init, step=step)


def _floats(obs: LaneObs) -> LaneObs:
    """Counts as floats of the default precision (scores are sums of them)."""
    dtype = jnp.result_type(float)
    return LaneObs(*(jnp.asarray(x).astype(dtype) if i else x for i, x in enumerate(obs)))
