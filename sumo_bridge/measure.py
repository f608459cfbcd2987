"""The per-tick measurement of one simulation (SPEC 4), from the calling process's libsumo.

Counts and sums over each direction's incoming edges: "edge" mode (the default) takes SUMO's own
per-edge sums (edge.getWaitingTime / getCO2Emission), "ordered" sums the per-vehicle values in
vehicle.getIDList order (the published runner's order). A vehicle's class is its type id, looked
up once per vehicle. With ``RunConfig.per_second`` the idle and CO2 sums are also sampled after
every 1 s step (the paper's "metrics at 1 s intervals"; SPEC 8), summed over the whole run and
over t <= 3,600 s, and reported with the run's truth.
"""

from __future__ import annotations

from sumo_bridge._libsumo import libsumo
from sumo_bridge.types import RunConfig, TickRecord

HEAVY_TYPES = {"bus": 2, "truck": 1}  # vehicle type id -> class code (0 = other)


class Measure:
    """The measurement of one run, tick by tick, and its insertion-backlog statistics."""

    def __init__(self, cfg: RunConfig):
        self.mode = cfg.measure_mode
        self.tls_id = cfg.tls_id
        self.edge_dir = [(e, d) for d, edges in enumerate(cfg.directions) for e in edges]
        self.kind: dict[str, int] = {}  # vehicle id -> class code
        self.pending_sum = 0
        self.pending_max = 0
        self.edges = [e for e, _ in self.edge_dir]
        self.idle_1s = self.co2_1s = self.idle_1s_3600 = self.co2_1s_3600 = 0.0
        self.seconds = 0

    def second(self, t: float) -> None:
        """One per-second sample of idle (sum of waiting times, s) and CO2 (mg/s) over every
        incoming edge of both directions (SUMO's per-edge sums, as the "edge" mode)."""
        edge = libsumo.edge
        idle = co2 = 0.0
        for e in self.edges:
            idle += edge.getWaitingTime(e)
            co2 += edge.getCO2Emission(e)
        self.idle_1s += idle
        self.co2_1s += co2
        self.seconds += 1
        if t <= 3600.0:
            self.idle_1s_3600 += idle
            self.co2_1s_3600 += co2

    def per_second_truth(self) -> dict[str, float]:
        """The per-second sums (``second``) as truth keys."""
        return {
            "idle_1s": self.idle_1s,
            "co2_1s": self.co2_1s,
            "idle_1s_3600": self.idle_1s_3600,
            "co2_1s_3600": self.co2_1s_3600,
            "seconds_sampled": float(self.seconds),
        }

    def __call__(self, t: float, tick: int, weather: bool) -> TickRecord:
        veh, edge = libsumo.vehicle, libsumo.edge
        by_edge, kind_of = self.mode == "edge", self.kind
        where: dict[str, int] = {}  # "ordered": vehicle -> direction, summed below
        count, heavy, bus = [0, 0], [0, 0], [0, 0]
        idle, co2 = [0.0, 0.0], [0.0, 0.0]
        for e, d in self.edge_dir:
            ids = edge.getLastStepVehicleIDs(e)
            if not ids:
                continue
            count[d] += len(ids)  # integer counts do not depend on the summation order
            for v in ids:
                k = kind_of.get(v)
                if k is None:
                    k = kind_of[v] = HEAVY_TYPES.get(veh.getTypeID(v), 0)
                if k:
                    heavy[d] += 1
                    if k == 2:
                        bus[d] += 1
            if by_edge:
                idle[d] += edge.getWaitingTime(e)
                co2[d] += edge.getCO2Emission(e)
            else:
                for v in ids:
                    where[v] = d
        if where:
            get_wait, get_co2 = veh.getWaitingTime, veh.getCO2Emission
            for v in veh.getIDList():
                d = where.get(v)
                if d is not None:
                    idle[d] += get_wait(v)
                    co2[d] += get_co2(v)
        pending = len(libsumo.simulation.getPendingVehicles())
        self.pending_sum += pending
        self.pending_max = max(self.pending_max, pending)
        return TickRecord(
            time=t,
            tick=tick,
            count=(count[0], count[1]),
            heavy=(heavy[0], heavy[1]),
            bus=(bus[0], bus[1]),
            idle=(idle[0], idle[1]),
            co2=(co2[0], co2[1]),
            phase_shown=libsumo.trafficlight.getPhase(self.tls_id),
            weather=weather,
            pending=pending,
        )
