"""Trip-level truth of one finished run, read from SUMO's own outputs (SPEC 4, last paragraph).

tripinfo.xml (with the emissions device: the integrated CO2 of every vehicle) and statistics.xml;
the keys are listed in `RunSummary`.
"""

from __future__ import annotations

import os
import re
import xml.etree.ElementTree as ET

import numpy as np

# One pass over tripinfo.xml: the attributes come in SUMO's fixed order, the emissions device's
# element right after each trip's opening tag (a trip without it is not matched and is caught by
# the count check below).
_TRIP = re.compile(
    rb'departDelay="([^"]*)" arrival="([^"]*)"[^>]*waitingTime="([^"]*)"[^>]*timeLoss="([^"]*)"'
    rb'[^>]*>\s*<emissions [^>]*CO2_abs="([^"]*)"'
)


def read_truth(outdir: str) -> dict[str, float]:
    """Trip-level truth from `outdir`'s tripinfo.xml (one regex pass instead of an XML parse: the
    file is large and its layout fixed) and statistics.xml."""
    truth: dict[str, float] = {}
    with open(os.path.join(outdir, "tripinfo.xml"), "rb") as f:
        data = f.read()
    start = data.find(b"<tripinfos")
    data = data[start:] if start >= 0 else data
    n = data.count(b"<tripinfo ")
    trips = _TRIP.findall(data)
    if len(trips) != n:
        raise RuntimeError(
            f"tripinfo.xml: {n} trips but {len(trips)} complete records; cannot read it"
        )
    delay, arrival, wait, loss, co2 = np.asarray(trips, dtype=np.float64).reshape(-1, 5).T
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
