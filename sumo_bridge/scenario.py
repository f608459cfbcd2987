"""Scenario configs: TOML files (traffic_control/configs/scenarios/) decoded into frozen msgspec
Structs, the one copy of each type (the file's tables and the loaded scenario are the same types).

A scenario names a network (generated from nodes/edges/connections, or a user's own `.net.xml` and
`.rou.xml`), the simulation options and the disturbance toggles (SPEC 3), and how its lights are
driven: either the paper's junction (`[signal]`: traffic-light id, program, SUMO phase index per
action; `[directions]`: the incoming edges of NS and EW; vehicle types and demand streams for
generated networks), or a network's signal protocol (`[signals]`: the controlled lights, their
greens, the yellow time; checked against the net in sumo_bridge.netscenario). Relative paths
resolve as `sumo_bridge.resources.resolve` says (the current folder, then the package data).

A file is decoded by the config layer (sumo_bridge.config: types, ranges, required and unknown
keys), then checked for what a type cannot say (references between tables, files on disk); either
error is a ConfigError "file: field: what". A few fields are written one way in the file and held
another once loaded (a table of vtype attributes as pairs, a stream's profile name as the profile,
`[directions]` as (NS, EW), `[signals] greens` as `listed`); the loader normalises them.
`[disturbances]` and `[demand.profiles]` are read apart: the first overrides a base set, the
second is attached to the streams that name it.
"""

from __future__ import annotations

import hashlib
import json
import math
from pathlib import Path
from typing import Annotated, Any, ClassVar, Literal

import msgspec

from sumo_bridge.config import ConfigError, decode, fail, read_toml
from sumo_bridge.resources import ResourceError, config_dir, resolve, restore_phases

SCENARIO_DIR = config_dir("scenarios")
DISTURBANCES_FILE = SCENARIO_DIR / "disturbances.toml"
DIRECTIONS = ("NS", "EW")

ScenarioError = ConfigError  # the old name

NonNegative = Annotated[int, msgspec.Meta(ge=0)]
PositiveFloat = Annotated[float, msgspec.Meta(gt=0)]


class _Struct(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    # input-only fields, left out of `facts` (so of the content hash)
    _unhashed: ClassVar[frozenset[str]] = frozenset()


class Node(_Struct, frozen=True):
    id: str
    x: float
    y: float
    type: str = "priority"


class Edge(_Struct, frozen=True):
    id: str
    from_node: str = msgspec.field(name="from")
    to_node: str = msgspec.field(name="to")
    lanes: Annotated[int, msgspec.Meta(ge=1)]
    speed: PositiveFloat


class Connection(_Struct, frozen=True):
    from_edge: str = msgspec.field(name="from")
    to_edge: str = msgspec.field(name="to")
    from_lane: int
    to_lane: int
    dir: str = ""


class Phase(_Struct, frozen=True):
    state: str
    duration: float


class GeneratedNetwork(_Struct, frozen=True, tag="generated", tag_field="kind"):
    nodes: tuple[Node, ...]
    edges: tuple[Edge, ...]
    connections: tuple[Connection, ...] = ()
    netconvert_options: tuple[str, ...] = ()


class NetworkFiles(_Struct, frozen=True, tag="files", tag_field="kind"):
    net_file: str  # loaded: an absolute path
    route_files: Annotated[tuple[str, ...], msgspec.Meta(min_length=1)]  # loaded: absolute paths
    # the SHA-1 of net_file with its commented-out phases restored (sumo-rl's copies of RESCO's
    # Ingolstadt nets; sumo_bridge.resources.restore_phases): loaded, net_file is that copy
    restore_phases_sha1: str | None = None
    _unhashed: ClassVar[frozenset[str]] = frozenset({"restore_phases_sha1"})  # net_file says it


class Signal(_Struct, frozen=True):
    tls_id: str
    # SUMO phase index for action 0 (NS green), 1 (EW green)
    action_phases: tuple[NonNegative, NonNegative]
    program: tuple[Phase, ...] = ()  # required for generated networks; files carry their own
    initial_phase: int | None = None  # default: the EW-green phase (SPEC 5, 6.2)

    @property
    def start_phase(self) -> int:
        return self.action_phases[1] if self.initial_phase is None else self.initial_phase


class VType(_Struct, frozen=True):
    id: str
    # SUMO vType attributes: in the file a table; loaded, (name, value as text) in file order
    attrs: dict[str, Any] | tuple[tuple[str, str], ...] = ()


class Route(_Struct, frozen=True):
    id: str
    edges: tuple[str, ...]


class Profile(_Struct, frozen=True):
    """An irregular stream's departure profile: intensity proportional to weights[i] / (edges[i+1]
    - edges[i]) on [edges[i], edges[i+1]), and gaps, in the profile's cumulative time, Gamma(shape)
    distributed (shape 1: a Poisson process; larger: more regular). Fitted to the published route
    file by `python -m benchmarks.heavy_profile` (sumo_bridge.heavy). In the file: a table
    `[demand.profiles.<name>]`."""

    name: str
    edges: Annotated[tuple[float, ...], msgspec.Meta(min_length=2)]  # (K + 1,) s, increasing
    weights: Annotated[  # (K,) >= 0, not all 0
        tuple[Annotated[float, msgspec.Meta(ge=0)], ...], msgspec.Meta(min_length=1)
    ]
    shape: PositiveFloat = 1.0


class Stream(_Struct, frozen=True):
    """A demand stream: deterministic (base_headway set) or irregular, following its profile, or
    m(t) when it has none."""

    route: str
    vtype: str
    count: NonNegative
    depart_lane: int
    base_headway: PositiveFloat | None = None
    profile: str | Profile | None = None  # the file names a [demand.profiles] key


class Modulation(_Struct, frozen=True):
    """One intensity factor shared by every irregular stream of a day, exp(sigma Z - sigma^2 / 2):
    Z(t) a stationary Gaussian (Ornstein-Uhlenbeck) process of correlation time tau_s, drawn from
    the demand seed (sumo_bridge.generate). In the file: `[demand.modulation]`."""

    sigma: Annotated[float, msgspec.Meta(ge=0)]
    tau_s: PositiveFloat


class Demand(_Struct, frozen=True):
    end: float
    # (t, m): m(t) log-linear between knots
    knots: Annotated[tuple[tuple[float, float], ...], msgspec.Meta(min_length=1)]
    depart_decimals: int = 2
    seed: int = 0
    routes: tuple[Route, ...] = ()
    streams: tuple[Stream, ...] = ()
    modulation: Modulation | None = None
    # "fixed": one day (demand seed `seed`) for every run; "per_seed": a fresh day per run
    # (sumo_bridge.generate.day_seed)
    days: Literal["fixed", "per_seed"] = "fixed"


class SimulationOptions(_Struct, frozen=True):
    begin: float = 0.0
    end: float = 3600.0
    time_to_teleport: float = -1.0
    decision_interval: Annotated[int, msgspec.Meta(ge=1)] = 10
    sumo_options: tuple[str, ...] = ()


class Disturbances(_Struct, frozen=True):
    """SPEC 3. Weather and occlusion act in the sensor channel; the accident runs inside SUMO.
    In a file, the keys given override a base set (the defaults, or the scenario's own)."""

    weather: bool = False
    accident: bool = False
    occlusion: bool = False
    weather_start: float = 1500.0
    weather_end: float = 2000.0
    accident_arm_time: float = 2000.0
    accident_edge: str = "east_in"
    accident_window_m: PositiveFloat = 10.0
    accident_duration_s: PositiveFloat = 300.0
    name: str = ""  # S0..S4 when taken from disturbances.toml
    # the sensor channel's noise (SPEC 3's detection and occlusion); False: clean detectors (S0)
    noise: bool = True


# a network scenario's accident edge by default: its busiest controlled approach at arm time
BUSIEST = "busiest"
RESCO_TABLE = "configs/scenarios/resco/signals.json"  # RESCO's per-signal phases and lanes


class Signals(_Struct, frozen=True):
    """A network's signal protocol (RESCO.md 2-3): which lights the driver controls (the others
    keep their own programs), their greens, and the yellow between two greens."""

    # in light order; "all" (loaded: ()) = every light of the network
    controlled: Literal["all"] | tuple[str, ...] = ()
    # net_plan, or RESCO's table (resco_map); in the file also a table tls -> green states, loaded
    # into `listed` (greens then "derived" for the lights not listed)
    greens: Literal["derived", "resco"] | dict[str, tuple[str, ...]] = "derived"
    listed: tuple[tuple[str, tuple[str, ...]], ...] = ()  # (tls, green states): given greens
    resco_map: str = ""  # key in the RESCO table (greens = "resco")
    resco_table: str = ""  # loaded: the absolute path of the RESCO table (greens = "resco")
    yellow_s: NonNegative = 3  # Y


class _Directions(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """`[directions]` as the file writes it; loaded, `Scenario.directions` is (NS, EW)."""

    NS: tuple[str, ...]
    EW: tuple[str, ...]


class Scenario(_Struct, frozen=True):
    name: str
    network: GeneratedNetwork | NetworkFiles
    signal: Signal | None = None  # the paper's junction; None for a network scenario
    # incoming edges of (NS, EW); () for a network
    directions: _Directions | tuple[tuple[str, ...], ...] = ()
    simulation: SimulationOptions = SimulationOptions()
    disturbances: Disturbances = Disturbances()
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

    def replace(self, **changes: Any) -> Scenario:
        return msgspec.structs.replace(self, **changes)

    def with_disturbances(self, disturbances: str | Disturbances) -> Scenario:
        if isinstance(disturbances, str):
            disturbances = load_disturbances(disturbances, base=self.disturbances)
        return msgspec.structs.replace(self, disturbances=disturbances)

    def to_dict(self) -> dict[str, Any]:
        return facts(self)

    def content_hash(self, extra: str = "") -> str:
        """Hash of what the generated SUMO files depend on (network, signal, vtypes, demand),
        and a network scenario's signal protocol."""
        key = {
            "network": facts(self.network),
            "signal": facts(self.signal),
            "vtypes": facts(self.vtypes),
            "demand": facts(self.demand),
            "extra": extra,
        }
        if self.signals is not None:  # absent for the junction: its hashes stay as they were
            key["signals"] = facts(self.signals)
        blob = json.dumps(key, sort_keys=True, separators=(",", ":")).encode()
        return hashlib.sha256(blob).hexdigest()[:20]


def facts(value: Any) -> Any:
    """A loaded config value as plain data for hashes and records: Structs as dicts of their
    fields (by Python name, with a tagged Struct's tag; input-only fields left out), tuples as
    lists."""
    if isinstance(value, msgspec.Struct):
        out = {
            f: facts(getattr(value, f))
            for f in value.__struct_fields__
            if f not in getattr(value, "_unhashed", ())
        }
        config = value.__struct_config__
        if config.tag_field is not None:
            out[config.tag_field] = config.tag
        return out
    if isinstance(value, tuple | list):
        return [facts(v) for v in value]
    return value


# ----------------------------------------------------------------------------------------------
# Loading: decode (sumo_bridge.config), then what a type cannot say, then normalise.


class _Head(msgspec.Struct, frozen=True):
    """The name and network alone (other keys allowed): checked before the rest of the table, so
    that a user's missing files are named first, whatever else their table lacks."""

    name: str
    network: GeneratedNetwork | NetworkFiles


def _resolve_path(path: str) -> str:
    return str(resolve(path))


def _files(source: str, net: NetworkFiles) -> NetworkFiles:
    net_file = _resolve_path(net.net_file)
    route_files = tuple(_resolve_path(r) for r in net.route_files)
    for where, p in [("network.net_file", net_file)] + [
        (f"network.route_files[{i}]", r) for i, r in enumerate(route_files)
    ]:
        if not Path(p).is_file():
            raise fail(source, where, f"file not found: {p}")
    if net.restore_phases_sha1 is not None:
        try:
            net_file = str(restore_phases(net_file, net.restore_phases_sha1))
        except ResourceError as err:
            raise fail(source, "network.restore_phases_sha1", str(err)) from None
    return msgspec.structs.replace(net, net_file=net_file, route_files=route_files)


def _generated(source: str, net: GeneratedNetwork) -> GeneratedNetwork:
    node_ids = {n.id for n in net.nodes}
    if len(node_ids) != len(net.nodes):
        raise fail(source, "network.nodes", "duplicate node id")
    for i, e in enumerate(net.edges):
        for key, node in (("from", e.from_node), ("to", e.to_node)):
            if node not in node_ids:
                raise fail(source, f"network.edges[{i}].{key}", f"unknown node {node!r}")
    lanes_of = {e.id: e.lanes for e in net.edges}
    if len(lanes_of) != len(net.edges):
        raise fail(source, "network.edges", "duplicate edge id")
    for i, c in enumerate(net.connections):
        w = f"network.connections[{i}]"
        for eid, lane, key, lane_key in ((c.from_edge, c.from_lane, "from", "from_lane"),
                                         (c.to_edge, c.to_lane, "to", "to_lane")):  # fmt: skip
            if eid not in lanes_of:
                raise fail(source, f"{w}.{key}", f"unknown edge {eid!r}")
            if not 0 <= lane < lanes_of[eid]:
                raise fail(source, f"{w}.{lane_key}", f"edge {eid!r} has {lanes_of[eid]} lanes")
    return net


def _disturbances(source: str, where: str, table: Any, base: Disturbances) -> Disturbances:
    """The disturbance table ``table`` (the keys given) over ``base``."""
    if not isinstance(table, dict):
        raise fail(source, where, f"Expected `object`, got `{type(table).__name__}`")
    out = decode({**msgspec.structs.asdict(base), **table}, Disturbances, source, where)
    if out.weather_end <= out.weather_start:
        raise fail(source, f"{where}.weather_end", "must be after weather_start")
    return out


def load_disturbances(name: str, base: Disturbances | None = None) -> Disturbances:
    """A named disturbance set (S0..S4) from configs/scenarios/disturbances.toml over `base`."""
    source = str(DISTURBANCES_FILE)
    table = read_toml(DISTURBANCES_FILE, "disturbances")
    if name not in table:
        raise fail(source, name, f"unknown disturbance set; known: {sorted(table)}")
    out = _disturbances(source, name, table[name], base or Disturbances())
    return msgspec.structs.replace(out, name=name)


def _demand(
    source: str, d: Demand, profiles: dict[str, Profile], edge_ids: set[str], vtype_ids: set[str]
) -> Demand:
    for i, (t, m) in enumerate(d.knots):
        if m <= 0 or not math.isfinite(m):
            raise fail(source, f"demand.knots[{i}]", f"multiplier must be > 0, got {m}")
        if i and t <= d.knots[i - 1][0]:
            raise fail(source, f"demand.knots[{i}]", "knot times must increase")
    for i, r in enumerate(d.routes):
        for e in r.edges:
            if e not in edge_ids:
                raise fail(source, f"demand.routes[{i}].edges", f"unknown edge {e!r}")
    route_ids = {r.id for r in d.routes}
    streams = []
    for i, s in enumerate(d.streams):
        where = f"demand.streams[{i}]"
        if s.route not in route_ids:
            raise fail(source, f"{where}.route", f"unknown route {s.route!r}")
        if s.vtype not in vtype_ids:
            raise fail(source, f"{where}.vtype", f"unknown vtype {s.vtype!r}")
        if isinstance(s.profile, Profile):
            raise fail(source, f"{where}.profile", "name a profile of [demand.profiles]")
        if s.profile is not None and s.profile not in profiles:
            raise fail(
                source, f"{where}.profile",
                f"unknown profile {s.profile!r}; known: {sorted(profiles)}",
            )  # fmt: skip
        if s.profile is not None and s.base_headway is not None:
            raise fail(
                source, f"{where}.profile", "a deterministic stream (base_headway) takes no profile"
            )
        if s.profile is not None:
            s = msgspec.structs.replace(s, profile=profiles[s.profile])
        streams.append(s)
    return msgspec.structs.replace(d, streams=tuple(streams))


def _profile(source: str, name: str, table: Any, end: float) -> Profile:
    where = f"demand.profiles.{name}"
    if not isinstance(table, dict):
        raise fail(source, where, f"Expected `object`, got `{type(table).__name__}`")
    p = decode({**table, "name": name}, Profile, source, where)
    if any(b <= a for a, b in zip(p.edges, p.edges[1:], strict=False)):
        raise fail(source, f"{where}.edges", "bin edges must increase")
    if p.edges[0] < 0 or p.edges[-1] > end:
        raise fail(source, f"{where}.edges", f"bin edges must lie in [0, demand.end = {end}]")
    if len(p.weights) != len(p.edges) - 1:
        raise fail(
            source, f"{where}.weights", f"{len(p.weights)} weights for {len(p.edges) - 1} bins"
        )
    if not sum(p.weights) > 0:
        raise fail(source, f"{where}.weights", "at least one weight must be > 0")
    return p


def parse_scenario(table: dict, source: str = "<scenario>") -> Scenario:
    """A validated Scenario from a parsed TOML table."""
    table = dict(table)
    disturbances = table.pop("disturbances", {})  # over a base set: read apart
    profiles: dict[str, Any] = {}
    if isinstance(table.get("demand"), dict) and "profiles" in table["demand"]:
        table["demand"] = dict(table["demand"])
        profiles = decode(table["demand"].pop("profiles"), dict[str, Any], source,
                          "demand.profiles")  # fmt: skip
    head = decode(table, _Head, source)
    generated = isinstance(head.network, GeneratedNetwork)
    network = _generated(source, head.network) if generated else _files(source, head.network)
    raw = msgspec.structs.replace(decode(table, Scenario, source), network=network)
    if raw.signals is not None:  # a network scenario (its checks read the net: another module)
        from sumo_bridge.netscenario import network_scenario

        return network_scenario(source, raw, disturbances)
    for key, value in (("signal", raw.signal), ("directions", raw.directions or None)):
        if value is None:
            raise fail(
                source,
                key,
                "missing: a junction needs [signal] and [directions], a network [signals]",
            )
    sig, dirs = raw.signal, raw.directions
    assert sig is not None
    if not isinstance(dirs, _Directions):
        raise fail(source, "directions", "a table of NS and EW edges")
    program = sig.program
    if generated:
        if not program:
            raise fail(source, "signal.program", "a generated network needs a signal program")
        if len({len(p.state) for p in program}) != 1:
            raise fail(source, "signal.program", "all phase states must have the same length")
    if program and max(sig.action_phases) >= len(program):
        raise fail(source, "signal.action_phases", f"index beyond the {len(program)}-phase program")
    directions = (dirs.NS, dirs.EW)
    flat = [e for d in directions for e in d]
    if len(set(flat)) != len(flat) or not all(directions):
        raise fail(source, "directions", "each direction needs edges, and no edge may be in both")
    edge_ids = {e.id for e in network.edges} if isinstance(network, GeneratedNetwork) else None
    for e in flat if edge_ids is not None else ():
        if e not in edge_ids:
            raise fail(source, "directions", f"unknown edge {e!r}")
    vtypes = []
    for i, v in enumerate(raw.vtypes):
        if not isinstance(v.attrs, dict):
            raise fail(source, f"vtypes[{i}].attrs", "a table of SUMO vType attributes")
        vtypes.append(VType(v.id, tuple((k, str(a)) for k, a in v.attrs.items())))
    demand = raw.demand
    if demand is not None:
        if edge_ids is None:
            raise fail(source, "demand", "a 'files' network brings its own routes; remove [demand]")
        end = demand.end
        named = {name: _profile(source, name, p, end) for name, p in profiles.items()}
        demand = _demand(source, demand, named, edge_ids, {v.id for v in vtypes})
    elif generated:
        raise fail(source, "demand", "a generated network needs a [demand] table")
    scenario = msgspec.structs.replace(
        raw,
        directions=directions,
        disturbances=_disturbances(source, "disturbances", disturbances, Disturbances()),
        vtypes=tuple(vtypes),
        demand=demand,
    )
    if not generated:  # the user's net holds the scenario's edges and light (read as XML)
        from sumo_bridge.netscenario import check_junction_files

        check_junction_files(scenario, source)
    return scenario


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
        raise ConfigError(f"scenario {name_or_path!r} not found at {p}; known: {known}")
    table = read_toml(p, "scenario")
    scenario = parse_scenario(table, str(p))
    if disturbances is not None:
        scenario = scenario.with_disturbances(disturbances)
    return scenario
