"""Scenario configs: TOML files in configs/scenarios/ loaded into frozen, validated dataclasses.

A scenario names a network (generated from nodes/edges/connections, or a user's own `.net.xml` and
`.rou.xml`), the signal (traffic-light id, program, SUMO phase index per action), the incoming edges
of each direction (order NS, EW), vehicle types and demand streams (generated networks only), the
simulation options and the disturbance toggles (SPEC 3). Relative paths resolve against the
repository root (the folder that holds `configs/`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

REPO_ROOT = Path(__file__).resolve().parents[1]
SCENARIO_DIR = REPO_ROOT / "configs" / "scenarios"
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
class Stream:
    """A demand stream: deterministic (base_headway set) or irregular, following m(t)."""

    route: str
    vtype: str
    count: int
    depart_lane: int
    base_headway: float | None = None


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
    name: str = ""  # S1..S4 when taken from disturbances.toml


@dataclass(frozen=True)
class Scenario:
    name: str
    network: GeneratedNetwork | NetworkFiles
    signal: Signal
    directions: tuple[tuple[str, ...], tuple[str, ...]]  # incoming edges of (NS, EW)
    simulation: SimulationOptions = field(default_factory=SimulationOptions)
    disturbances: Disturbances = field(default_factory=Disturbances)
    vtypes: tuple[VType, ...] = ()
    demand: Demand | None = None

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
        """Hash of what the generated SUMO files depend on (network, signal, vtypes, demand)."""
        key = {
            "network": dataclasses.asdict(self.network),
            "signal": dataclasses.asdict(self.signal),
            "vtypes": [dataclasses.asdict(v) for v in self.vtypes],
            "demand": None if self.demand is None else dataclasses.asdict(self.demand),
            "extra": extra,
        }
        blob = json.dumps(key, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:20]


# ----------------------------------------------------------------------------------------------
# Parsing helpers: every error names the file and the field.


class _Ctx:
    def __init__(self, source: str):
        self.source = source

    def fail(self, where: str, message: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {where}: {message}")

    def get(self, table: dict, key: str, where: str, kind: type | tuple, default: Any = ...) -> Any:
        if key not in table:
            if default is ...:
                raise self.fail(f"{where}.{key}" if where else key, "missing")
            return default
        value = table[key]
        kinds = kind if isinstance(kind, tuple) else (kind,)
        if float in kinds and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if (bool not in kinds and isinstance(value, bool)) or not isinstance(value, kinds):
            names = "/".join(k.__name__ for k in kinds)
            raise self.fail(
                f"{where}.{key}" if where else key,
                f"expected {names}, got {type(value).__name__} {value!r}",
            )
        return value


def _resolve_path(path: str) -> str:
    p = Path(path)
    if not p.is_absolute():
        p = REPO_ROOT / p
    return str(p.resolve())


def _parse_network(ctx: _Ctx, net: dict) -> GeneratedNetwork | NetworkFiles:
    kind = ctx.get(net, "kind", "network", str)
    if kind == "files":
        net_file = _resolve_path(ctx.get(net, "net_file", "network", str))
        routes = ctx.get(net, "route_files", "network", list)
        if not routes:
            raise ctx.fail("network.route_files", "needs at least one route file")
        route_files = tuple(_resolve_path(r) for r in routes)
        for where, p in [("network.net_file", net_file)] + [
            (f"network.route_files[{i}]", r) for i, r in enumerate(route_files)
        ]:
            if not Path(p).is_file():
                raise ctx.fail(where, f"file not found: {p}")
        return NetworkFiles(net_file=net_file, route_files=route_files)
    if kind != "generated":
        raise ctx.fail("network.kind", f"expected 'generated' or 'files', got {kind!r}")
    nodes = []
    for i, n in enumerate(ctx.get(net, "nodes", "network", list)):
        w = f"network.nodes[{i}]"
        nodes.append(
            Node(
                id=ctx.get(n, "id", w, str),
                x=ctx.get(n, "x", w, float),
                y=ctx.get(n, "y", w, float),
                type=ctx.get(n, "type", w, str, "priority"),
            )
        )
    node_ids = {n.id for n in nodes}
    if len(node_ids) != len(nodes):
        raise ctx.fail("network.nodes", "duplicate node id")
    edges = []
    for i, e in enumerate(ctx.get(net, "edges", "network", list)):
        w = f"network.edges[{i}]"
        edge = Edge(
            id=ctx.get(e, "id", w, str),
            from_node=ctx.get(e, "from", w, str),
            to_node=ctx.get(e, "to", w, str),
            lanes=ctx.get(e, "lanes", w, int),
            speed=ctx.get(e, "speed", w, float),
        )
        for end in ("from_node", "to_node"):
            if getattr(edge, end) not in node_ids:
                raise ctx.fail(f"{w}.{end[:-5]}", f"unknown node {getattr(edge, end)!r}")
        if edge.lanes < 1 or edge.speed <= 0:
            raise ctx.fail(w, "lanes must be >= 1 and speed > 0")
        edges.append(edge)
    lanes_of = {e.id: e.lanes for e in edges}
    if len(lanes_of) != len(edges):
        raise ctx.fail("network.edges", "duplicate edge id")
    conns = []
    for i, c in enumerate(ctx.get(net, "connections", "network", list, [])):
        w = f"network.connections[{i}]"
        conn = Connection(
            from_edge=ctx.get(c, "from", w, str),
            to_edge=ctx.get(c, "to", w, str),
            from_lane=ctx.get(c, "from_lane", w, int),
            to_lane=ctx.get(c, "to_lane", w, int),
            dir=ctx.get(c, "dir", w, str, ""),
        )
        for edge_f, lane_f, key in (
            ("from_edge", "from_lane", "from"),
            ("to_edge", "to_lane", "to"),
        ):
            eid = getattr(conn, edge_f)
            if eid not in lanes_of:
                raise ctx.fail(f"{w}.{key}", f"unknown edge {eid!r}")
            if not 0 <= getattr(conn, lane_f) < lanes_of[eid]:
                raise ctx.fail(f"{w}.{lane_f}", f"edge {eid!r} has {lanes_of[eid]} lanes")
        conns.append(conn)
    opts = tuple(str(o) for o in ctx.get(net, "netconvert_options", "network", list, []))
    return GeneratedNetwork(tuple(nodes), tuple(edges), tuple(conns), opts)


def _parse_disturbances(ctx: _Ctx, table: dict, base: Disturbances, where: str) -> Disturbances:
    values: dict[str, Any] = {}
    for f in dataclasses.fields(Disturbances):
        if f.name == "name":
            continue
        if f.name in table:
            kind = type(getattr(base, f.name))
            values[f.name] = ctx.get(table, f.name, where, kind)
    unknown = set(table) - {f.name for f in dataclasses.fields(Disturbances)}
    if unknown:
        raise ctx.fail(where, f"unknown keys {sorted(unknown)}")
    out = dataclasses.replace(base, **values)
    if out.weather_end <= out.weather_start:
        raise ctx.fail(f"{where}.weather_end", "must be after weather_start")
    if out.accident_window_m <= 0 or out.accident_duration_s <= 0:
        raise ctx.fail(where, "accident_window_m and accident_duration_s must be > 0")
    return out


def load_disturbances(name: str, base: Disturbances | None = None) -> Disturbances:
    """A named disturbance set (S1..S4) from configs/scenarios/disturbances.toml over `base`."""
    ctx = _Ctx(str(DISTURBANCES_FILE))
    with open(DISTURBANCES_FILE, "rb") as f:
        table = tomllib.load(f)
    if name not in table:
        raise ctx.fail(name, f"unknown disturbance set; known: {sorted(table)}")
    out = _parse_disturbances(ctx, table[name], base or Disturbances(), name)
    return dataclasses.replace(out, name=name)


def _parse_demand(ctx: _Ctx, d: dict, edge_ids: set[str], vtype_ids: set[str]) -> Demand:
    knots = []
    for i, k in enumerate(ctx.get(d, "knots", "demand", list)):
        if not (isinstance(k, list) and len(k) == 2):
            raise ctx.fail(f"demand.knots[{i}]", f"expected [t, m], got {k!r}")
        t, m = float(k[0]), float(k[1])
        if m <= 0 or not math.isfinite(m):
            raise ctx.fail(f"demand.knots[{i}]", f"multiplier must be > 0, got {m}")
        if knots and t <= knots[-1][0]:
            raise ctx.fail(f"demand.knots[{i}]", "knot times must increase")
        knots.append((t, m))
    if not knots:
        raise ctx.fail("demand.knots", "needs at least one knot")
    routes = []
    for i, r in enumerate(ctx.get(d, "routes", "demand", list)):
        w = f"demand.routes[{i}]"
        route = Route(ctx.get(r, "id", w, str), tuple(ctx.get(r, "edges", w, list)))
        for e in route.edges:
            if e not in edge_ids:
                raise ctx.fail(f"{w}.edges", f"unknown edge {e!r}")
        routes.append(route)
    route_ids = {r.id for r in routes}
    streams = []
    for i, s in enumerate(ctx.get(d, "streams", "demand", list)):
        w = f"demand.streams[{i}]"
        stream = Stream(
            route=ctx.get(s, "route", w, str),
            vtype=ctx.get(s, "vtype", w, str),
            count=ctx.get(s, "count", w, int),
            depart_lane=ctx.get(s, "depart_lane", w, int),
            base_headway=ctx.get(s, "base_headway", w, float, None),
        )
        if stream.route not in route_ids:
            raise ctx.fail(f"{w}.route", f"unknown route {stream.route!r}")
        if stream.vtype not in vtype_ids:
            raise ctx.fail(f"{w}.vtype", f"unknown vtype {stream.vtype!r}")
        if stream.count < 0:
            raise ctx.fail(f"{w}.count", "must be >= 0")
        if stream.base_headway is not None and stream.base_headway <= 0:
            raise ctx.fail(f"{w}.base_headway", "must be > 0")
        streams.append(stream)
    return Demand(
        end=ctx.get(d, "end", "demand", float),
        knots=tuple(knots),
        depart_decimals=ctx.get(d, "depart_decimals", "demand", int, 2),
        seed=ctx.get(d, "seed", "demand", int, 0),
        routes=tuple(routes),
        streams=tuple(streams),
    )


def parse_scenario(table: dict, source: str = "<scenario>") -> Scenario:
    """Build a validated Scenario from a parsed TOML table."""
    ctx = _Ctx(source)
    name = ctx.get(table, "name", "", str)
    network = _parse_network(ctx, ctx.get(table, "network", "", dict))
    sig = ctx.get(table, "signal", "", dict)
    ap = ctx.get(sig, "action_phases", "signal", list)
    if len(ap) != 2 or not all(isinstance(p, int) and p >= 0 for p in ap):
        raise ctx.fail("signal.action_phases", f"expected two phase indices >= 0, got {ap!r}")
    program = tuple(
        Phase(
            ctx.get(p, "state", f"signal.program[{i}]", str),
            ctx.get(p, "duration", f"signal.program[{i}]", float),
        )
        for i, p in enumerate(ctx.get(sig, "program", "signal", list, []))
    )
    if isinstance(network, GeneratedNetwork):
        if not program:
            raise ctx.fail("signal.program", "a generated network needs a signal program")
        if len({len(p.state) for p in program}) != 1:
            raise ctx.fail("signal.program", "all phase states must have the same length")
    if program and max(ap) >= len(program):
        raise ctx.fail("signal.action_phases", f"index beyond the {len(program)}-phase program")
    signal = Signal(
        tls_id=ctx.get(sig, "tls_id", "signal", str),
        action_phases=(ap[0], ap[1]),
        program=program,
        initial_phase=ctx.get(sig, "initial_phase", "signal", int, None),
    )
    dirs = ctx.get(table, "directions", "", dict)
    directions = tuple(tuple(ctx.get(dirs, d, "directions", list)) for d in DIRECTIONS)
    flat = [e for d in directions for e in d]
    if len(set(flat)) != len(flat) or not all(directions):
        raise ctx.fail("directions", "each direction needs edges, and no edge may be in both")
    if isinstance(network, GeneratedNetwork):
        edge_ids = {e.id for e in network.edges}
        for e in flat:
            if e not in edge_ids:
                raise ctx.fail("directions", f"unknown edge {e!r}")
    sim_t = ctx.get(table, "simulation", "", dict, {})
    simulation = SimulationOptions(
        begin=ctx.get(sim_t, "begin", "simulation", float, 0.0),
        end=ctx.get(sim_t, "end", "simulation", float, 3600.0),
        time_to_teleport=ctx.get(sim_t, "time_to_teleport", "simulation", float, -1.0),
        decision_interval=ctx.get(sim_t, "decision_interval", "simulation", int, 10),
        sumo_options=tuple(str(o) for o in ctx.get(sim_t, "sumo_options", "simulation", list, [])),
    )
    if simulation.decision_interval < 1:
        raise ctx.fail("simulation.decision_interval", "must be >= 1 (s)")
    disturbances = _parse_disturbances(
        ctx, ctx.get(table, "disturbances", "", dict, {}), Disturbances(), "disturbances"
    )
    vtypes = []
    for i, v in enumerate(ctx.get(table, "vtypes", "", list, [])):
        w = f"vtypes[{i}]"
        attrs = ctx.get(v, "attrs", w, dict, {})
        vtypes.append(VType(ctx.get(v, "id", w, str), tuple((k, str(a)) for k, a in attrs.items())))
    demand = None
    if "demand" in table:
        if not isinstance(network, GeneratedNetwork):
            raise ctx.fail("demand", "a 'files' network brings its own routes; remove [demand]")
        demand = _parse_demand(
            ctx, table["demand"], {e.id for e in network.edges}, {v.id for v in vtypes}
        )
    elif isinstance(network, GeneratedNetwork):
        raise ctx.fail("demand", "a generated network needs a [demand] table")
    return Scenario(
        name=name,
        network=network,
        signal=signal,
        directions=(directions[0], directions[1]),
        simulation=simulation,
        disturbances=disturbances,
        vtypes=tuple(vtypes),
        demand=demand,
    )


def load_scenario(name_or_path: str | Path, disturbances: str | None = None) -> Scenario:
    """Load `configs/scenarios/<name>.toml` (or a path), optionally with disturbances S1..S4."""
    p = Path(name_or_path)
    if p.suffix != ".toml":
        p = SCENARIO_DIR / f"{name_or_path}.toml"
    if not p.is_file():
        known = sorted(q.stem for q in SCENARIO_DIR.glob("*.toml") if q.stem != "disturbances")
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
