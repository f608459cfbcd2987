"""What sumo-rl mode's per-lane reads cost in a worker: lane subscriptions (what
sumo_bridge.measure.SumoRLMeasure does) against sumo-rl's per-lane getters, on one map's episode.

Run in a subprocess of its own (`python -m perf.env_reads MAP STEPS`: libsumo allows one
simulation per process); it steps SUMO Δ = 5 s at a time with the net's own programs and, at each
decision, reads every light's lanes' vehicle number, halting number, mean length and vehicle ids
three ways (a lane subscription, the getters, libsumo's raw extension functions; rotating which
goes first), checks they agree, and prints the microseconds per decision as JSON.
"""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path


def reads(net: str, routes: str, begin: float, steps: int, delta: float = 5.0) -> dict:
    """In this process: per decision, the microseconds of each way of reading every light's lanes'
    vehicle number, halting number, mean length and vehicle ids; and the lanes read."""
    from sumo_bridge._libsumo import libsumo

    libsumo.start(["sumo", "-n", net, "-r", routes, "-b", str(begin), "--no-step-log",
                   "--no-warnings", "--seed", "1"])  # fmt: skip
    c = libsumo.constants
    vars_ = (c.LAST_STEP_VEHICLE_NUMBER, c.LAST_STEP_VEHICLE_HALTING_NUMBER, c.LAST_STEP_LENGTH,
             c.LAST_STEP_VEHICLE_ID_LIST)  # fmt: skip
    tl, lane = libsumo.trafficlight, libsumo.lane
    raw = getattr(getattr(libsumo, "libsumo", None), "_libsumo", lane)
    lanes = [ln for t in tl.getIDList() for ln in dict.fromkeys(tl.getControlledLanes(t))]
    for ln in lanes:
        lane.subscribe(ln, vars_)

    def subscription():
        res = lane.getAllSubscriptionResults()
        return [tuple(res[ln][v] for v in vars_) for ln in lanes]

    def getters():
        return [(lane.getLastStepVehicleNumber(ln), lane.getLastStepHaltingNumber(ln),
                 lane.getLastStepLength(ln), lane.getLastStepVehicleIDs(ln))
                for ln in lanes]  # fmt: skip

    names = ("VehicleNumber", "HaltingNumber", "Length", "VehicleIDs")
    n_, h_, l_, i_ = (getattr(raw, f"lane_getLastStep{x}") for x in names)

    def raw_getters():
        return [(n_(ln), h_(ln), l_(ln), i_(ln)) for ln in lanes]

    ways = {"subscription": subscription, "getters": getters, "raw getters": raw_getters}
    total = dict.fromkeys(ways, 0.0)
    t = libsumo.simulation.getTime()
    for k in range(steps):
        libsumo.simulationStep(t + delta)
        t = libsumo.simulation.getTime()
        names = list(ways)
        names = names[k % len(names) :] + names[: k % len(names)]  # rotate who goes first
        got = {}
        for name in names:
            t0 = time.perf_counter()
            got[name] = ways[name]()
            total[name] += time.perf_counter() - t0
        if len({repr(v) for v in got.values()}) != 1:
            raise AssertionError(f"the reads differ at t = {t}")
    libsumo.close()
    return {"us": {k: v / steps * 1e6 for k, v in total.items()}, "lanes": len(lanes),
            "steps": steps}  # fmt: skip


def measure(kwargs: dict, steps: int) -> dict:
    """`reads` for a map's sumo-rl kwargs (perf.env_equality.map_kwargs), in a subprocess."""
    args = [kwargs["net_file"], kwargs["route_file"], str(kwargs.get("begin_time", 0)), str(steps)]
    proc = subprocess.run([sys.executable, "-m", "perf.env_reads", *args], capture_output=True,
                          text=True, cwd=Path(__file__).resolve().parents[1])  # fmt: skip
    if proc.returncode != 0:
        raise RuntimeError(f"perf.env_reads failed:\n{proc.stderr[-3000:]}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


if __name__ == "__main__":
    net, routes, begin, steps = sys.argv[1:5]
    print(json.dumps(reads(net, routes, float(begin), int(steps))))
