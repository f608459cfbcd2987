"""A protocol's scenarios and controllers, resolved and hashed before any simulation starts.

A sweep cell is (map, scenario number, controller): the map is "" for the protocol's junction
network (the paper's), else a network scenario. Each cell gets a config hash of everything its runs
depend on: the network, signals, demand, disturbances and simulation options, the SUMO version, the
network files' contents, the run cut-off, and the controller's name, options and source files
(model file or checkpoint). A run's key carries it, so a rerun skips exactly the runs already done.
"""

from __future__ import annotations

import functools
import hashlib
import tomllib
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

from closedloop.files import config_hash
from closedloop.protocol import SweepConfig, SweepConfigError, resolve_path
from closedloop.records import run_key
from sumo_bridge import Scenario, load_scenario, sumo_version
from sumo_bridge.scenario import SCENARIO_DIR, NetworkFiles, facts, parse_scenario
from traffic_control import registry
from traffic_control.controller import Controller
from traffic_control.network import plan_arrays

USER_SCENARIO = SCENARIO_DIR / "reference.toml"
MAP_DIR = SCENARIO_DIR / "resco"
USER_MAP = "user"  # the map name of --net/--routes on a network protocol

Cell = tuple[str, int, str]  # (map, scenario number, controller)


@dataclass(frozen=True)
class Job:
    """A chunk of seeds of one cell: a Ray task (locally, a stream)."""

    scenario: int
    controller: str
    seeds: tuple[int, ...]
    map: str = ""

    @property
    def cell(self) -> Cell:
        return (self.map, self.scenario, self.controller)


def maps_of(cfg: SweepConfig) -> tuple[str, ...]:
    """The protocol's maps ("" = its junction network; "user" = --net/--routes as a network)."""
    if cfg.net_file is not None and (cfg.maps or cfg.signals_file):
        return (USER_MAP,)
    return cfg.maps or ("",)


def _map_scenario(cfg: SweepConfig, name: str) -> Scenario:
    if name == USER_MAP:
        from sumo_bridge import user_network  # the user's files with a derived signal protocol

        return user_network(cfg.net_file, cfg.route_file, cfg.signals_file)
    path = MAP_DIR / f"{name}.toml"
    return load_scenario(path if path.is_file() else name)


def scenario_for(cfg: SweepConfig, number: int, map_name: str = "") -> Scenario:
    """The cell's scenario: its network with the disturbances of S<number>."""
    if map_name:
        return _map_scenario(cfg, map_name).with_disturbances(f"S{number}")
    if cfg.net_file is None:
        return load_scenario(cfg.network, f"S{number}")
    # The user's files with the paper scenario's direction mapping, signal and disturbances.
    with USER_SCENARIO.open("rb") as f:
        table = tomllib.load(f)
    table["name"] = "user"
    table["network"] = {
        "kind": "files",
        "net_file": str(Path(cfg.net_file).resolve()),
        "route_files": [str(Path(cfg.route_file).resolve())],
    }
    return parse_scenario(table, "--net/--routes").with_disturbances(f"S{number}")


def _make_args(cfg: SweepConfig, name: str, number: int) -> dict[str, Any]:
    """`registry.make`'s file arguments for ``name`` in S<number> under this protocol."""
    reg = registry.registration(name)
    if reg.params == "model":
        return {"model": resolve_path(cfg.model)}
    if reg.params == "checkpoint":
        template = Path(reg.checkpoint or "").name.format(scenario=number)
        return {"checkpoint": resolve_path(cfg.dqn_checkpoints) / template}
    return {}


@functools.cache
def _made(name: str, files: tuple[tuple[str, Any], ...]) -> tuple[Controller, Any, str]:
    """One Controller object per (name, files), so the driver's jitted step (cached on it)
    compiles once per sweep; with the hash of what determines it."""
    args = dict(files)
    controller, params = registry.make(name, **args)
    contents = [p.read_bytes().hex() for p in registry.source_files(name, **args)]
    return controller, params, config_hash(name, _facts(name), contents)


@functools.cache
def _made_network(name: str, scenario: Scenario, map_name: str) -> tuple[Controller, Any, str]:
    """The network version of ``name`` for the scenario's lights: params from its plans, and from
    the map's checkpoint or a model fitted to the map (fitted here if not cached)."""
    from sumo_bridge import signal_plans

    reg = registry.registration(name)
    plans = plan_arrays(signal_plans(scenario))
    if reg.network_source == "plan":
        controller, params = registry.make(name, plans=plans)
        return controller, params, config_hash(name, _facts(name))
    if reg.network_source == "checkpoint":
        source = registry.network_checkpoint_path(name, map_name)
        if not source.is_file():
            raise SweepConfigError(
                f"{name}: no checkpoint for map {map_name} at {source} "
                f"(train one: python -m benchmarks.train_idqn --map {map_name} --ship)"
            )
    else:
        from closedloop.netfit import fitted_model  # runs SUMO when the fit is not cached

        source = fitted_model(name, scenario)
    controller, params = registry.make(name, plans=plans, checkpoint=source)
    # A fitted file is named by the content hash of all it was fitted from (its bytes carry zip
    # timestamps, so a refit of the same data would otherwise rerun the cells).
    content = source.stem if reg.network_source == "fitted" else source.read_bytes().hex()
    return controller, params, config_hash(name, _facts(name), [content])


def _facts(name: str) -> dict[str, Any]:
    """A registration's fields that hash stably (its callables are named by their module)."""
    return {k: v for k, v in asdict(registry.registration(name)).items() if not callable(v)}


def controller_setup(
    cfg: SweepConfig, name: str, number: int, map_name: str = ""
) -> tuple[Controller, Any, str]:
    """(controller, params, hash of what determines them) of ``name`` in the cell."""
    if map_name:
        return _made_network(name, _map_scenario(cfg, map_name), map_name)
    args = _make_args(cfg, name, number)
    checkpoint = args.get("checkpoint")
    if checkpoint is not None and not Path(checkpoint).is_file():
        raise SweepConfigError(
            f"{name}: no checkpoint for scenario {number} at {checkpoint} "
            f"(train one: python -m benchmarks.train_dqn --scenario {number} --ship)"
        )
    return _made(name, tuple(sorted((k, str(v)) for k, v in args.items())))


def scenario_hash(scenario: Scenario, max_time: float) -> str:
    """Everything a run's results depend on besides the controller."""
    files = []
    if isinstance(scenario.network, NetworkFiles):
        paths = (scenario.network.net_file, *scenario.network.route_files)
        files = [hashlib.sha256(Path(p).read_bytes()).hexdigest() for p in paths]
    disturbances = facts(scenario.disturbances)
    if disturbances.get("noise", True):  # the default: keys as before the field existed
        disturbances.pop("noise", None)
    return config_hash(
        scenario.content_hash(),
        disturbances,
        facts(scenario.simulation),
        sumo_version(),
        files,
        max_time,
    )


def cells(cfg: SweepConfig) -> list[Cell]:
    return [
        (m, n, c)
        for m in maps_of(cfg)
        for n in cfg.scenarios
        for c in cfg.controllers
        if cfg.runs_on(c, m)
    ]


def skipped(cfg: SweepConfig) -> dict[str, tuple[str, ...]]:
    """Controller -> the protocol's maps it does not run on (its ``only_maps``)."""
    out = {}
    for c in cfg.controllers:
        maps = tuple(m for m in maps_of(cfg) if not cfg.runs_on(c, m))
        if maps:
            out[c] = maps
    return out


def validate(cfg: SweepConfig) -> dict[Cell, str]:
    """Checks the whole sweep; returns the config hash of each cell."""
    known = registry.names()
    unknown = [c for c in cfg.controllers if c not in known]
    if unknown:
        raise SweepConfigError(f"unknown controller(s) {unknown}; known: {', '.join(known)}")
    for p in (cfg.net_file, cfg.route_file, cfg.signals_file):
        if p is not None and not Path(p).is_file():
            raise SweepConfigError(f"file not found: {p}")
    if not cells(cfg):
        raise SweepConfigError(
            f"nothing to run: {', '.join(cfg.controllers)} run on none of the maps "
            f"{', '.join(maps_of(cfg))} (only_maps: {dict(cfg.only_maps)})"
        )
    hashes = {}
    for m in maps_of(cfg):
        for number in cfg.scenarios:
            if number == 0 and not m:
                raise SweepConfigError("scenario 0 (clean detectors) is for network maps")
            scenario_key = scenario_hash(scenario_for(cfg, number, m), cfg.max_time)
            for name in (c for c in cfg.controllers if cfg.runs_on(c, m)):
                try:
                    _, _, h = controller_setup(cfg, name, number, m)
                except ValueError as err:
                    where = f"map {m}" if m else f"the {cfg.network} junction"
                    raise SweepConfigError(f"{name} on {where}: {err}") from None
                hashes[(m, number, name)] = config_hash(scenario_key, h)
    return hashes


def plan(cfg: SweepConfig, hashes: dict[Cell, str], done: set[str]) -> list[Job]:
    """The jobs still to run: per cell, the seeds whose key is not ``done``, in chunks of
    ``cfg.chunk``."""
    jobs = []
    for m, number, name in cells(cfg):
        h = hashes[(m, number, name)]
        todo = [s for s in cfg.seeds if run_key(number, name, s, h, m) not in done]
        for i in range(0, len(todo), cfg.chunk):
            jobs.append(Job(number, name, tuple(todo[i : i + cfg.chunk]), m))
    return jobs
