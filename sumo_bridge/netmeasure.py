"""The per-tick measurement of a network run (RESCO.md 4), from the calling process's libsumo.

Per controlled light and each lane of its plan: the vehicles on the lane (its vehicle ids) whose
next traffic light is at most D ahead (vehicle.getNextTLS; a vehicle farther than D from the
lane's end cannot qualify, so its next light is not asked for), counted, halting (< 0.1 m/s), bus
and heavy by vehicle class, speeds summed, and RESCO's wait bookkeeping per light (`WaitBook`):
queue, approach and total wait. Per lane also SUMO's own waiting time and CO2 over the whole lane,
the paper's idle and CO2. Outbound lanes read the queue of the light that owns them; an outbound
lane no controlled light observes is measured by a light-less observer with the same rule.

A vehicle is read once per tick however many lights observe its lane. The lane-level reads are
one subscription result per tick (lane.subscribe: vehicle ids, waiting time, CO2), the
per-vehicle reads calls for the candidates only: of the ways measured on ingolstadt21 and
cologne8 (per-lane and per-vehicle calls; vehicle subscriptions; context subscriptions around
each junction), the cheapest per tick, with per-lane calls within noise.
"""

from __future__ import annotations

import itertools
import struct

from sumo_bridge._libsumo import libsumo
from sumo_bridge.types import NET_CELL, NET_HEAD, RunConfig, net_record_dtype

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


class NetMeasure:
    """The measurement of one network run, tick by tick (records as bytes, `dtype`)."""

    def __init__(self, cfg: RunConfig):
        plans = cfg.plans
        self.D = float(cfg.detection_m)
        self.lanes = [tuple(p.lanes) for p in plans]
        L = len(plans)
        N = max(len(x) for x in self.lanes)
        K = max(max(len(p.out_lanes) for p in plans), 1)
        self.shape = (L, N, K)
        self.dtype = net_record_dtype(L, N, K)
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
        self.pending_sum = 0
        self.pending_max = 0
        self.cum_idle = [0.0] * L
        self.cum_co2 = [0.0] * L
        # the record is packed in place: padding cells and out lanes stay zero
        self._buf = bytearray(self.dtype.itemsize)
        self._phase = struct.Struct(f"<{L}i")
        cells = NET_HEAD.size + self._phase.size
        self._offsets = [
            [cells + (l * N + n) * NET_CELL.size for n in range(len(ls))]
            for l, ls in enumerate(self.lanes)
        ]
        self._out = struct.Struct(f"<{L * K}i")
        self._out_at = cells + L * N * NET_CELL.size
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
        pack, buf = NET_CELL.pack_into, self._buf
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
        buf = self._buf
        if self._out_src:
            out = [0] * (self._out.size // 4)
            for at, src in self._out_src:
                out[at] = queues[src]
            self._out.pack_into(buf, self._out_at, *out)
        pending = len(libsumo.simulation.getPendingVehicles())
        self.pending_sum += pending
        self.pending_max = max(self.pending_max, pending)
        NET_HEAD.pack_into(buf, 0, t, tick, weather, pending)
        self._phase.pack_into(buf, NET_HEAD.size, *phase)
        return bytes(buf)
