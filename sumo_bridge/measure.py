"""The per-tick measurement of one simulation, from the calling process's libsumo: the
scenario's strategy (`make_measure`), each packing the one record layout (sumo_bridge.types).

`DirectionMeasure`, the paper junction's (SPEC 4): counts and sums over each direction's incoming
edges, one light with the directions as its two lanes. "edge" mode (the default) takes SUMO's own
per-edge sums (edge.getWaitingTime / getCO2Emission), "ordered" sums the per-vehicle values in
vehicle.getIDList order (the published runner's order). A vehicle's class is its type id, looked
up once per vehicle. With ``RunConfig.per_second`` the idle and CO2 sums are also sampled after
every 1 s step (the paper's "metrics at 1 s intervals"; SPEC 8), summed over the whole run and
over t <= 3,600 s, and reported with the run's truth.

`LaneMeasure`, a network's (RESCO.md 4): per controlled light and each lane of its plan, the
vehicles on the lane (its vehicle ids) whose next traffic light is at most D ahead
(vehicle.getNextTLS; a vehicle farther than D from the lane's end cannot qualify, so its next
light is not asked for), counted, halting (< 0.1 m/s), bus and heavy by vehicle class, speeds
summed, and RESCO's wait bookkeeping per light (`WaitBook`): queue, approach and total wait. Per
lane also SUMO's own waiting time and CO2 over the whole lane, the paper's idle and CO2. Outbound
lanes read the queue of the light that owns them; an outbound lane no controlled light observes
is measured by a light-less observer with the same rule. A vehicle is read once per tick however
many lights observe its lane. The lane-level reads are one subscription result per tick
(lane.subscribe: vehicle ids, waiting time, CO2), the per-vehicle reads calls for the candidates
only: of the ways measured on ingolstadt21 and cologne8 (per-lane and per-vehicle calls; vehicle
subscriptions; context subscriptions around each junction), the cheapest per tick, with per-lane
calls within noise.

`SumoRLMeasure`, sumo-rl conventions' (sumo_bridge.env.sumorl): what sumo-rl 1.4.5's
TrafficSignal reads, into its own record (sumo_bridge.layouts.SumoRLBatch).

Each also reads its run's truth at the end (`summary`): SPEC 4's trip-level truth, a network's
with RESCO's metrics (sumo_bridge.delay) and its lights' sums.
"""

from __future__ import annotations

import functools
import itertools
import os
import struct

from sumo_bridge._libsumo import libsumo
from sumo_bridge.delay import read_schedule, resco_metrics
from sumo_bridge.truth import read_net_truth, read_truth
from sumo_bridge.types import CELL, RecordBuffer, RunConfig

HEAVY_TYPES = {"bus": 2, "truck": 1}  # the junction's vehicle type id -> class code (0 = other)
HALTING_SPEED = 0.1  # m/s, SUMO's halting threshold
BUS_CLASSES = frozenset({"bus"})
HEAVY_CLASSES = frozenset({"bus", "coach", "truck", "trailer"})
_C = libsumo.constants
_IDS, _WAIT, _CO2 = _C.LAST_STEP_VEHICLE_ID_LIST, _C.VAR_WAITING_TIME, _C.VAR_CO2EMISSION
_LANE_VARS = (_IDS, _WAIT, _CO2)
_MISSING = object()
# the extension's own functions: libsumo's Python wrappers only forward to them (a frame per call)
_RAW = getattr(getattr(libsumo, "libsumo", None), "_libsumo", None)
_VEHICLE_READS = tuple(
    getattr(_RAW, f"vehicle_{name}", getattr(libsumo.vehicle, name))
    for name in ("getLanePosition", "getNextTLS", "getSpeed", "getWaitingTime")
)


def make_measure(cfg: RunConfig) -> DirectionMeasure | LaneMeasure | SumoRLMeasure:
    """The run's measurement: sumo-rl's (light policy "sumo-rl"), a network's (`cfg.plans`) or
    the paper junction's."""
    if cfg.light_policy == "sumo-rl":
        return SumoRLMeasure(cfg)
    return LaneMeasure(cfg) if cfg.plans else DirectionMeasure(cfg)


class _Backlog:
    """The insertion backlog sampled at the decision ticks (both measurements)."""

    pending_sum = 0
    pending_max = 0

    def _pending(self) -> int:
        pending = len(libsumo.simulation.getPendingVehicles())
        self.pending_sum += pending
        self.pending_max = max(self.pending_max, pending)
        return pending

    def _backlog(self, ticks: int) -> dict[str, float]:
        return {
            "pending_max": float(self.pending_max),
            "pending_mean": self.pending_sum / max(ticks, 1),
        }


class DirectionMeasure(_Backlog):
    """The paper junction's measurement, tick by tick (SPEC 4): one light, the directions (NS,
    EW) as its lanes."""

    def __init__(self, cfg: RunConfig):
        self.mode = cfg.measure_mode
        self.per_second = cfg.per_second
        self.edge_dir = [(e, d) for d, edges in enumerate(cfg.directions) for e in edges]
        self.kind: dict[str, int] = {}  # vehicle id -> class code
        self.edges = [e for e, _ in self.edge_dir]
        self.idle_1s = self.co2_1s = self.idle_1s_3600 = self.co2_1s_3600 = 0.0
        self.seconds = 0
        self.record = RecordBuffer(1, len(cfg.directions), 1)
        self._cells = [self.record.offset(0, d) for d in range(len(cfg.directions))]

    def bind(self) -> None:
        """Nothing to bind: the edges are read by name."""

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

    def __call__(self, t: float, tick: int, weather: bool, phase: list[int]) -> bytes:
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
        pending = self._pending()
        rec, pack = self.record, CELL.pack_into
        for d, at in enumerate(self._cells):  # halting, queue, approach, wait, speed: 0
            pack(rec.buf, at, count[d], 0, 0, 0, bus[d], heavy[d], 0.0, 0.0, co2[d], idle[d])
        return rec.pack(t, tick, weather, pending, phase)

    def summary(
        self, outdir: str | None, cfg: RunConfig, ticks: int, end: float, switches: list[int]
    ) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        """(SPEC 4's truth, with the backlog and the per-second sums; no per-light sums)."""
        truth: dict[str, float] = {}
        if cfg.trip_outputs and outdir is not None:
            truth = read_truth(outdir)
            truth.update(self._backlog(ticks))
            if self.per_second:
                truth.update(
                    idle_1s=self.idle_1s,
                    co2_1s=self.co2_1s,
                    idle_1s_3600=self.idle_1s_3600,
                    co2_1s_3600=self.co2_1s_3600,
                    seconds_sampled=float(self.seconds),
                )
        return truth, {}


class WaitBook:
    """RESCO's wait bookkeeping of one observer (RESCO.md 4.3, the paper code): W (vehicle ->
    RESCO wait) and P (the vehicles detected at the previous observation)."""

    def __init__(self, delta: float):
        self.delta = delta
        self.W: dict[str, float] = {}
        self.P: set[str] | None = None

    def wait(self, v: str, sumo_wait: float) -> float:
        """Vehicle v detected now with SUMO's waiting time `sumo_wait`: its RESCO wait."""
        W = self.W
        if v in W:
            W[v] += self.delta
            return W[v]
        if sumo_wait > 0:
            W[v] = sumo_wait
            return sumo_wait
        return 0.0

    def end(self, detected: set[str]) -> None:
        """After an observation: the newly detected vehicles leave W (not at the first)."""
        if self.P is not None:
            for v in detected - self.P:
                self.W.pop(v, None)
        self.P = detected


class LaneMeasure(_Backlog):
    """A network's measurement, tick by tick (RESCO.md 4): per controlled light and lane."""

    def __init__(self, cfg: RunConfig):
        plans = cfg.plans
        self.D = float(cfg.detection_m)
        self.lanes = [tuple(p.lanes) for p in plans]
        L = len(plans)
        N = max(len(x) for x in self.lanes)
        K = max(max(len(p.out_lanes) for p in plans), 1)
        self.shape = (L, N, K)
        self.record = RecordBuffer(L, N, K)
        self.books = [WaitBook(cfg.decision_interval) for _ in plans]
        self.direct = WaitBook(cfg.decision_interval)  # outbound lanes no light observes
        # where each light's outbound queue comes from: (light, lane) of its owner, or direct
        index = {tls: i for i, tls in enumerate(p.tls_id for p in plans)}
        self.out_from: list[list[tuple[int, int]]] = []
        direct: dict[str, int] = {}
        for p in plans:
            row = []
            for lane, owner in zip(p.out_lanes, p.out_owner, strict=True):
                candidates = [index[owner]] if owner in index else []
                candidates += [i for i, ls in enumerate(self.lanes) if lane in ls]
                own = next((i for i in candidates if lane in self.lanes[i]), None)
                if own is None:
                    row.append((-1, direct.setdefault(lane, len(direct))))
                else:
                    row.append((own, self.lanes[own].index(lane)))
            self.out_from.append(row)
        self.direct_lanes = tuple(direct)
        self.all_lanes = tuple(dict.fromkeys([ln for ls in self.lanes for ln in ls]
                                             + list(self.direct_lanes)))  # fmt: skip
        self.kind: dict[str, int] = {}  # vehicle id -> 0 other, 1 heavy, 2 bus
        # vehicles removed since the last step (an accident's victim): the subscription results
        # are the step's, so they still list them until the next step
        self.gone: set[str] = set()
        self.length: dict[str, float] = {}
        self.cum_idle = [0.0] * L
        self.cum_co2 = [0.0] * L
        rec = self.record  # packed in place: padding cells and out lanes stay zero
        self._offsets = [
            [rec.offset(l, n) for n in range(len(ls))] for l, ls in enumerate(self.lanes)
        ]
        # each light's outbound queues: index into (every light's lanes' queues, then direct's)
        start = list(itertools.accumulate((len(ls) for ls in self.lanes), initial=0))
        n_cells = start[-1]
        self._out_src = [
            (l * K + k, n_cells + n if own < 0 else start[own] + n)
            for l, row in enumerate(self.out_from)
            for k, (own, n) in enumerate(row)
        ]

    def bind(self) -> None:
        """After libsumo.start: lane lengths, and the lanes' subscriptions."""
        lane = libsumo.lane
        for ln in self.all_lanes:
            self.length[ln] = lane.getLength(ln)
            lane.subscribe(ln, _LANE_VARS)

    def _observe(self, book: WaitBook, lanes, light, res, gone, seen, queues) -> None:
        """One observer's lanes: light `light`'s lanes are packed in the record as cells (count,
        halting, queue, approach, bus, heavy, wait, speed, co2, idle) and added to its idle and
        CO2 (-1: the direct observer, not recorded); each lane's queue is appended to `queues`;
        the wait book is updated. `res`: the lanes' subscription results, `gone`: vehicles to
        skip."""
        veh, D, kind = libsumo.vehicle, self.D, self.kind
        get_pos, next_tls, get_speed, get_wait = _VEHICLE_READS
        detected: set[str] = set()
        wait_of = book.wait
        pack, buf = CELL.pack_into, self.record.buf
        offsets = self._offsets[light] if light >= 0 else ()
        co2_sum = idle_sum = 0.0
        for n, ln in enumerate(lanes):
            c = h = q = a = b = hv = 0
            w = s = 0.0
            r = res[ln]
            ids = r[_IDS]
            if ids:
                length = self.length[ln]
                for v in ids:
                    x = seen.get(v, _MISSING)
                    if x is _MISSING:
                        x = None
                        if v not in gone and length - get_pos(v) <= D:
                            nt = next_tls(v)
                            if nt and nt[0][2] <= D:
                                k = kind.get(v)
                                if k is None:
                                    vc = veh.getVehicleClass(v)
                                    k = kind[v] = (
                                        2 if vc in BUS_CLASSES else int(vc in HEAVY_CLASSES)
                                    )
                                x = (get_speed(v), get_wait(v), k)
                        seen[v] = x
                    if x is None:
                        continue
                    speed, sumo_wait, k = x
                    detected.add(v)
                    c += 1
                    s += speed
                    if speed < HALTING_SPEED:
                        h += 1
                    wv = wait_of(v, sumo_wait)
                    if wv > 0:
                        q += 1
                        w += wv
                    else:
                        a += 1
                    if k:
                        hv += 1
                        if k == 2:
                            b += 1
            queues.append(q)
            if offsets:
                co2, idle = r[_CO2], r[_WAIT]
                pack(buf, offsets[n], c, h, q, a, b, hv, w, s, co2, idle)
                co2_sum += co2
                idle_sum += idle
        book.end(detected)
        if light >= 0:
            self.cum_co2[light] += co2_sum
            self.cum_idle[light] += idle_sum

    def __call__(self, t: float, tick: int, weather: bool, phase: list[int]) -> bytes:
        res = libsumo.lane.getAllSubscriptionResults()
        gone = set(self.gone)
        self.gone.clear()  # shared with the accident that fills it
        seen: dict[str, tuple | None] = {}
        queues: list[int] = []  # every light's lanes in order, then the direct observer's
        for light, (book, lanes) in enumerate(zip(self.books, self.lanes, strict=True)):
            self._observe(book, lanes, light, res, gone, seen, queues)
        if self.direct_lanes:
            self._observe(self.direct, self.direct_lanes, -1, res, gone, seen, queues)
        rec = self.record
        if self._out_src:
            out = [0] * (rec.out.size // 4)
            for at, src in self._out_src:
                out[at] = queues[src]
            rec.out.pack_into(rec.buf, rec.out_at, *out)
        return rec.pack(t, tick, weather, self._pending(), phase)

    def summary(
        self, outdir: str | None, cfg: RunConfig, ticks: int, end: float, switches: list[int]
    ) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        """(the truth with the backlog and RESCO's metrics, and the lights' switches, idle and
        CO2 summed over the decision ticks; the truth adds their sums over the lights)."""
        truth: dict[str, float] = {}
        lights = {
            tls: {
                "switches": float(switches[i]),
                "cum_idle": float(self.cum_idle[i]),
                "cum_co2": float(self.cum_co2[i]),
            }
            for i, tls in enumerate(p.tls_id for p in cfg.plans)
        }
        if cfg.trip_outputs and outdir is not None:
            truth, trips = read_net_truth(outdir)
            truth.update(self._backlog(ticks))
            stamps = tuple((p, os.stat(p).st_mtime) for p in cfg.route_files)
            truth.update(resco_metrics(trips, _schedule(stamps), cfg.begin, end))
        for key in ("switches", "cum_idle", "cum_co2"):
            truth[key] = float(sum(light[key] for light in lights.values()))
        return truth, lights


@functools.lru_cache(maxsize=4)
def _schedule(stamps: tuple[tuple[str, float], ...]) -> dict[str, tuple[str, float]]:
    return read_schedule([path for path, _ in stamps])


_SUMO_RL_CELL = struct.Struct("<2i4d")  # layouts.SUMO_RL_LANE
_SUMO_RL_HEAD = struct.Struct("<di")


def _raw(domain: str, name: str):
    """libsumo's extension function `<domain>_<name>` (its Python wrapper forwards to it)."""
    return getattr(_RAW, f"{domain}_{name}", getattr(getattr(libsumo, domain), name))


class SumoRLMeasure:
    """sumo-rl 1.4.5's measures of each light at each decision (sumo_bridge.layouts.SumoRLBatch),
    read with libsumo's extension getters per lane (vehicle number, halting number, mean length;
    the vehicle ids only when a reward needs them), measured cheaper than lane subscriptions
    (docs/env.md: `python -m benchmarks.env_equality --reads`). Per vehicle only what a plan asks
    for: sumo-rl's accumulated waiting time bookkeeping (its TrafficSignal's
    get_accumulated_waiting_time_per_lane, one dict over all lights, updated at every decision
    from the first, as sumo-rl's info does), and speed / allowed speed."""

    def __init__(self, cfg: RunConfig):
        from sumo_bridge.layouts import sumo_rl_dtype

        self.plans = cfg.plans
        L = len(self.plans)
        self.N = max(len(p.lanes) for p in self.plans)
        self.buf = bytearray(sumo_rl_dtype(L, self.N).itemsize)
        self._lights_at = _SUMO_RL_HEAD.size
        self._cells_at = self._lights_at + 3 * 4 * L
        self._light_ints = struct.Struct(f"<{3 * L}i")
        self.vehicles: dict[str, dict[str, float]] = {}  # sumo-rl's env.vehicles
        self.length: dict[str, float] = {}
        self.lights = None  # the SumoRLLights driving the run (it sets this)
        lane_reads = ("VehicleNumber", "HaltingNumber", "Length", "VehicleIDs")
        self._lane_reads = tuple(_raw("lane", f"getLastStep{x}") for x in lane_reads)
        vehicle_reads = ("LaneID", "AccumulatedWaitingTime", "Speed", "AllowedSpeed")
        self._vehicle_reads = tuple(_raw("vehicle", f"get{x}") for x in vehicle_reads)

    def bind(self) -> None:
        every = dict.fromkeys(ln for p in self.plans for ln in (*p.lanes, *p.out_lanes))
        for ln in every:
            self.length[ln] = libsumo.lane.getLength(ln)

    def __call__(self, t: float, tick: int, weather: bool, phase: list[int]) -> bytes:
        number, halting, mean_length, ids_of = self._lane_reads
        get_lane, get_acc, get_speed, get_allowed = self._vehicle_reads
        books = self.vehicles
        buf, pack, cells = self.buf, _SUMO_RL_CELL.pack_into, self._cells_at
        out = []
        for light, p in enumerate(self.plans):
            at = cells + light * self.N * _SUMO_RL_CELL.size
            for n, ln in enumerate(p.lanes):
                wait = ratio = 0.0
                ids = ids_of(ln) if p.wait or p.speed else ()
                if p.wait and (tick > 1 or p.wait_from_reset):  # sumo-rl's bookkeeping, literally
                    for v in ids:
                        v_lane, acc = get_lane(v), get_acc(v)
                        book = books.get(v)
                        if book is None:
                            books[v] = {v_lane: acc}
                        else:
                            book[v_lane] = acc - sum([book[x] for x in book if x != v_lane])
                        wait += books[v][v_lane]
                if p.speed:
                    for v in ids:
                        ratio += get_speed(v) / get_allowed(v)
                pack(buf, at + n * _SUMO_RL_CELL.size, number(ln), halting(ln), mean_length(ln),
                     self.length[ln], wait, ratio)  # fmt: skip
            out.append(sum(number(ln) for ln in p.out_lanes))
        lights = self.lights
        assert lights is not None
        _SUMO_RL_HEAD.pack_into(buf, 0, t, tick)
        self._light_ints.pack_into(buf, self._lights_at, *lights.green, *lights.since, *out)
        return bytes(buf)

    def summary(
        self, outdir: str | None, cfg: RunConfig, ticks: int, end: float, switches: list[int]
    ) -> tuple[dict[str, float], dict[str, dict[str, float]]]:
        """(no truth: sumo-rl runs write no outputs; per light its switches)."""
        lights = {p.tls_id: {"switches": float(switches[i])} for i, p in enumerate(cfg.plans)}
        return {"switches": float(sum(switches))}, lights
