"""Route files spliced: one part of a day's vehicles taken from another file (the demand parts
experiment, closedloop.demand_parts).

A part is a set of (vType, route) pairs, e.g. the buses, or the heavy vehicles on the EW arms. The
spliced file has the base file's vTypes and routes, its vehicles outside the part and the donor's
vehicles inside it, sorted by departure (ties: base before donor, file order within each), so
swapping the whole day for the donor's gives the donor's vehicles in the donor's order.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

EW_ROUTES = ("e_to_w", "w_to_e")
NS_ROUTES = ("n_to_s", "s_to_n")
STRAIGHT = EW_ROUTES + NS_ROUTES
TURNS = ("n_to_w", "s_to_e", "e_to_n", "w_to_s")


def _pairs(vtypes: tuple[str, ...], routes: tuple[str, ...]) -> frozenset[tuple[str, str]]:
    return frozenset((v, r) for v in vtypes for r in routes)


# The parts of the paper's day the experiment swaps (vType, route).
PARTS: dict[str, frozenset[tuple[str, str]]] = {
    "everything": _pairs(("car", "bus", "truck"), STRAIGHT + TURNS),
    "cars": _pairs(("car",), STRAIGHT + TURNS),
    "heavy": _pairs(("bus", "truck"), STRAIGHT),
    "buses": _pairs(("bus",), STRAIGHT),
    "trucks": _pairs(("truck",), STRAIGHT),
    "heavy_ew": _pairs(("bus", "truck"), EW_ROUTES),
    "heavy_ns": _pairs(("bus", "truck"), NS_ROUTES),
    "buses_ew": _pairs(("bus",), EW_ROUTES),
    "buses_ns": _pairs(("bus",), NS_ROUTES),
}


def part_of(name: str) -> frozenset[tuple[str, str]]:
    if name not in PARTS:
        raise ValueError(f"unknown demand part {name!r}; known: {', '.join(PARTS)}")
    return PARTS[name]


def vehicles(route_file: str | Path) -> list[ET.Element]:
    return list(ET.parse(route_file).getroot().iter("vehicle"))


def splice(base: str | Path, donor: str | Path, part: frozenset[tuple[str, str]]) -> str:
    """The route file text: ``base`` with its vehicles in ``part`` replaced by ``donor``'s."""
    root = ET.parse(base).getroot()
    head = [el for el in root if el.tag in ("vType", "route")]
    inside = [v for v in vehicles(donor) if (v.get("type"), v.get("route")) in part]
    outside = [v for v in root.iter("vehicle") if (v.get("type"), v.get("route")) not in part]
    if not inside:
        raise ValueError(f"{donor}: no vehicle of the part {sorted(part)}")
    rows = [(float(v.get("depart", "nan")), 0, i, v) for i, v in enumerate(outside)]
    rows += [(float(v.get("depart", "nan")), 1, i, v) for i, v in enumerate(inside)]
    rows.sort(key=lambda r: r[:3])
    out = ET.Element("routes")
    out.extend(head)
    out.extend(r[3] for r in rows)
    ET.indent(out, space="", level=0)
    return "<?xml version='1.0' encoding='utf-8'?>\n" + ET.tostring(out, "unicode") + "\n"
