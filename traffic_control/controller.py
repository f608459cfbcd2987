"""One small interface for every traffic-signal controller (found by name through
`traffic_control.registry`).

A controller is a bundle of two pure functions over explicit state (STYLE "Functions"):

    state = controller.init(params)
    state, action, trace = controller.step(key, params, state, obs)

Both are written for one simulation, key first (STYLE "Functions"); the driver batches them with
``jax.vmap(controller.step, in_axes=(0, None, 0, 0))`` (params shared, never copied per slot).
``action`` is an int32 scalar (0 = NS green, 1 = EW green, `traffic_control.types`); ``trace`` is a
NamedTuple pytree (possibly empty) describing the decision (SPEC 6.4). ``params`` is whatever the
constructor documents: `traffic_control.rule_based.RuleBasedParams` for the rule-based controllers,
the `traffic_control.model.TrafficModel` pytree for both AIF controllers.

``light_policy`` tells the bridge whether to re-assert the decided phase at every tick
("every_tick"), to touch the light only when the decision changes ("on_switch", the published
rule-based behaviour of SPEC 5), or to leave the network's own programs running ("program", the
fixed-time baseline). ``initial_action`` is the light the driver shows at t = 0 (EW green
for every published controller, SPEC 5 and 6.2).

Controllers are built by name with `traffic_control.registry.make(name, **options)`, which holds
what is particular to each (its constructor, params source, light policy, initial green).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any, NamedTuple

import jax

from traffic_control.types import ACTION_EW_GREEN, LightPolicy, Observation

Array = jax.Array

InitFn = Callable[[Any], Any]
StepFn = Callable[[Array, Any, Any, Observation], tuple[Any, Array, Any]]


class EmptyTrace(NamedTuple):
    """A trace with no leaves, for controllers with nothing more to report."""


@dataclasses.dataclass(frozen=True)
class Controller:
    """A named (init, step) pair plus how the light it decides is to be driven."""

    name: str
    light_policy: LightPolicy
    init: InitFn
    step: StepFn
    initial_action: int = ACTION_EW_GREEN
    initial_duration: float | None = None  # s left on the initial green; None: SUMO's program
    x64: bool = False  # needs jax_enable_x64 (float64 decisions)
    sensor: str = "paper"  # the sensor channel it reads: SPEC 3's noisy counts
    detection_m: float = 200.0  # on networks: lanes are observed up to this far from the stop line

    def __post_init__(self) -> None:
        if self.light_policy not in ("every_tick", "on_switch", "program"):
            raise ValueError(
                f"Controller {self.name!r}: light_policy must be 'every_tick', 'on_switch' or "
                f"'program', got {self.light_policy!r}"
            )
        if not callable(self.init) or not callable(self.step):
            raise TypeError(f"Controller {self.name!r}: init and step must be callables")
