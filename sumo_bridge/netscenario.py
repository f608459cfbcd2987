"""Network scenarios: a `[signals]` table checked against its net and route files, the signal plans
it implies (sumo_bridge.signals), and a user's own network as a scenario.

Every check runs when the scenario is loaded, before any run, and its error reads "source: field:
what": a light that is not in the net, a green whose state length differs from the light's
links, a route file that uses edges the net does not have, a RESCO table that does not hold the
map or the light, an accident edge that does not exist. No libsumo: the files are read as XML.

Light order: the `controlled` list as given; for "all", RESCO's agent order when the greens come
from its table (`lights_in_order`), else byte-lexicographic (SUMO's `trafficlight.getIDList`).
"""

from __future__ import annotations

import functools
import json
import os
import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import msgspec

from sumo_bridge.config import ConfigError, fail, read_toml
from sumo_bridge.scenario import (
    BUSIEST,
    RESCO_TABLE,
    Disturbances,
    NetworkFiles,
    Scenario,
    Signals,
    _disturbances,
    _resolve_path,
    parse_scenario,
)
from sumo_bridge.signals import (
    LightPlan,
    NetLight,
    SignalError,
    net_plan,
    read_net_lights,
    resco_plan,
)

STATE_LETTERS = frozenset("rRyYgGsuoO")  # SUMO's signal state letters
PROTOCOL_TABLES = frozenset({"name", "simulation", "signals", "disturbances"})


def network_scenario(source: str, raw: Scenario, disturbances: Any) -> Scenario:
    """A `[signals]` scenario from its decoded table (``disturbances``: its `[disturbances]`
    table, over the network default): the table's own checks, normalised, then those against
    its net and routes (`check_network_scenario`)."""
    for key, value in (("signal", raw.signal), ("directions", raw.directions or None),
                       ("demand", raw.demand), ("vtypes", raw.vtypes or None)):  # fmt: skip
        if value is not None:
            raise fail(source, key, "a network scenario's [signals] replaces this table")
    if not isinstance(raw.network, NetworkFiles):
        raise fail(source, "network.kind", "a network scenario needs a 'files' network")
    sig, sim = raw.signals, raw.simulation
    assert sig is not None
    if sig.yellow_s >= sim.decision_interval:
        raise fail(
            source, "signals.yellow_s",
            f"{sig.yellow_s} s must be shorter than the decision interval "
            f"({sim.decision_interval} s)",
        )  # fmt: skip
    if sim.end <= sim.begin:
        raise fail(source, "simulation.end", "must be after simulation.begin")
    listed = isinstance(sig.greens, dict)
    if sig.greens == "resco" and not sig.resco_map:
        raise fail(source, "signals.resco_map", 'greens = "resco" needs the map\'s key')
    signals = msgspec.structs.replace(
        sig,
        controlled=() if sig.controlled == "all" else sig.controlled,
        greens="derived" if listed else sig.greens,
        listed=tuple(sig.greens.items()) if listed else sig.listed,  # type: ignore[union-attr]
        resco_table=_resolve_path(sig.resco_table or RESCO_TABLE) if sig.greens == "resco" else "",
    )
    base = Disturbances(accident_edge=BUSIEST)
    scenario = msgspec.structs.replace(
        raw,
        signals=signals,
        disturbances=_disturbances(source, "disturbances", disturbances, base),
    )
    check_network_scenario(scenario, source)
    return scenario


# ----------------------------------------------------------------------------------------------
# The files, read once per file version


def _stamp(path: str) -> tuple[str, float, int]:
    st = os.stat(path)
    return (path, st.st_mtime, st.st_size)


@functools.lru_cache(maxsize=16)
def _net(stamp: tuple[str, float, int]) -> tuple[dict[str, NetLight], frozenset[str]]:
    """The net's lights and its (non-internal) edge ids."""
    path = stamp[0]
    edges = frozenset(
        el.get("id", "")
        for _, el in ET.iterparse(path)
        if el.tag == "edge" and el.get("function") != "internal"
    )
    return read_net_lights(path), edges


@functools.lru_cache(maxsize=32)
def _route_edges(stamp: tuple[str, float, int]) -> frozenset[str]:
    """Every edge a route file names: routes' `edges`, trips' and flows' `from`/`to`/`via`."""
    used: set[str] = set()
    for _, el in ET.iterparse(stamp[0]):
        tag = el.tag
        if tag == "route":
            used.update((el.get("edges") or "").split())
        elif tag in ("trip", "flow", "vehicle"):
            used.update(e for e in (el.get("from"), el.get("to")) if e)
            used.update((el.get("via") or "").split())
            el.clear()
    return frozenset(used)


@functools.lru_cache(maxsize=4)
def _resco_table(stamp: tuple[str, float, int]) -> dict:
    with open(stamp[0]) as f:
        return json.load(f)


def _xml(source: str, field: str, path: str, read: Any) -> Any:
    """``read(_stamp(path))``; a file that is not well-formed XML is a ConfigError naming it."""
    try:
        return read(_stamp(path))
    except ET.ParseError as err:
        raise fail(source, field, f"{path} is not well-formed XML: {err}") from None


def check_junction_files(scenario: Scenario, source: str) -> None:
    """A junction on a user's files: its net is well-formed XML and holds the scenario's edges
    and light (sumo_bridge.generate.check_network, the check the pool repeats)."""
    from sumo_bridge.generate import check_network

    net = scenario.network.net_file  # type: ignore[union-attr]
    try:
        check_network(scenario, net)
    except ET.ParseError as err:
        raise fail(source, "network.net_file", f"{net} is not well-formed XML: {err}") from None
    except ValueError as err:
        raise ConfigError(f"{source}: {err}") from None


def net_lights(net_file: str) -> dict[str, NetLight]:
    """Every traffic light of a net file (sumo_bridge.signals.read_net_lights, cached)."""
    return _net(_stamp(net_file))[0]


# ----------------------------------------------------------------------------------------------
# Checks and plans


def _order(signals: Signals, lights: dict[str, NetLight]) -> tuple[str, ...]:
    if signals.controlled:
        return signals.controlled
    if signals.greens == "resco":
        table = _resco_table(_stamp(signals.resco_table))["maps"][signals.resco_map]
        return tuple(table["lights_in_order"])
    return tuple(sorted(lights, key=str.encode))


def _check_greens(source: str, tls: str, states: Sequence[str], light: NetLight) -> None:
    where = f"signals.greens.{tls}"
    n = len(light.phases[0][0]) if light.phases else 0
    if not states:
        raise fail(source, where, "a light needs at least one green")
    if len(set(states)) != len(states):
        raise fail(source, where, "a green is listed twice")
    for k, state in enumerate(states):
        if len(state) != n:
            raise fail(
                source, f"{where}[{k}]",
                f"state {state!r} has {len(state)} signals; light {tls!r} has {n} links",
            )  # fmt: skip
        if not set(state) <= STATE_LETTERS or "y" in state.lower():
            raise fail(source, f"{where}[{k}]", f"{state!r} is not a green state (SUMO letters)")
        if not set(state) & {"g", "G"}:
            raise fail(source, f"{where}[{k}]", f"{state!r} shows no green")


def check_network_scenario(scenario: Scenario, source: str) -> None:
    """The scenario's lights, greens, RESCO table, routes and accident edge fit its net."""
    sig, files = scenario.signals, scenario.network
    assert sig is not None and isinstance(files, NetworkFiles)
    net = files.net_file
    lights, edges = _xml(source, "network.net_file", net, _net)
    if not lights:
        raise fail(source, "network.net_file", f"{net} has no traffic light")
    for i, tls in enumerate(sig.controlled):
        if tls not in lights:
            raise fail(
                source, f"signals.controlled[{i}]",
                f"no traffic light {tls!r} in {net} (it has {_few(sorted(lights))})",
            )  # fmt: skip
    if len(set(sig.controlled)) != len(sig.controlled):
        raise fail(source, "signals.controlled", "a light is listed twice")
    if sig.greens == "resco":
        try:
            table = _resco_table(_stamp(sig.resco_table))
        except OSError as err:
            raise fail(source, "signals.resco_table", f"cannot read it: {err}") from None
        if sig.resco_map not in table["maps"]:
            raise fail(
                source, "signals.resco_map",
                f"{sig.resco_map!r} is not in {sig.resco_table} (maps: {sorted(table['maps'])})",
            )  # fmt: skip
    order = _order(sig, lights)
    listed = dict(sig.listed)
    for tls, states in sig.listed:
        if tls not in lights:
            raise fail(source, f"signals.greens.{tls}", f"no traffic light {tls!r} in {net}")
        if tls not in order:
            raise fail(source, f"signals.greens.{tls}", f"light {tls!r} is not controlled")
        _check_greens(source, tls, states, lights[tls])
    for tls in order:
        if tls not in lights:  # a RESCO order naming a light the net lacks
            raise fail(
                source, "signals.resco_map",
                f"the table's light {tls!r} ({sig.resco_map}) is not in {net}",
            )  # fmt: skip
        if sig.greens == "resco" and tls not in listed:
            signals_of = table["maps"][sig.resco_map]["signals"]
            if tls not in signals_of:
                raise fail(source, "signals.resco_map", f"the table has no light {tls!r}")
            states = [g["state"] for g in signals_of[tls]["greens"]]
            _check_greens(source, f"{tls} (RESCO table)", states, lights[tls])
    for i, path in enumerate(files.route_files):
        missing = sorted(_xml(source, f"network.route_files[{i}]", path, _route_edges) - edges)
        if missing:
            raise fail(
                source, f"network.route_files[{i}]",
                f"{path} uses edges that are not in the network {net}: {_few(missing)}",
            )  # fmt: skip
    edge = scenario.disturbances.accident_edge
    if edge != BUSIEST and edge not in edges:
        raise fail(source, "disturbances.accident_edge", f"edge {edge!r} is not in {net}")
    try:
        signal_plans(scenario)
    except SignalError as err:
        raise fail(source, "signals", str(err)) from None


def _few(names: Sequence[str], n: int = 5) -> str:
    shown = ", ".join(repr(x) for x in names[:n])
    return shown + (f" and {len(names) - n} more" if len(names) > n else "")


@functools.lru_cache(maxsize=32)
def _plans(net_file: str, signals: Signals, begin: float) -> tuple[LightPlan, ...]:
    lights = net_lights(net_file)
    listed = dict(signals.listed)
    table = _resco_table(_stamp(signals.resco_table)) if signals.greens == "resco" else None
    plans = []
    for tls in _order(signals, lights):
        if tls in listed:
            plans.append(net_plan(lights[tls], begin, greens=listed[tls]))
        elif table is not None:
            plans.append(resco_plan(table["maps"][signals.resco_map], tls, table["movements"]))
        else:
            plans.append(net_plan(lights[tls], begin))
    return tuple(plans)


def signal_plans(scenario: Scenario) -> tuple[LightPlan, ...]:
    """(L,) the plan of each controlled light, in light order (see the module doc)."""
    if scenario.signals is None:
        raise ValueError(f"scenario {scenario.name!r} is a junction; it has no signal plans")
    files = scenario.network
    assert isinstance(files, NetworkFiles)
    return _plans(files.net_file, scenario.signals, scenario.simulation.begin)


def user_network(
    net_file: str | Path,
    route_files: str | Path | Sequence[str | Path],
    signals_file: str | Path | None = None,
    *,
    name: str = "user",
) -> Scenario:
    """A user's own net and routes as a network scenario. `signals_file`: a signal protocol
    (TOML with `[signals]` and optionally `[simulation]` and `[disturbances]`, as in a scenario
    file); without it every light is controlled with greens derived from its program, Y = 3 s,
    Δ = 10 s, from 0 to 3600 s. Relative paths resolve against the working directory."""
    routes = [route_files] if isinstance(route_files, (str, Path)) else list(route_files)
    table: dict[str, Any] = {
        "name": name,
        "network": {
            "kind": "files",
            "net_file": str(Path(net_file).resolve()),
            "route_files": [str(Path(r).resolve()) for r in routes],
        },
    }
    source = "--net/--routes"
    if signals_file is not None:
        source = str(signals_file)
        protocol = read_toml(signals_file, "signal protocol")
        unknown = sorted(set(protocol) - PROTOCOL_TABLES)
        if unknown:
            raise fail(
                source, unknown[0], "a signal protocol holds [signals], [simulation] and "
                "[disturbances] (and a name) only",
            )  # fmt: skip
        table.update(protocol)
    table.setdefault("signals", {})
    return parse_scenario(table, source)
