"""Controllers by name: ``make(name, **options) -> (Controller, params)`` (gymnax's `make`).

What is particular to a controller lives in its `Registration`, never in an ``if name == ...``
elsewhere: its constructor, where its params come from (a model file, a checkpoint, constants),
which model-file settings become its options, how the bridge drives its light, how long the
initial green lasts, whether it needs float64, which sensor channel it reads, and on networks its
per-light constructor, its params built from the map's phase plan and its detection distance.
Adding a controller is one module with a constructor and one `register(Registration(...))`.

A name may have a junction version (the paper's two-phase intersection: ``constructor``), a network
version (one light of any map: ``network``), or both (`rule_based`); ``make(name, plans=...)``
builds the network version for a map's `PhasePlan`.
"""

from __future__ import annotations

import dataclasses
import importlib
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, Literal

import jax

from sumo_bridge.resources import app_dir
from traffic_control.controller import Controller
from traffic_control.model import ModelSpec
from traffic_control.model_file import PAPER_MODEL, load_model
from traffic_control.types import LightPolicy

# Where a controller's params come from: the model file's TrafficModel, a trained checkpoint, or
# the controller's own defaults (its constructor module's `default_params()`).
ParamsSource = Literal["model", "checkpoint", "defaults"]
# Which sensor channel a controller reads: SPEC 3's noisy counts.
Sensor = Literal["paper"]
# Where a network controller's params come from besides the map's plans: nothing, a trained
# checkpoint per map, or a model fitted to the map (the sweep fits it, cached by content).
NetworkSource = Literal["plan", "checkpoint", "fitted"]


@dataclasses.dataclass(frozen=True)
class Registration:
    """Everything the driver, the sweep and the loaders need to know about one controller."""

    name: str
    constructor: str | None  # "module:function" taking keyword options, returning a Controller
    params: ParamsSource = "defaults"
    light_policy: LightPolicy = "every_tick"
    initial_duration: float | None = None  # s left on the initial green; None: SUMO's program
    x64: bool = False  # decides in float64: `make` refuses it unless jax_enable_x64 is on
    sensor: Sensor = "paper"
    # The model file's settings that become constructor options (read when params = "model").
    model_options: Callable[[ModelSpec], dict[str, Any]] | None = None
    # Checkpoint path relative to the repository, {scenario} = the disturbance set's number.
    checkpoint: str | None = None
    # Networks: the per-light constructor, and "module:function" building its params from the
    # map's PhasePlan (L, ...) (default: the plan itself), called as f(plans) for source "plan"
    # and f(plans, path) with the checkpoint or fitted model file otherwise; lanes observed up to
    # detection_m. network_checkpoint: path relative to the repository, {map} = the map's name.
    network: str | None = None
    network_params: str | None = None
    network_source: NetworkSource = "plan"
    network_checkpoint: str | None = None
    detection_m: float = 200.0


_REGISTRY: dict[str, Registration] = {}


def register(registration: Registration) -> None:
    """Adds (or replaces) the controller ``registration.name``."""
    if not isinstance(registration.name, str) or not registration.name:
        raise ValueError(f"controller name must be a non-empty string, got {registration.name!r}")
    if registration.params not in ("model", "checkpoint", "defaults"):
        raise ValueError(f"{registration.name}: params must be model, checkpoint or defaults")
    if registration.params == "checkpoint" and registration.checkpoint is None:
        raise ValueError(f"{registration.name}: a checkpoint controller needs a checkpoint path")
    if registration.network_source not in ("plan", "checkpoint", "fitted"):
        raise ValueError(f"{registration.name}: network_source must be plan, checkpoint or fitted")
    if registration.network_source == "checkpoint" and registration.network_checkpoint is None:
        raise ValueError(f"{registration.name}: a network checkpoint controller needs its path")
    if registration.network_source != "plan" and registration.network_params is None:
        raise ValueError(f"{registration.name}: a checkpoint or fitted source needs network_params")
    if registration.constructor is None and registration.network is None:
        raise ValueError(f"{registration.name}: needs a junction or a network constructor")
    _REGISTRY[registration.name] = registration


def names() -> tuple[str, ...]:
    """The registered controller names, sorted."""
    return tuple(sorted(_REGISTRY))


def registration(name: str) -> Registration:
    """The registration of ``name``; an unknown name is a KeyError listing the known ones."""
    if name not in _REGISTRY:
        raise KeyError(f"unknown controller {name!r}; known controllers: {', '.join(names())}")
    return _REGISTRY[name]


def _import(target: str) -> Callable[..., Any]:
    module_name, _, attr = target.partition(":")
    return getattr(importlib.import_module(module_name), attr)


def checkpoint_path(
    name: str, scenario: int | None = None, checkpoint: str | Path | None = None
) -> Path:
    """The checkpoint a checkpoint controller loads: ``checkpoint`` if given, else its
    registration's path for ``scenario``."""
    reg = registration(name)
    if checkpoint is not None:
        return Path(checkpoint)
    if reg.checkpoint is None:
        raise ValueError(f"controller {name!r} reads no checkpoint")
    if scenario is None and "{scenario}" in reg.checkpoint:
        raise ValueError(f"controller {name!r}: its checkpoint depends on the scenario; give one")
    return app_dir() / reg.checkpoint.format(scenario=scenario)


def network_checkpoint_path(name: str, map_name: str) -> Path:
    """The checkpoint the network version of ``name`` loads on the map ``map_name``."""
    reg = registration(name)
    if reg.network_checkpoint is None:
        raise ValueError(f"controller {name!r} reads no network checkpoint")
    return app_dir() / reg.network_checkpoint.format(map=map_name)


def source_files(
    name: str,
    *,
    model: str | Path | None = None,
    checkpoint: str | Path | None = None,
    scenario: int | None = None,
) -> tuple[Path, ...]:
    """The files that determine ``make``'s result with these arguments (for content hashes)."""
    reg = registration(name)
    if reg.params == "model":
        return (Path(model or PAPER_MODEL),)
    if reg.params == "checkpoint":
        return (checkpoint_path(name, scenario, checkpoint),)
    return ()


def make(
    name: str,
    *,
    model: str | Path | None = None,
    checkpoint: str | Path | None = None,
    scenario: int | None = None,
    plans: Any = None,
    **options: Any,
) -> tuple[Controller, Any]:
    """Builds the controller ``name`` and its params.

    ``plans``: a map's `traffic_control.network.PhasePlan` (L, ...): the network version, deciding
    one light, with params for every light (leading L); a network controller whose params come
    from a checkpoint or a fitted model takes that file as ``checkpoint`` or ``model``.
    ``model``: the model TOML for controllers whose params are a `TrafficModel` (default
    configs/models/paper.toml; its mode settings become options, which ``options`` override).
    ``checkpoint`` or ``scenario``: the checkpoint of a trained controller (default: its
    registration's path for ``scenario``). A missing file is a FileNotFoundError naming it.
    """
    reg = registration(name)
    if plans is not None:
        return _make_network(reg, plans, checkpoint or model, options)
    if reg.constructor is None:
        raise ValueError(f"controller {name!r} decides network lights: give the map's plans")
    if reg.x64 and not jax.config.jax_enable_x64:
        raise ValueError(
            f"controller {name!r} decides in float64: enable it first with "
            'jax.config.update("jax_enable_x64", True)'
        )
    if reg.params == "model":
        spec = load_model(model or PAPER_MODEL)
        options = {**(reg.model_options(spec) if reg.model_options else {}), **options}
        params = spec.model
    elif reg.params == "checkpoint":
        path = checkpoint_path(name, scenario, checkpoint)
        if not path.is_file():
            raise FileNotFoundError(f"{name}: no checkpoint at {path}")
        params = _import(reg.constructor.partition(":")[0] + ":load_policy")(path)
    else:
        params = _import(reg.constructor.partition(":")[0] + ":default_params")()
    controller = _import(reg.constructor)(**options)
    return _stamped(controller, reg), params


def _make_network(
    reg: Registration, plans: Any, source: str | Path | None, options: dict[str, Any]
) -> tuple[Controller, Any]:
    if reg.network is None:
        raise ValueError(f"controller {reg.name!r} has no network version (junction only)")
    controller = _import(reg.network)(**options)
    if reg.network_source == "plan":
        params = _import(reg.network_params)(plans) if reg.network_params else plans
    else:
        what = "checkpoint" if reg.network_source == "checkpoint" else "fitted model file"
        if source is None:
            raise ValueError(f"controller {reg.name!r} on a network needs its {what}")
        if not Path(source).is_file():
            raise FileNotFoundError(f"{reg.name}: no {what} at {source}")
        params = _import(reg.network_params)(plans, Path(source))
    return _stamped(controller, reg), params


def _stamped(controller: Any, reg: Registration) -> Controller:
    """The constructor's Controller with the registration's facts."""
    if not isinstance(controller, Controller):
        kind = type(controller).__name__
        raise TypeError(f"constructor of {reg.name!r} returned {kind}, not Controller")
    return dataclasses.replace(
        controller,
        name=reg.name,
        light_policy=reg.light_policy,
        initial_duration=reg.initial_duration,
        x64=reg.x64,
        sensor=reg.sensor,
        detection_m=reg.detection_m,
    )


def _reference_options(spec: ModelSpec) -> dict[str, Any]:
    return dataclasses.asdict(spec.reference)


def _paper_options(spec: ModelSpec) -> dict[str, Any]:
    return dataclasses.asdict(spec.paper)


def _builtin() -> Mapping[str, Registration]:
    # SPEC 5: the published rule-based runner starts the EW green with 10 s left; the others set
    # the phase and leave SUMO's 42 s duration.
    rule = dict(constructor="traffic_control.rule_based:make_rule_based", params="defaults")
    net = "traffic_control.baselines"
    return {
        r.name: r
        for r in (
            Registration(
                "rule_based",
                **rule,
                light_policy="on_switch",
                initial_duration=10.0,
                network=f"{net}:make_rule_based_net",
                network_params=f"{net}:rule_net_params",
            ),
            Registration("rule_based_fixed", **rule, initial_duration=10.0),
            Registration(
                "aif_reference",
                "traffic_control.aif_reference:make_aif_reference",
                "model",
                x64=True,
                model_options=_reference_options,
            ),
            Registration(
                "aif", "traffic_control.aif:make_aif", "model", model_options=_paper_options
            ),
            Registration(
                "dqn",
                "traffic_control.dqn:make_dqn",
                "checkpoint",
                checkpoint="checkpoints/dqn/dqn_S{scenario}.ckpt",
            ),
            # RESCO's baselines (RESCO.md 6) with their detection distances (RESCO.md 4.2)
            Registration(
                "fixed_time", None, light_policy="program", network=f"{net}:make_fixed_time"
            ),
            Registration("max_pressure", None, network=f"{net}:make_max_pressure"),
            Registration("greedy", None, network=f"{net}:make_greedy", detection_m=50.0),
            Registration("random", None, network=f"{net}:make_random", detection_m=1.0),
            # AIF with a generative model fitted to each map (closedloop.netfit)
            *(
                Registration(
                    n,
                    None,
                    network=f"traffic_control.aif_net:make_{n}",
                    network_params="traffic_control.aif_net:network_params",
                    network_source="fitted",
                )
                for n in ("aif_net", "aif_net_online")
            ),
            # RESCO's IDQN (RESCO.md 8) with one network shared by the lights, per map
            Registration(
                "idqn",
                None,
                network="traffic_control.idqn:make_idqn",
                network_params="traffic_control.idqn:idqn_params",
                network_source="checkpoint",
                network_checkpoint="checkpoints/idqn/{map}.ckpt",
                detection_m=200.0,
            ),
            # RESCO's IPPO (RESCO.md 8): an independent actor-critic per light, per map
            Registration(
                "ippo",
                None,
                network="traffic_control.ippo:make_ippo",
                network_params="traffic_control.ippo:ippo_params",
                network_source="checkpoint",
                network_checkpoint="checkpoints/ippo/{map}/policy.ckpt",
                detection_m=200.0,
            ),
        )
    }


for _registration in _builtin().values():
    register(_registration)
