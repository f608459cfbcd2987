"""One small interface for every traffic-signal controller, and a registry of them by name.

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

Constructors are resolved lazily from "module:function" strings so that importing this module does
not import every controller (and so that `dqn`, written elsewhere, plugs in by name).
"""

from __future__ import annotations

import dataclasses
import importlib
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


# name -> "module:function"; the function takes keyword options and returns a Controller.
_BUILTIN: dict[str, str] = {
    "rule_based": "traffic_control.rule_based:make_rule_based",
    "rule_based_fixed": "traffic_control.rule_based:make_rule_based_fixed",
    "aif_reference": "traffic_control.aif_reference:make_aif_reference",
    "aif": "traffic_control.aif:make_aif",
    "dqn": "traffic_control.dqn:make_dqn",
}

CONTROLLERS: dict[str, str | Callable[..., Controller]] = dict(_BUILTIN)


def register_controller(name: str, constructor: Callable[..., Controller]) -> None:
    """Adds (or replaces) a constructor under ``name``."""
    if not isinstance(name, str) or not name:
        raise ValueError(f"controller name must be a non-empty string, got {name!r}")
    CONTROLLERS[name] = constructor


def _resolve(name: str) -> Callable[..., Controller]:
    if name not in CONTROLLERS:
        known = ", ".join(sorted(CONTROLLERS))
        raise KeyError(f"unknown controller {name!r}; known controllers: {known}")
    entry = CONTROLLERS[name]
    if callable(entry):
        return entry
    module_name, _, attr = entry.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as err:
        if err.name == module_name:
            raise KeyError(
                f"controller {name!r} is registered as {entry!r} but {module_name} does not exist "
                "in this checkout"
            ) from err
        raise
    try:
        return getattr(module, attr)
    except AttributeError as err:
        raise KeyError(f"controller {name!r}: {module_name} has no constructor {attr!r}") from err


def get_controller(name: str, **options: Any) -> Controller:
    """Builds the controller registered under ``name`` with its keyword ``options``.

    Unknown names raise KeyError listing the known ones; unknown options raise TypeError from the
    constructor.
    """
    controller = _resolve(name)(**options)
    if not isinstance(controller, Controller):
        kind = type(controller).__name__
        raise TypeError(f"constructor for {name!r} returned {kind}, not Controller")
    return controller
