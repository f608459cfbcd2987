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

import struct

import numpy as np

from sumo_bridge._libsumo import libsumo
from sumo_bridge.types import NET_HEAD, NET_LANE_FLOAT, NET_LANE_INT, RunConfig, net_record_dtype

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
        # flat positions of the real (light, lane) cells in the padded (L, N) grid
        self.flat = np.array([l * N + n for l, ls in enumerate(self.lanes) for n in range(len(ls))])
        self.flat_out = np.array([l * K + k for l, row in enumerate(self.out_from)
                                  for k in range(len(row))], np.int64)  # fmt: skip
        self.kind: dict[str, int] = {}  # vehicle id -> 0 other, 1 heavy, 2 bus
        # vehicles removed since the last step (an accident's victim): the subscription results
        # are the step's, so they still list them until the next step
        self.gone: set[str] = set()
        self.length: dict[str, float] = {}
        self.pending_sum = 0
        self.pending_max = 0
        self.cum_idle = np.zeros(L)
        self.cum_co2 = np.zeros(L)
        self._light_of_cell = np.repeat(np.arange(L), [len(ls) for ls in self.lanes])
        # the record's lane blocks, (fields, L * N): padding cells stay zero
        self._ints = np.zeros((len(NET_LANE_INT), L * N), "<i4")
        self._floats = np.zeros((len(NET_LANE_FLOAT), L * N), "<f8")
        self._out = np.zeros(L * K, "<i4")
        self._phase = struct.Struct(f"<{L}i")

    def bind(self) -> None:
        """After libsumo.start: lane lengths, and the lanes' subscriptions."""
        lane = libsumo.lane
        for ln in self.all_lanes:
            self.length[ln] = lane.getLength(ln)
            lane.subscribe(ln, _LANE_VARS)

    def _observe(self, book: WaitBook, lanes, res, gone, seen, rows) -> None:
        """One observer's lanes: a row (count, halting, queue, approach, bus, heavy, wait,
        speed, co2, idle) per lane appended to `rows`; its wait book updated. `res`: the lanes'
        subscription results, `gone`: vehicles to skip."""
        veh, D, kind = libsumo.vehicle, self.D, self.kind
        get_pos, next_tls, get_speed, get_wait = _VEHICLE_READS
        detected: set[str] = set()
        wait_of = book.wait
        for ln in lanes:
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
            rows.append((c, h, q, a, b, hv, w, s, r[_CO2], r[_WAIT]))
        book.end(detected)

    def __call__(self, t: float, tick: int, weather: bool, phase: list[int]) -> bytes:
        res = libsumo.lane.getAllSubscriptionResults()
        gone = set(self.gone)
        self.gone.clear()  # shared with the accident that fills it
        seen: dict[str, tuple | None] = {}
        rows: list[tuple] = []
        for book, lanes in zip(self.books, self.lanes, strict=True):
            self._observe(book, lanes, res, gone, seen, rows)
        direct: list[tuple] = []
        if self.direct_lanes:
            self._observe(self.direct, self.direct_lanes, res, gone, seen, direct)
        cells = np.array(rows, np.float64).T  # (10, cells): the _observe rows
        ints, floats, flat = self._ints, self._floats, self.flat
        ints[:, flat] = cells[:6]
        floats[:, flat] = cells[6:]  # wait, speed, co2, idle
        self.cum_co2 += np.bincount(self._light_of_cell, cells[8], len(self.lanes))
        self.cum_idle += np.bincount(self._light_of_cell, cells[9], len(self.lanes))
        out = self._out
        if len(self.flat_out):
            N = self.shape[1]
            out[self.flat_out] = [
                direct[n][2] if own < 0 else ints[2, own * N + n]
                for row in self.out_from
                for own, n in row
            ]
        pending = len(libsumo.simulation.getPendingVehicles())
        self.pending_sum += pending
        self.pending_max = max(self.pending_max, pending)
        head = NET_HEAD.pack(t, tick, weather, pending) + self._phase.pack(*phase)
        return b"".join((head, ints.tobytes(), floats.tobytes(), out.tobytes()))
