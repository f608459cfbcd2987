"""RESCO's trip-level metrics from a tripinfo file and the route files (RESCO.md 7).

delay = [sum over departed v of (timeLoss_v + departDelay_v) + sum over u in U of (end - depart_u)]
        / (|T| + |U|)

T is every vehicle in the tripinfo (unfinished ones included, written at close with
``--tripinfo-output.write-unfinished``). U, as RESCO computes it: the `<vehicle>` elements of the
route files scheduled after s*, the scheduled depart of the departed vehicle with the latest actual
depart. `<trip>` elements are not scanned (RESCO's bug: on trip-based maps U is empty), so the
never-departed count is also reported the honest way, over both tags (`undeparted`).
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from collections.abc import Sequence
from pathlib import Path

import numpy as np

TRIP_FIELDS = ("depart", "departDelay", "timeLoss", "duration", "waitingTime", "arrival")


def read_tripinfo(path: str | Path) -> dict[str, np.ndarray]:
    """Per departed vehicle (file order): id and the TRIP_FIELDS as float arrays."""
    ids: list[str] = []
    values: list[list[float]] = []
    for _, el in ET.iterparse(path, events=("end",)):
        if el.tag == "tripinfo":
            ids.append(el.get("id"))
            values.append([float(el.get(f)) for f in TRIP_FIELDS])
            el.clear()
    arr = np.asarray(values, np.float64).reshape(-1, len(TRIP_FIELDS))
    return {"id": np.asarray(ids, object), **{f: arr[:, i] for i, f in enumerate(TRIP_FIELDS)}}


def read_schedule(route_files: Sequence[str | Path]) -> dict[str, tuple[str, float]]:
    """Vehicle id -> (tag, scheduled depart) for every `<vehicle>` and `<trip>` of the files."""
    out: dict[str, tuple[str, float]] = {}
    for path in route_files:
        for _, el in ET.iterparse(path, events=("end",)):
            if el.tag in ("vehicle", "trip"):
                try:
                    out[el.get("id")] = (el.tag, float(el.get("depart")))
                except (TypeError, ValueError):
                    pass  # "triggered" and similar departs have no scheduled time
                el.clear()
    return out


def resco_metrics(
    tripinfo: dict[str, np.ndarray],
    schedule: dict[str, tuple[str, float]],
    begin: float,
    end: float,
) -> dict[str, float]:
    """RESCO's delay, trip time and waiting time means, throughput (arrived vehicles), and the
    departed and undeparted counts.

    Vehicles scheduled before ``begin`` (SUMO drops them) are neither departed nor undeparted.
    """
    n = len(tripinfo["id"])
    delays = tripinfo["timeLoss"] + tripinfo["departDelay"]
    if n:
        last = int(np.argmax(tripinfo["depart"]))  # first in file order on a tie
        s_star = tripinfo["depart"][last] - tripinfo["departDelay"][last]
        s_star = schedule.get(tripinfo["id"][last], ("", s_star))[1]
    else:
        s_star = -np.inf
    u = np.array([d for tag, d in schedule.values() if tag == "vehicle" and d > s_star], np.float64)
    departed = set(tripinfo["id"])
    never = [d for v, (_, d) in schedule.items() if v not in departed and begin <= d < end]
    total = delays.sum() + (end - u).sum()
    mean = float(total / (n + u.size)) if n + u.size else float("nan")
    return {
        "delay_mean": mean,
        "trip_time_mean": float(tripinfo["duration"].mean()) if n else float("nan"),
        "waiting_time_mean": float(tripinfo["waitingTime"].mean()) if n else float("nan"),
        "throughput": float(np.count_nonzero(tripinfo["arrival"] >= 0)),
        "departed": float(n),
        "undeparted": float(len(never)),
        "resco_undeparted": float(u.size),
    }
