"""A protocol's cells, resolved once before any simulation starts.

A sweep cell is (map, scenario number, controller): the map is "" for the protocol's junction
network (the paper's), else a network scenario. Setting a sweep up takes three steps, in order:

1. `validate(cfg)` (pure: no SUMO, no JAX compilation): every map's scenario loaded once, each
   cell's registration, the files its controller reads (model file, checkpoint, or the fitted
   model's cache path), their presence, and its config hash: everything its runs depend on (the
   network, signals, demand, disturbances and simulation options, the SUMO version, the network
   files' contents, the run cut-off, and the controller's name, options and source files). A
   run's key carries the hash, so a rerun skips exactly the runs already done.
2. `fit_missing(specs)`: the aif_net models not yet in the cache are fitted (closedloop.netfit;
   this runs SUMO), one line each.
3. `resolve(specs)`: one frozen `Cell` per cell, its controller and params built, which the sweep
   and its executors read (one Controller object per controller and files, so the driver's
   jitted step compiles once per sweep).
"""

from __future__ import annotations

import hashlib
from collections.abc import Iterable, Mapping
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import msgspec

from closedloop.files import config_hash
from closedloop.protocol import SweepConfig, resolve_path
from closedloop.records import run_key
from sumo_bridge import Scenario, load_scenario, sumo_version
from sumo_bridge.config import ConfigError, read_toml
from sumo_bridge.scenario import SCENARIO_DIR, NetworkFiles, facts, parse_scenario
from traffic_control import registry
from traffic_control.controller import Controller
from traffic_control.registry import Registration

USER_SCENARIO = SCENARIO_DIR / "reference.toml"
MAP_DIR = SCENARIO_DIR / "resco"
USER_MAP = "user"  # the map name of --net/--routes on a network protocol

CellKey = tuple[str, int, str]  # (map, scenario number, controller)


@dataclass(frozen=True)
class Job:
    """A chunk of seeds of one cell: a Ray task (locally, a stream)."""

    scenario: int
    controller: str
    seeds: tuple[int, ...]
    map: str = ""

    @property
    def cell(self) -> CellKey:
        return (self.map, self.scenario, self.controller)


@dataclass(frozen=True)
class CellSpec:
    """A validated cell: its scenario, its controller's registration and files, and its hash."""

    map: str
    number: int
    registration: Registration
    scenario: Scenario  # with the disturbances of S<number>
    network: str  # the name its records carry ("paper", the map, "user")
    # what `registry.make` takes besides the plans: {"model": path} or {"checkpoint": path}
    files: tuple[tuple[str, Path], ...]
    hash: str  # the config hash of its runs
    fit: Path | None = None  # the fitted model this cell needs (made by fit_missing)

    @property
    def key(self) -> CellKey:
        return (self.map, self.number, self.registration.name)


@dataclass(frozen=True)
class Cell:
    """A cell resolved: what every later step (plan, executors, Ray tasks) reads."""

    spec: CellSpec
    controller: Controller
    params: Any

    @property
    def key(self) -> CellKey:
        return self.spec.key

    @property
    def scenario(self) -> Scenario:
        return self.spec.scenario

    @property
    def hash(self) -> str:
        return self.spec.hash

    @property
    def network(self) -> str:
        return self.spec.network


def maps_of(cfg: SweepConfig) -> tuple[str, ...]:
    """The protocol's maps ("" = its junction network; "user" = --net/--routes as a network)."""
    if cfg.net_file is not None and (cfg.maps or cfg.signals_file):
        return (USER_MAP,)
    return cfg.maps or ("",)


def map_scenario(cfg: SweepConfig, map_name: str) -> Scenario:
    """The map's scenario, without its disturbance set: a network map, the user's network, the
    protocol's junction, or the user's files on the paper junction's directions and signal."""
    if map_name == USER_MAP:
        from sumo_bridge import user_network  # the user's files with a derived signal protocol

        return user_network(cfg.net_file, cfg.route_file, cfg.signals_file)
    if map_name:
        path = MAP_DIR / f"{map_name}.toml"
        return load_scenario(path if path.is_file() else map_name)
    if cfg.net_file is None:
        scenario = load_scenario(cfg.network)
        if cfg.days is None:
            return scenario
        if scenario.demand is None:
            raise ConfigError(f"days = {cfg.days!r}: scenario {cfg.network!r} has no [demand]")
        return scenario.replace(demand=msgspec.structs.replace(scenario.demand, days=cfg.days))
    table = read_toml(USER_SCENARIO, "scenario")
    table["name"] = "user"
    table["network"] = {
        "kind": "files",
        "net_file": str(Path(cfg.net_file).resolve()),
        "route_files": [str(Path(cfg.route_file).resolve())],
    }
    return parse_scenario(table, "--net/--routes")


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


def cells(cfg: SweepConfig) -> list[CellKey]:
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


def _facts(reg: Registration) -> dict[str, Any]:
    """A registration's fields that hash stably (its callables are named by their module)."""
    return {k: v for k, v in asdict(reg).items() if not callable(v)}


def _junction_files(cfg: SweepConfig, reg: Registration, number: int) -> dict[str, Path]:
    """`registry.make`'s file arguments for the junction version of ``reg`` in S<number>."""
    if reg.params == "model":
        return {"model": resolve_path(cfg.model)}
    if reg.params == "checkpoint":
        template = Path(reg.checkpoint or "").name.format(scenario=number)
        path = resolve_path(cfg.dqn_checkpoints) / template
        if not path.is_file():
            raise ConfigError(
                f"{reg.name}: no checkpoint for scenario {number} at {path} "
                f"(train one: python -m benchmarks.train_dqn --scenario {number} --ship)"
            )
        return {"checkpoint": path}
    return {}


def _spec(
    cfg: SweepConfig, reg: Registration, number: int, map_name: str, scenario: Scenario, key: str
) -> CellSpec:
    """One cell's spec; its hash: the scenario's (``key``) and the controller's."""
    network = map_name or (cfg.network if cfg.net_file is None else "user")
    fit = None
    if not map_name:
        if reg.constructor is None:
            raise ValueError(
                f"controller {reg.name!r} decides network lights: give the map's plans"
            )
        files = _junction_files(cfg, reg, number)
        contents = [p.read_bytes().hex() for p in files.values()]
        h = config_hash(reg.name, _facts(reg), contents)
    elif reg.network is None:
        raise ValueError(f"controller {reg.name!r} has no network version (junction only)")
    elif reg.network_source == "plan":
        files, h = {}, config_hash(reg.name, _facts(reg))
    elif reg.network_source == "checkpoint":
        path = registry.network_checkpoint_path(reg.name, map_name)
        if not path.is_file():
            raise ConfigError(
                f"{reg.name}: no checkpoint for map {map_name} at {path} "
                f"(train one: python -m benchmarks.train_idqn --map {map_name} --ship)"
            )
        files = {"checkpoint": path}
        h = config_hash(reg.name, _facts(reg), [path.read_bytes().hex()])
    else:
        from closedloop.netfit import model_path

        # a fitted file is named by the content hash of all it is fitted from (its bytes carry
        # zip timestamps, so a refit of the same data would otherwise rerun the cells)
        path = model_path(reg.name, scenario, detection_m=reg.detection_m)
        files, fit = {"checkpoint": path}, path
        h = config_hash(reg.name, _facts(reg), [path.stem])
    h = config_hash(key, h)
    return CellSpec(map_name, number, reg, scenario, network, tuple(files.items()), h, fit)


def validate(cfg: SweepConfig) -> dict[CellKey, CellSpec]:
    """Checks the whole sweep (no SUMO); returns each cell's spec, in `cells` order."""
    known = registry.names()
    unknown = [c for c in cfg.controllers if c not in known]
    if unknown:
        raise ConfigError(f"unknown controller(s) {unknown}; known: {', '.join(known)}")
    for p in (cfg.net_file, cfg.route_file, cfg.signals_file):
        if p is not None and not Path(p).is_file():
            raise ConfigError(f"file not found: {p}")
    if not cells(cfg):
        raise ConfigError(
            f"nothing to run: {', '.join(cfg.controllers)} run on none of the maps "
            f"{', '.join(maps_of(cfg))} (only_maps: {dict(cfg.only_maps)})"
        )
    regs = {name: registry.registration(name) for name in cfg.controllers}
    specs = {}
    for m in maps_of(cfg):
        if 0 in cfg.scenarios and not m:
            raise ConfigError("scenario 0 (clean detectors) is for network maps")
        base = map_scenario(cfg, m)  # once per map
        for number in cfg.scenarios:
            scenario = base.with_disturbances(f"S{number}")
            scenario_key = scenario_hash(scenario, cfg.max_time)
            for name in (c for c in cfg.controllers if cfg.runs_on(c, m)):
                try:
                    spec = _spec(cfg, regs[name], number, m, scenario, scenario_key)
                except ValueError as err:
                    where = f"map {m}" if m else f"the {cfg.network} junction"
                    raise ConfigError(f"{name} on {where}: {err}") from None
                specs[spec.key] = spec
    return specs


def fit_missing(specs: Iterable[CellSpec]) -> list[Path]:
    """Fits the aif_net models the cells need and the cache lacks (runs SUMO); returns them."""
    from closedloop.netfit import fitted_model

    made = []
    for spec in specs:
        if spec.fit is not None and not spec.fit.is_file():
            path = fitted_model(spec.registration.name, spec.scenario)
            assert path == spec.fit, (path, spec.fit)
            made.append(path)
    return made


def resolve(specs: Mapping[CellKey, CellSpec]) -> dict[CellKey, Cell]:
    """Each cell's controller and params (`registry.make`), once per controller and files."""
    from sumo_bridge import signal_plans
    from traffic_control.network import plan_arrays

    built: dict[tuple[Any, ...], tuple[Controller, Any]] = {}
    plans: dict[str, Any] = {}
    out = {}
    for key, spec in specs.items():
        name, files = spec.registration.name, dict(spec.files)
        if spec.map:
            if spec.map not in plans:
                plans[spec.map] = plan_arrays(signal_plans(spec.scenario))
            args: dict[str, Any] = {"plans": plans[spec.map], **files}
            what = (name, spec.map, tuple(spec.files))
        else:
            args, what = files, (name, tuple(spec.files))
        if what not in built:
            try:
                built[what] = registry.make(name, **args)
            except (ValueError, FileNotFoundError) as err:
                where = f"map {spec.map}" if spec.map else f"the {spec.network} junction"
                raise ConfigError(f"{name} on {where}: {err}") from None
        controller, params = built[what]
        out[key] = Cell(spec, controller, params)
    return out


def setup(cfg: SweepConfig) -> dict[CellKey, Cell]:
    """validate, fit_missing, resolve: the sweep's cells, ready to run."""
    specs = validate(cfg)
    fit_missing(specs.values())
    return resolve(specs)


def resolve_cell(cfg: SweepConfig, key: CellKey) -> Cell:
    """One cell resolved on its own (a Ray task's; its fit, if any, was made by the caller)."""
    cell_cfg = cfg.replace(
        maps=(key[0],) if key[0] and key[0] != USER_MAP else cfg.maps,
        scenarios=(key[1],),
        controllers=(key[2],),
    )
    specs = validate(cell_cfg)
    return resolve({key: specs[key]})[key]


def plan(cfg: SweepConfig, cells_: Mapping[CellKey, Cell], done: set[str]) -> list[Job]:
    """The jobs still to run: per cell, the seeds whose key is not ``done``, in chunks of
    ``cfg.chunk``."""
    jobs = []
    for m, number, name in cells(cfg):
        h = cells_[(m, number, name)].hash
        todo = [s for s in cfg.seeds if run_key(number, name, s, h, m) not in done]
        for i in range(0, len(todo), cfg.chunk):
            jobs.append(Job(number, name, tuple(todo[i : i + cfg.chunk]), m))
    return jobs
