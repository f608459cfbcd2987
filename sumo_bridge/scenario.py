"""Scenario configs: TOML files (traffic_control/configs/scenarios/) loaded into frozen dataclasses.

A scenario names a network (generated from nodes/edges/connections, or a user's own `.net.xml` and
`.rou.xml`), the simulation options and the disturbance toggles (SPEC 3), and how its lights are
driven: either the paper's junction (`[signal]`: traffic-light id, program, SUMO phase index per
action; `[directions]`: the incoming edges of NS and EW; vehicle types and demand streams for
generated networks), or a network's signal protocol (`[signals]`: the controlled lights, their
greens, the yellow time; checked against the net in sumo_bridge.netscenario). Relative paths
resolve as `sumo_bridge.resources.resolve` says (the current folder, then the package data).

A file is validated in two steps: its TOML schema (msgspec Structs: types, ranges, required and
unknown keys), then what a type cannot say (references between tables, files on disk); either
error reads "file: field: what". The module is long (~560 lines) because the scenario's types,
its schema and those checks are one file format and change together (a network scenario's checks
against its net and routes are in sumo_bridge.netscenario).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import re
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Annotated, Any, Literal

import msgspec
from msgspec import UNSET, UnsetType

from sumo_bridge.resources import ResourceError, config_dir, resolve, restore_phases

SCENARIO_DIR = config_dir("scenarios")
DISTURBANCES_FILE = SCENARIO_DIR / "disturbances.toml"
DIRECTIONS = ("NS", "EW")


class ScenarioError(ValueError):
    """A scenario config is malformed; the message names the file and the offending field."""


@dataclass(frozen=True)
class Node:
    id: str
    x: float
    y: float
    type: str = "priority"


@dataclass(frozen=True)
class Edge:
    id: str
    from_node: str
    to_node: str
    lanes: int
    speed: float


@dataclass(frozen=True)
class Connection:
    from_edge: str
    to_edge: str
    from_lane: int
    to_lane: int
    dir: str = ""


@dataclass(frozen=True)
class Phase:
    state: str
    duration: float


@dataclass(frozen=True)
class GeneratedNetwork:
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]
    connections: tuple[Connection, ...]
    netconvert_options: tuple[str, ...] = ()
    kind: Literal["generated"] = "generated"


@dataclass(frozen=True)
class NetworkFiles:
    net_file: str  # absolute path
    route_files: tuple[str, ...]  # absolute paths
    kind: Literal["files"] = "files"


@dataclass(frozen=True)
class Signal:
    tls_id: str
    action_phases: tuple[int, int]  # SUMO phase index for action 0 (NS green), 1 (EW green)
    program: tuple[Phase, ...] = ()  # required for generated networks; files carry their own
    initial_phase: int | None = None  # default: the EW-green phase (SPEC 5, 6.2)

    @property
    def start_phase(self) -> int:
        return self.action_phases[1] if self.initial_phase is None else self.initial_phase


@dataclass(frozen=True)
class VType:
    id: str
    attrs: tuple[tuple[str, str], ...]  # SUMO vType attributes, in file order


@dataclass(frozen=True)
class Route:
    id: str
    edges: tuple[str, ...]


@dataclass(frozen=True)
class Profile:
    """An irregular stream's departure profile: intensity proportional to weights[i] / (edges[i+1]
    - edges[i]) on [edges[i], edges[i+1]), and gaps, in the profile's cumulative time, Gamma(shape)
    distributed (shape 1: a Poisson process; larger: more regular). Fitted to the published route
    file by `python -m benchmarks.heavy_profile` (sumo_bridge.heavy)."""

    name: str
    edges: tuple[float, ...]  # (K + 1,) s, increasing
    weights: tuple[float, ...]  # (K,) >= 0, not all 0
    shape: float = 1.0


@dataclass(frozen=True)
class Stream:
    """A demand stream: deterministic (base_headway set) or irregular, following its profile, or
    m(t) when it has none."""

    route: str
    vtype: str
    count: int
    depart_lane: int
    base_headway: float | None = None
    profile: Profile | None = None


@dataclass(frozen=True)
class Demand:
    end: float
    knots: tuple[tuple[float, float], ...]  # (t, m): m(t) log-linear between knots
    depart_decimals: int
    seed: int
    routes: tuple[Route, ...]
    streams: tuple[Stream, ...]


@dataclass(frozen=True)
class SimulationOptions:
    begin: float = 0.0
    end: float = 3600.0
    time_to_teleport: float = -1.0
    decision_interval: int = 10
    sumo_options: tuple[str, ...] = ()


@dataclass(frozen=True)
class Disturbances:
    """SPEC 3. Weather and occlusion act in the sensor channel; the accident runs inside SUMO."""

    weather: bool = False
    accident: bool = False
    occlusion: bool = False
    weather_start: float = 1500.0
    weather_end: float = 2000.0
    accident_arm_time: float = 2000.0
    accident_edge: str = "east_in"
    accident_window_m: float = 10.0
    accident_duration_s: float = 300.0
    name: str = ""  # S0..S4 when taken from disturbances.toml
    # the sensor channel's noise (SPEC 3's detection and occlusion); False: clean detectors (S0)
    noise: bool = True


# a network scenario's accident edge by default: its busiest controlled approach at arm time
BUSIEST = "busiest"
RESCO_TABLE = "configs/scenarios/resco/signals.json"  # RESCO's per-signal phases and lanes


@dataclass(frozen=True)
class Signals:
    """A network's signal protocol (RESCO.md 2-3): which lights the driver controls (the others
    keep their own programs), their greens, and the yellow between two greens."""

    controlled: tuple[str, ...] = ()  # in light order; () = every light of the network
    greens: Literal["derived", "resco"] = "derived"  # net_plan, or RESCO's table (resco_map)
    listed: tuple[tuple[str, tuple[str, ...]], ...] = ()  # (tls, green states): given greens
    resco_map: str = ""  # key in the RESCO table (greens = "resco")
    resco_table: str = ""  # absolute path of resco_signals.json
    yellow_s: int = 3  # Y


@dataclass(frozen=True)
class Scenario:
    name: str
    network: GeneratedNetwork | NetworkFiles
    signal: Signal | None  # the paper's junction; None for a network scenario
    directions: tuple[tuple[str, ...], ...]  # incoming edges of (NS, EW); () for a network
    simulation: SimulationOptions = field(default_factory=SimulationOptions)
    disturbances: Disturbances = field(default_factory=Disturbances)
    vtypes: tuple[VType, ...] = ()
    demand: Demand | None = None
    signals: Signals | None = None  # a network scenario's signal protocol

    @property
    def is_network(self) -> bool:
        return self.signals is not None

    @property
    def label(self) -> str:
        """Name plus the disturbance set, e.g. 'paper/S4', for messages and records."""
        return f"{self.name}/{self.disturbances.name}" if self.disturbances.name else self.name

    def with_disturbances(self, disturbances: str | Disturbances) -> Scenario:
        if isinstance(disturbances, str):
            disturbances = load_disturbances(disturbances, base=self.disturbances)
        return dataclasses.replace(self, disturbances=disturbances)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def content_hash(self, extra: str = "") -> str:
        """Hash of what the generated SUMO files depend on (network, signal, vtypes, demand),
        and a network scenario's signal protocol."""
        key = {
            "network": dataclasses.asdict(self.network),
            "signal": None if self.signal is None else dataclasses.asdict(self.signal),
            "vtypes": [dataclasses.asdict(v) for v in self.vtypes],
            "demand": None if self.demand is None else dataclasses.asdict(self.demand),
            "extra": extra,
        }
        if self.signals is not None:  # absent for the junction: its hashes stay as they were
            key["signals"] = dataclasses.asdict(self.signals)
        blob = json.dumps(key, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:20]


# ----------------------------------------------------------------------------------------------
# The TOML schema: msgspec Structs (types, required keys, ranges, no unknown keys); a
# ValidationError names the field as `$.path`. What a type cannot say (references between tables,
# files on disk) is checked after conversion, with the same "source: field: message" errors.

NonNegative = Annotated[int, msgspec.Meta(ge=0)]
PositiveFloat = Annotated[float, msgspec.Meta(gt=0)]


class _Toml(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    pass


class _Node(_Toml):
    id: str
    x: float
    y: float
    type: str = "priority"


class _Edge(_Toml):
    id: str
    from_: str = msgspec.field(name="from")
    to: str
    lanes: Annotated[int, msgspec.Meta(ge=1)]
    speed: PositiveFloat


class _Connection(_Toml):
    from_: str = msgspec.field(name="from")
    to: str
    from_lane: int
    to_lane: int
    dir: str = ""


class _Generated(_Toml, tag="generated", tag_field="kind"):
    nodes: tuple[_Node, ...]
    edges: tuple[_Edge, ...]
    connections: tuple[_Connection, ...] = ()
    netconvert_options: tuple[str, ...] = ()


class _Files(_Toml, tag="files", tag_field="kind"):
    net_file: str
    route_files: Annotated[tuple[str, ...], msgspec.Meta(min_length=1)]
    # the SHA-1 of net_file with its commented-out phases restored (sumo-rl's copies of RESCO's
    # Ingolstadt nets; sumo_bridge.resources.restore_phases): the file used is that copy
    restore_phases_sha1: str | None = None


class _Phase(_Toml):
    state: str
    duration: float


class _Signal(_Toml):
    tls_id: str
    action_phases: tuple[NonNegative, NonNegative]
    program: tuple[_Phase, ...] = ()
    initial_phase: int | None = None


class _Directions(_Toml):
    NS: tuple[str, ...]
    EW: tuple[str, ...]


class _Simulation(_Toml):
    begin: float = 0.0
    end: float = 3600.0
    time_to_teleport: float = -1.0
    decision_interval: Annotated[int, msgspec.Meta(ge=1)] = 10
    sumo_options: tuple[str, ...] = ()


class _Disturbances(_Toml):
    """Only the keys given override the base set (UNSET: not given)."""

    weather: bool | UnsetType = UNSET
    accident: bool | UnsetType = UNSET
    occlusion: bool | UnsetType = UNSET
    weather_start: float | UnsetType = UNSET
    weather_end: float | UnsetType = UNSET
    accident_arm_time: float | UnsetType = UNSET
    accident_edge: str | UnsetType = UNSET
    accident_window_m: PositiveFloat | UnsetType = UNSET
    accident_duration_s: PositiveFloat | UnsetType = UNSET
    noise: bool | UnsetType = UNSET


class _VType(_Toml):
    id: str
    attrs: dict[str, Any] = msgspec.field(default_factory=dict)


class _Route(_Toml):
    id: str
    edges: tuple[str, ...]


class _Stream(_Toml):
    route: str
    vtype: str
    count: NonNegative
    depart_lane: int
    base_headway: PositiveFloat | None = None
    profile: str | None = None  # a key of [demand.profiles]


class _Profile(_Toml):
    edges: Annotated[tuple[float, ...], msgspec.Meta(min_length=2)]
    weights: Annotated[tuple[Annotated[float, msgspec.Meta(ge=0)], ...], msgspec.Meta(min_length=1)]
    shape: PositiveFloat = 1.0


class _Demand(_Toml):
    end: float
    knots: Annotated[tuple[tuple[float, float], ...], msgspec.Meta(min_length=1)]  # (t, m)
    routes: tuple[_Route, ...]
    streams: tuple[_Stream, ...]
    depart_decimals: int = 2
    seed: int = 0
    # name -> a _Profile table, converted per name so that errors name it (msgspec says `[...]`)
    profiles: dict[str, dict[str, Any]] = msgspec.field(default_factory=dict)


class _Signals(_Toml):
    controlled: Literal["all"] | tuple[str, ...] = "all"
    greens: Literal["derived", "resco"] | dict[str, tuple[str, ...]] = "derived"
    resco_map: str | None = None
    resco_table: str = RESCO_TABLE
    yellow_s: NonNegative = 3


class _Scenario(_Toml):
    name: str
    network: _Generated | _Files
    signal: _Signal | None = None
    directions: _Directions | None = None
    signals: _Signals | None = None
    simulation: _Simulation = _Simulation()
    disturbances: _Disturbances = _Disturbances()
    vtypes: tuple[_VType, ...] = ()
    demand: _Demand | None = None


class _Head(msgspec.Struct, frozen=True):
    """The name and network alone (other keys allowed): checked before the rest of the table, so
    that a user's missing files are named first, whatever else their table lacks."""

    name: str
    network: _Generated | _Files


_AT = re.compile(r"(.*) - at `\$\.?(.*)`", re.DOTALL)  # msgspec's "<what> - at `$.<field>`"


def _convert(table: Any, kind: type, source: str) -> Any:
    """`table` as the Struct `kind`; a ValidationError as "source: field: what"."""
    try:
        return msgspec.convert(table, kind, strict=True)
    except msgspec.ValidationError as err:
        at = _AT.fullmatch(str(err))
        raise ScenarioError(f"{source}: {at[2]}: {at[1]}" if at else f"{source}: {err}") from None


def _fail(source: str, where: str, message: str) -> ScenarioError:
    return ScenarioError(f"{source}: {where}: {message}")


def _resolve_path(path: str) -> str:
    return str(resolve(path))


def _files(source: str, net: _Files) -> NetworkFiles:
    net_file = _resolve_path(net.net_file)
    route_files = tuple(_resolve_path(r) for r in net.route_files)
    for where, p in [("network.net_file", net_file)] + [
        (f"network.route_files[{i}]", r) for i, r in enumerate(route_files)
    ]:
        if not Path(p).is_file():
            raise _fail(source, where, f"file not found: {p}")
    if net.restore_phases_sha1 is not None:
        try:
            net_file = str(restore_phases(net_file, net.restore_phases_sha1))
        except ResourceError as err:
            raise _fail(source, "network.restore_phases_sha1", str(err)) from None
    return NetworkFiles(net_file=net_file, route_files=route_files)


def _generated(source: str, net: _Generated) -> GeneratedNetwork:
    nodes = tuple(Node(n.id, n.x, n.y, n.type) for n in net.nodes)
    node_ids = {n.id for n in nodes}
    if len(node_ids) != len(nodes):
        raise _fail(source, "network.nodes", "duplicate node id")
    for i, e in enumerate(net.edges):
        for key, node in (("from", e.from_), ("to", e.to)):
            if node not in node_ids:
                raise _fail(source, f"network.edges[{i}].{key}", f"unknown node {node!r}")
    edges = tuple(Edge(e.id, e.from_, e.to, e.lanes, e.speed) for e in net.edges)
    lanes_of = {e.id: e.lanes for e in edges}
    if len(lanes_of) != len(edges):
        raise _fail(source, "network.edges", "duplicate edge id")
    for i, c in enumerate(net.connections):
        w = f"network.connections[{i}]"
        for eid, lane, key, lane_key in ((c.from_, c.from_lane, "from", "from_lane"),
                                         (c.to, c.to_lane, "to", "to_lane")):  # fmt: skip
            if eid not in lanes_of:
                raise _fail(source, f"{w}.{key}", f"unknown edge {eid!r}")
            if not 0 <= lane < lanes_of[eid]:
                raise _fail(source, f"{w}.{lane_key}", f"edge {eid!r} has {lanes_of[eid]} lanes")
    conns = tuple(Connection(c.from_, c.to, c.from_lane, c.to_lane, c.dir) for c in net.connections)
    return GeneratedNetwork(nodes, edges, conns, net.netconvert_options)


def _disturbances(source: str, where: str, d: _Disturbances, base: Disturbances) -> Disturbances:
    given = {k: v for k, v in msgspec.structs.asdict(d).items() if v is not UNSET}
    out = dataclasses.replace(base, **given)
    if out.weather_end <= out.weather_start:
        raise _fail(source, f"{where}.weather_end", "must be after weather_start")
    return out


def load_disturbances(name: str, base: Disturbances | None = None) -> Disturbances:
    """A named disturbance set (S0..S4) from configs/scenarios/disturbances.toml over `base`."""
    source = str(DISTURBANCES_FILE)
    with open(DISTURBANCES_FILE, "rb") as f:
        table = tomllib.load(f)
    if name not in table:
        raise _fail(source, name, f"unknown disturbance set; known: {sorted(table)}")
    given = _convert(table[name], _Disturbances, f"{source}: {name}")
    out = _disturbances(source, name, given, base or Disturbances())
    return dataclasses.replace(out, name=name)


def _demand(source: str, d: _Demand, edge_ids: set[str], vtype_ids: set[str]) -> Demand:
    for i, (t, m) in enumerate(d.knots):
        if m <= 0 or not math.isfinite(m):
            raise _fail(source, f"demand.knots[{i}]", f"multiplier must be > 0, got {m}")
        if i and t <= d.knots[i - 1][0]:
            raise _fail(source, f"demand.knots[{i}]", "knot times must increase")
    for i, r in enumerate(d.routes):
        for e in r.edges:
            if e not in edge_ids:
                raise _fail(source, f"demand.routes[{i}].edges", f"unknown edge {e!r}")
    profiles = {name: _profile(source, name, p, d.end) for name, p in d.profiles.items()}
    route_ids = {r.id for r in d.routes}
    for i, s in enumerate(d.streams):
        if s.route not in route_ids:
            raise _fail(source, f"demand.streams[{i}].route", f"unknown route {s.route!r}")
        if s.vtype not in vtype_ids:
            raise _fail(source, f"demand.streams[{i}].vtype", f"unknown vtype {s.vtype!r}")
        if s.profile is not None and s.profile not in profiles:
            raise _fail(
                source,
                f"demand.streams[{i}].profile",
                f"unknown profile {s.profile!r}; known: {sorted(profiles)}",
            )
        if s.profile is not None and s.base_headway is not None:
            raise _fail(
                source,
                f"demand.streams[{i}].profile",
                "a deterministic stream (base_headway) takes no profile",
            )
    return Demand(
        end=d.end,
        knots=d.knots,
        depart_decimals=d.depart_decimals,
        seed=d.seed,
        routes=tuple(Route(r.id, r.edges) for r in d.routes),
        streams=tuple(
            Stream(
                s.route,
                s.vtype,
                s.count,
                s.depart_lane,
                s.base_headway,
                None if s.profile is None else profiles[s.profile],
            )
            for s in d.streams
        ),
    )


def _profile(source: str, name: str, table: dict[str, Any], end: float) -> Profile:
    where = f"demand.profiles.{name}"
    try:
        p = msgspec.convert(table, _Profile, strict=True)
    except msgspec.ValidationError as err:
        at = _AT.fullmatch(str(err))
        field_ = where + ("." + at[2] if at and at[2] else "")
        raise _fail(source, field_, at[1] if at else str(err)) from None
    if any(b <= a for a, b in zip(p.edges, p.edges[1:], strict=False)):
        raise _fail(source, f"{where}.edges", "bin edges must increase")
    if p.edges[0] < 0 or p.edges[-1] > end:
        raise _fail(source, f"{where}.edges", f"bin edges must lie in [0, demand.end = {end}]")
    if len(p.weights) != len(p.edges) - 1:
        raise _fail(
            source, f"{where}.weights", f"{len(p.weights)} weights for {len(p.edges) - 1} bins"
        )
    if not sum(p.weights) > 0:
        raise _fail(source, f"{where}.weights", "at least one weight must be > 0")
    return Profile(name, p.edges, p.weights, p.shape)


def parse_scenario(table: dict, source: str = "<scenario>") -> Scenario:
    """Build a validated Scenario from a parsed TOML table."""
    net = _convert(table, _Head, source).network
    generated = isinstance(net, _Generated)
    network = _generated(source, net) if generated else _files(source, net)
    raw: _Scenario = _convert(table, _Scenario, source)
    if raw.signals is not None:  # a network scenario (its checks read the net: another module)
        from sumo_bridge.netscenario import network_scenario

        return network_scenario(source, raw, network)
    for key, value in (("signal", raw.signal), ("directions", raw.directions)):
        if value is None:
            raise _fail(
                source,
                key,
                "missing: a junction needs [signal] and [directions], a network [signals]",
            )
    sig = raw.signal
    program = tuple(Phase(p.state, p.duration) for p in sig.program)
    if generated:
        if not program:
            raise _fail(source, "signal.program", "a generated network needs a signal program")
        if len({len(p.state) for p in program}) != 1:
            raise _fail(source, "signal.program", "all phase states must have the same length")
    if program and max(sig.action_phases) >= len(program):
        raise _fail(
            source, "signal.action_phases", f"index beyond the {len(program)}-phase program"
        )
    directions = (raw.directions.NS, raw.directions.EW)
    flat = [e for d in directions for e in d]
    if len(set(flat)) != len(flat) or not all(directions):
        raise _fail(source, "directions", "each direction needs edges, and no edge may be in both")
    edge_ids = {e.id for e in network.edges} if isinstance(network, GeneratedNetwork) else None
    for e in flat if edge_ids is not None else ():
        if e not in edge_ids:
            raise _fail(source, "directions", f"unknown edge {e!r}")
    vtypes = tuple(VType(v.id, tuple((k, str(a)) for k, a in v.attrs.items())) for v in raw.vtypes)
    demand = None
    if raw.demand is not None:
        if edge_ids is None:
            raise _fail(
                source, "demand", "a 'files' network brings its own routes; remove [demand]"
            )
        demand = _demand(source, raw.demand, edge_ids, {v.id for v in vtypes})
    elif generated:
        raise _fail(source, "demand", "a generated network needs a [demand] table")
    sim = raw.simulation
    return Scenario(
        name=raw.name,
        network=network,
        signal=Signal(sig.tls_id, sig.action_phases, program, sig.initial_phase),
        directions=directions,
        simulation=SimulationOptions(
            sim.begin, sim.end, sim.time_to_teleport, sim.decision_interval, sim.sumo_options
        ),
        disturbances=_disturbances(source, "disturbances", raw.disturbances, Disturbances()),
        vtypes=vtypes,
        demand=demand,
    )


def load_scenario(name_or_path: str | Path, disturbances: str | None = None) -> Scenario:
    """Load `configs/scenarios/<name>.toml` (or a path; e.g. "paper", "resco/cologne8"),
    optionally with a disturbance set S0..S4."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = SCENARIO_DIR / f"{name_or_path}.toml"
    if not p.is_file():
        known = sorted(
            str(q.relative_to(SCENARIO_DIR).with_suffix(""))
            for q in SCENARIO_DIR.rglob("*.toml")
            if q.stem != "disturbances"
        )
        raise ScenarioError(f"scenario {name_or_path!r} not found at {p}; known: {known}")
    with open(p, "rb") as f:
        try:
            table = tomllib.load(f)
        except tomllib.TOMLDecodeError as exc:
            raise ScenarioError(f"{p}: invalid TOML: {exc}") from exc
    scenario = parse_scenario(table, str(p))
    if disturbances is not None:
        scenario = scenario.with_disturbances(disturbances)
    return scenario
