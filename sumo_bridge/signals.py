"""Signal plans of any SUMO network: per traffic light its green phases (the actions), the yellow
between each pair, the lanes it observes, and per action the lanes its movements enter from and
leave to (for wave and pressure scores).

Derived from the network's own static programs as RESCO derives them (RESCO.md 3.1-3.2), or read
from RESCO's signal table (`resco_signals.json`: its lane sets, phase pairs and valid actions).
No libsumo: the net file is parsed as XML.

Shapes: P actions (greens), N observed lanes, K outbound lanes of one light.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

RESCO_SAMPLE_S = 500  # RESCO samples the default program for 500 s from `begin` (RESCO.md 3.1)


class SignalError(ValueError):
    """A signal plan does not fit its network; the message names the light and what is wrong."""


@dataclass(frozen=True)
class NetLight:
    """One traffic light of a net file: its first static program and its controlled links."""

    tls_id: str
    phases: tuple[tuple[str, float], ...]  # (state, duration s) in program order
    links: tuple[tuple[int, str, str], ...]  # (link index, in lane, out lane) per connection


@dataclass(frozen=True)
class LightPlan:
    """How one light is driven and observed (structure; `plan_arrays` pads them into arrays)."""

    tls_id: str
    greens: tuple[str, ...]  # (P,) signal states, action order
    yellows: tuple[tuple[int, ...], ...]  # (P, P) program index of the yellow i -> j; -1 direct
    yellow_states: tuple[str, ...]  # in program order, after the greens
    lanes: tuple[str, ...]  # (N,) observed incoming lanes
    inbound: np.ndarray  # (P, N) int: how often each lane counts in action p's movements
    out_lanes: tuple[str, ...]  # (K,) lanes the movements leave to
    out_owner: tuple[str | None, ...]  # (K,) the light that observes each out lane (RESCO)
    outbound: np.ndarray  # (P, K) int
    choosable: np.ndarray  # (P,) bool: wave/pressure baselines may pick it (RESCO valid_acts)

    @property
    def program(self) -> tuple[str, ...]:
        """The installed program's states: the greens, then the yellows."""
        return (*self.greens, *self.yellow_states)


def read_net_lights(net_file: str | Path) -> dict[str, NetLight]:
    """Every tlLogic of a net file (its first program) with its controlled connections."""
    root = ET.parse(net_file).getroot()
    phases: dict[str, tuple[tuple[str, float], ...]] = {}
    for tl in root.iter("tlLogic"):
        if tl.get("id") not in phases:
            phases[tl.get("id")] = tuple(
                (p.get("state"), float(p.get("duration"))) for p in tl.iter("phase")
            )
    links: dict[str, list[tuple[int, str, str]]] = {t: [] for t in phases}
    for c in root.iter("connection"):
        if c.get("tl") in links:
            in_lane = f"{c.get('from')}_{c.get('fromLane')}"
            out_lane = f"{c.get('to')}_{c.get('toLane')}"
            links[c.get("tl")].append((int(c.get("linkIndex")), in_lane, out_lane))
    return {t: NetLight(t, phases[t], tuple(sorted(links[t]))) for t in phases}


def resco_greens(phases: tuple[tuple[str, float], ...], begin: float) -> list[str]:
    """RESCO's action set: the distinct states shown in the first 500 s from ``begin`` under the
    static program (offset 0, cycle aligned to t = 0), in order of first appearance, without
    states holding a yellow and those of red/stop links only."""
    durations = np.array([d for _, d in phases])
    cycle = durations.sum()
    ends = np.cumsum(durations)
    greens: list[str] = []
    for t in np.arange(begin, begin + RESCO_SAMPLE_S):
        state = phases[int(np.searchsorted(ends, t % cycle, side="right"))][0]
        if "y" in state or set(state) <= {"r", "s"} or state in greens:
            continue
        greens.append(state)
    return greens


def yellow_table(
    greens: list[str] | tuple[str, ...],
) -> tuple[tuple[tuple[int, ...], ...], tuple[str, ...]]:
    """RESCO's yellows (RESCO.md 3.2): for each ordered pair i != j, green i with every link that is
    green in i and red in j turned yellow; program index P + k in creation order, -1 when no link
    changes (a direct switch)."""
    p = len(greens)
    table = [[-1] * p for _ in range(p)]
    states: list[str] = []
    for i, a in enumerate(greens):
        for j, b in enumerate(greens):
            if i == j:
                continue
            y = "".join("y" if x in "Gg" and z in "rs" else x for x, z in zip(a, b, strict=True))
            if y != a:
                table[i][j] = p + len(states)
                states.append(y)
    return tuple(tuple(r) for r in table), tuple(states)


def net_plan(light: NetLight, begin: float, greens: Sequence[str] | None = None) -> LightPlan:
    """A light's plan from its own program: RESCO's greens (or the `greens` given) and yellows; the
    observed lanes are the controlled links' incoming lanes, and action p's movements are the
    links it shows green."""
    greens = resco_greens(light.phases, begin) if greens is None else list(greens)
    if not greens:
        raise SignalError(f"light {light.tls_id!r}: its program shows no green phase")
    yellows, yellow_states = yellow_table(greens)
    lanes = tuple(dict.fromkeys(i for _, i, _ in light.links))
    out_lanes = tuple(dict.fromkeys(o for _, _, o in light.links))
    inbound = np.zeros((len(greens), len(lanes)), np.int64)
    outbound = np.zeros((len(greens), len(out_lanes)), np.int64)
    for p, state in enumerate(greens):
        for index, i, o in light.links:
            if state[index] in "Gg":
                inbound[p, lanes.index(i)] += 1
                outbound[p, out_lanes.index(o)] += 1
    return LightPlan(
        light.tls_id,
        tuple(greens),
        yellows,
        yellow_states,
        lanes,
        inbound,
        out_lanes,
        (None,) * len(out_lanes),
        outbound,
        np.ones(len(greens), bool),
    )


def resco_plan(map_table: dict, tls_id: str, movements: list[str]) -> LightPlan:
    """A light's plan from RESCO's signal table: its greens and yellows, its `lanes`, and per action
    the lanes of the phase pair mapped to it (a lane counts once per movement that lists it), the
    outbound lanes owned by the downstream light in the movement's direction."""
    sig = map_table["signals"][tls_id]
    greens = [g["state"] for g in sorted(sig["greens"], key=lambda g: g["action"])]
    yellows, yellow_states = yellow_table(greens)
    listed = {(y["from"], y["to"]): y["program_index"] for y in sig["yellows"]}
    built = {(i, j): k for i, r in enumerate(yellows) for j, k in enumerate(r) if k >= 0}
    if listed != built:
        raise SignalError(f"light {tls_id!r}: the table's yellows differ from RESCO's rule")
    pairs = map_table["phase_pairs"]
    valid = sig["valid_acts"]
    if valid is None:  # action K is pair K
        action_of_pair = {p: p for p in range(len(pairs))}
    else:
        action_of_pair = {int(k): int(v) for k, v in valid.items()}
    if any(a >= len(greens) for a in action_of_pair.values()):
        raise SignalError(f"light {tls_id!r}: a phase pair maps to an action it does not have")
    lanes = tuple(sig["lanes"])
    out_lanes: dict[str, str | None] = {}
    for m, ls in sig["lane_sets_outbound"].items():
        for lane in ls:
            out_lanes.setdefault(lane, sig["downstream"].get(m.split("-")[1]))
    out_index = {lane: k for k, lane in enumerate(out_lanes)}
    inbound = np.zeros((len(greens), len(lanes)), np.int64)
    outbound = np.zeros((len(greens), len(out_lanes)), np.int64)
    choosable = np.zeros(len(greens), bool)
    for pair, action in action_of_pair.items():
        choosable[action] = True
        for m in pairs[pair]:
            name = movements[m]
            for lane in sig["lane_sets"].get(name, []):
                inbound[action, lanes.index(lane)] += 1
            for lane in sig["lane_sets_outbound"].get(name, []):
                outbound[action, out_index[lane]] += 1
    return LightPlan(
        tls_id,
        tuple(greens),
        yellows,
        yellow_states,
        lanes,
        inbound,
        tuple(out_lanes),
        tuple(out_lanes.values()),
        outbound,
        choosable,
    )
