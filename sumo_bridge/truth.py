"""Trip-level truth of one finished run, read from SUMO's own outputs (SPEC 4, last paragraph).

tripinfo.xml (with the emissions device: the integrated CO2 of every vehicle) and statistics.xml;
the keys are listed in `RunSummary`. `read_net_truth` also returns the trips' columns that
RESCO's metrics need (sumo_bridge.delay.resco_metrics), from the same single pass.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET
from xml.sax.saxutils import unescape

import numpy as np

# One pass over tripinfo.xml: the attributes come in SUMO's fixed order, the emissions device's
# element right after each trip's opening tag (a trip without it is not matched and is caught by
# the count check below).
_TRIP = re.compile(
    rb'departDelay="([^"]*)" arrival="([^"]*)"[^>]*waitingTime="([^"]*)"[^>]*timeLoss="([^"]*)"'
    rb'[^>]*>\s*<emissions [^>]*CO2_abs="([^"]*)"'
)


_QUOTES = {"&quot;": '"', "&apos;": "'"}
# The same pass with what RESCO's metrics read as well (attributes in SUMO's order).
_NET_TRIP = re.compile(
    rb'<tripinfo id="([^"]*)" depart="([^"]*)"[^>]*departDelay="([^"]*)" arrival="([^"]*)"'
    rb'[^>]*duration="([^"]*)"[^>]*waitingTime="([^"]*)"[^>]*timeLoss="([^"]*)"'
    rb'[^>]*>\s*<emissions [^>]*CO2_abs="([^"]*)"'
)


def _trips(outdir: str, pattern: re.Pattern) -> list:
    with open(os.path.join(outdir, "tripinfo.xml"), "rb") as f:
        data = f.read()
    start = data.find(b"<tripinfos")
    data = data[start:] if start >= 0 else data
    n = data.count(b"<tripinfo ")
    trips = pattern.findall(data)
    if len(trips) != n:
        raise RuntimeError(
            f"tripinfo.xml: {n} trips but {len(trips)} complete records; cannot read it"
        )
    return trips


def read_truth(outdir: str) -> dict[str, float]:
    """Trip-level truth from `outdir`'s tripinfo.xml (one regex pass instead of an XML parse: the
    file is large and its layout fixed) and statistics.xml."""
    trips = _trips(outdir, _TRIP)
    delay, arrival, wait, loss, co2 = np.asarray(trips, dtype=np.float64).reshape(-1, 5).T
    return _truth(outdir, len(trips), delay, arrival, wait, loss, co2)


def read_net_truth(outdir: str) -> tuple[dict[str, float], dict[str, np.ndarray]]:
    """`read_truth`, and per trip (file order) id, depart, departDelay, timeLoss, duration,
    waitingTime, arrival as sumo_bridge.delay.read_tripinfo gives them."""
    trips = _trips(outdir, _NET_TRIP)
    ids = np.array([unescape(t[0].decode(), _QUOTES) for t in trips], object)
    values = np.asarray([t[1:] for t in trips], dtype=np.float64).reshape(-1, 7)
    depart, delay, arrival, duration, wait, loss, co2 = values.T
    columns = {
        "id": ids, "depart": depart, "departDelay": delay, "timeLoss": loss,
        "duration": duration, "waitingTime": wait, "arrival": arrival,
    }  # fmt: skip
    return _truth(outdir, len(trips), delay, arrival, wait, loss, co2), columns


def _truth(outdir: str, n: int, delay, arrival, wait, loss, co2) -> dict[str, float]:
    truth: dict[str, float] = {}
    truth.update(
        trips=float(n),
        arrived=float(np.count_nonzero(arrival >= 0)),
        tripinfo_waiting_time_sum=float(wait.sum()),
        tripinfo_time_loss_sum=float(loss.sum()),
        tripinfo_depart_delay_sum=float(delay.sum()),
        tripinfo_waiting_time_mean=float(wait.sum()) / max(n, 1),
        tripinfo_time_loss_mean=float(loss.sum()) / max(n, 1),
        tripinfo_depart_delay_mean=float(delay.sum()) / max(n, 1),
        co2_integrated_mg=float(co2.sum()),
    )
    root = ET.parse(os.path.join(outdir, "statistics.xml")).getroot()
    v, tp, sf = root.find("vehicles"), root.find("teleports"), root.find("safety")
    if v is not None:
        truth.update(
            loaded=float(v.get("loaded", "0")),
            inserted=float(v.get("inserted", "0")),
            running_at_end=float(v.get("running", "0")),
            waiting_at_end=float(v.get("waiting", "0")),
        )
    if tp is not None:
        # total includes collision teleports (SUMO's collision.action default); jam teleports are
        # off (time-to-teleport -1)
        truth["teleports"] = float(tp.get("total", "0"))
        for key, attr in (("jam", "jam"), ("yield", "yield"), ("wrong_lane", "wrongLane")):
            truth[f"teleports_{key}"] = float(tp.get(attr, "0"))
    if sf is not None:
        truth["collisions"] = float(sf.get("collisions", "0"))
    return truth
