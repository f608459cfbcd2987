"""What a pool's batch looks like for a scenario: one `TickBatch` layout of L lights, N lanes and
K outbound lanes per light (the paper junction: one light, its two directions as lanes); how a
worker's record fills a row, how the driver's codes are checked and coded for the wire (one int32
per light: a SUMO phase for the junction, a green for a network), and how a run's records decode
(in one `np.frombuffer`). Runs under sumo-rl's conventions (sumo_bridge.env.sumorl) have their
own plans and batch, `SumoRLPlan` and `SumoRLLayout` / `SumoRLBatch`.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from sumo_bridge import wire
from sumo_bridge.types import LEAVE_LIGHT, TickBatch, batch_views, record_dtype


class Layout:
    """(B, L) codes, -1 = leave the light, light l's codes below `limits[l]`; records of
    `record_dtype`, kept in a (B,) record array that the batch's fields view, so a row's record
    is one copy."""

    fields = TickBatch._fields

    def __init__(self, limits: Sequence[int], lanes: int, out_lanes: int, what: str):
        self.limits = np.asarray(limits, np.int64)  # (L,)
        self.shape = (len(limits), lanes, out_lanes)
        self.dtype = record_dtype(*self.shape)
        self.what = what  # what a code is, for the error messages
        self._rows = np.zeros((0, self.dtype.itemsize), np.uint8)

    @classmethod
    def junction(cls, num_phases: int, directions: int) -> Layout:
        """The paper junction: one light with SUMO's phase codes, a lane per direction."""
        return cls([num_phases], directions, 1, "a phase index")

    @classmethod
    def network(cls, plans: Sequence) -> Layout:
        """A network: a green (action index) per light of its plans."""
        lanes = max(len(p.lanes) for p in plans)
        out_lanes = max(max(len(p.out_lanes) for p in plans), 1)
        return cls([len(p.greens) for p in plans], lanes, out_lanes, "a green")

    def empty(self, b: int) -> TickBatch:
        records = np.zeros(b, self.dtype)
        records["phase"] = -1
        self._rows = records.view(np.uint8).reshape(b, self.dtype.itemsize)
        return batch_views(records, np.zeros(b, bool), np.zeros(b, bool))

    def write(self, batch: TickBatch, row: int, payload: bytes) -> None:
        self._rows[row] = np.frombuffer(payload, np.uint8)  # the batch's fields view these bytes

    def codes(self, actions: np.ndarray, b: int, ready: Sequence[int]) -> list:
        """Each row's code for the wire (int32 bytes, one per light); the rows in `ready` are
        checked. A row of END_RUN codes (sumo_bridge.wire) ends its run."""
        lights = self.shape[0]
        if actions.shape != (b, lights) or actions.dtype.kind not in "iu":
            raise ValueError(
                f"actions: expected ({b}, {lights}) integers (a code per light, -1 = keep), "
                f"got {actions.dtype} {actions.shape}"
            )
        codes: list = [None] * b
        if not ready:
            return codes
        sub = actions[ready]
        ending = (sub == wire.END_RUN).all(axis=1, keepdims=True)  # rows that end their run
        bad = ((sub < LEAVE_LIGHT) & ~ending) | (sub >= self.limits)
        if bad.any():  # validate every row before any worker moves
            r, k = np.argwhere(bad)[0]
            raise ValueError(
                f"actions[{ready[r]}, {k}]: expected -1 or {self.what} below {self.limits[k]}, "
                f"got {sub[r, k]}"
            )
        wire_rows = sub.astype("<i4")
        for r, i in enumerate(ready):
            codes[i] = wire_rows[r].tobytes()
        return codes

    def decode(self, records: list[bytes], sent: list, batch: TickBatch) -> dict[str, np.ndarray]:
        """Batch fields with a leading T (`valid` all true, `done` all false) and "phase_set"
        (T, L), the codes sent after each record (-1 where none was sent yet)."""
        rec = wire.unpack_records(records, self.dtype)
        n = rec.shape[0]
        views = batch_views(rec, np.zeros(n, bool), np.ones(n, bool))
        out = {f: np.array(getattr(views, f), dtype=getattr(batch, f).dtype) for f in self.fields}
        codes = np.full((n, self.shape[0]), LEAVE_LIGHT, np.int32)
        m = min(n, len(sent))
        if m:
            codes[:m] = np.frombuffer(b"".join(sent[:m]), "<i4").reshape(m, -1)
        return {**out, "phase_set": codes}


# -- sumo-rl conventions (sumo_bridge.env.sumorl) ------------------------------------------------


@dataclass(frozen=True)
class SumoRLPlan:
    """One light driven as sumo-rl 1.4.5's TrafficSignal drives it (sumo_bridge.lights.SumoRLLights
    and measure.SumoRLMeasure in the worker): its greens (the program's phases without 'y' that are
    not all red), one yellow per ordered pair of greens, its lanes as getControlledLanes lists them
    (duplicates dropped), its outbound lanes; its min green (s) and what the rewards need
    measured (`wait`: sumo-rl's accumulated waiting times; `speed`: speed / allowed speed)."""

    tls_id: str
    greens: tuple[str, ...]  # (P,)
    yellow_states: tuple[str, ...]  # (P (P - 1),) pairs (i, j), i != j, in sumo-rl's order
    lanes: tuple[str, ...]  # (N,)
    out_lanes: tuple[str, ...]  # (K,)
    min_green: int = 5
    wait: bool = True
    speed: bool = False
    wait_from_reset: bool = True  # the bookkeeping starts at the reset's tick (sumo-rl's info)
    fixed: bool = False  # sumo-rl's fixed_ts: the program runs, nothing is installed or set


def sumo_rl_greens(states: Sequence[str]) -> list[str]:
    """sumo-rl's greens of a program: the states without 'y' that are not all 'r'/'s' (kept in
    program order, duplicates included)."""
    return [s for s in states if "y" not in s and s.count("r") + s.count("s") != len(s)]


def sumo_rl_yellows(greens: Sequence[str]) -> list[str]:
    """sumo-rl's yellow for each ordered pair (i, j), i != j: green i with each link green in i
    and red ('r' or 's') in j turned 'y' (made even when no link changes)."""
    out = []
    for i, a in enumerate(greens):
        for j, b in enumerate(greens):
            if i != j:
                out.append("".join("y" if x in "Gg" and z in "rs" else x
                                   for x, z in zip(a, b, strict=True)))  # fmt: skip
    return out


def yellow_index(i: int, j: int, p: int) -> int:
    """Index in `yellow_states` of the yellow from green i to green j (i != j) of P greens."""
    return i * (p - 1) + (j if j < i else j - 1)


class SumoRLBatch(NamedTuple):
    """One tick of B simulations under sumo-rl's conventions (shapes as TickBatch's, padded with
    zeros past each light's lanes). Per light: `green` sumo-rl's green_phase, `since` its
    time_since_last_phase_change (s), `out_vehicles` the vehicles on its outbound lanes. Per lane:
    lane.getLastStepVehicleNumber, getLastStepHaltingNumber, getLastStepLength (mean vehicle
    length, m), getLength (m); `acc_wait` sumo-rl's per-lane accumulated waiting time (its
    bookkeeping over lane changes), `speed_ratio` the sum of speed / allowed speed (only measured
    when the plan asks; else 0)."""

    time: np.ndarray  # (B,) float64, s
    done: np.ndarray  # (B,) bool
    valid: np.ndarray  # (B,) bool
    tick: np.ndarray  # (B,) int32
    green: np.ndarray  # (B, L) int32
    since: np.ndarray  # (B, L) int32
    out_vehicles: np.ndarray  # (B, L) int32
    vehicles: np.ndarray  # (B, L, N) int32
    halting: np.ndarray  # (B, L, N) int32
    vehicle_length: np.ndarray  # (B, L, N) float64
    lane_length: np.ndarray  # (B, L, N) float64
    acc_wait: np.ndarray  # (B, L, N) float64
    speed_ratio: np.ndarray  # (B, L, N) float64


SUMO_RL_LANE = (("vehicles", "<i4"), ("halting", "<i4"), ("vehicle_length", "<f8"),
                ("lane_length", "<f8"), ("acc_wait", "<f8"), ("speed_ratio", "<f8"))  # fmt: skip


def sumo_rl_dtype(lights: int, lanes: int) -> np.dtype:
    """A sumo-rl tick's packed record (sumo_bridge.measure.SumoRLMeasure packs it)."""
    return np.dtype([
        ("time", "<f8"), ("tick", "<i4"),
        ("green", "<i4", (lights,)), ("since", "<i4", (lights,)),
        ("out_vehicles", "<i4", (lights,)),
        ("lanes", np.dtype(list(SUMO_RL_LANE)), (lights, lanes)),
    ])  # fmt: skip


class SumoRLLayout(Layout):
    """The batch of sumo-rl plans (SumoRLBatch): a green per light, as a network's."""

    fields = SumoRLBatch._fields

    def __init__(self, plans: Sequence[SumoRLPlan]):
        super().__init__([len(p.greens) for p in plans], max(len(p.lanes) for p in plans), 1,
                         "a green")  # fmt: skip
        self.dtype = sumo_rl_dtype(len(plans), self.shape[1])

    def _views(self, records: np.ndarray, done: np.ndarray, valid: np.ndarray) -> SumoRLBatch:
        lanes = records["lanes"]
        return SumoRLBatch(
            time=records["time"], done=done, valid=valid, tick=records["tick"],
            green=records["green"], since=records["since"], out_vehicles=records["out_vehicles"],
            **{f: lanes[f] for f, _ in SUMO_RL_LANE},
        )  # fmt: skip

    def empty(self, b: int) -> SumoRLBatch:  # type: ignore[override]
        records = np.zeros(b, self.dtype)
        self._rows = records.view(np.uint8).reshape(b, self.dtype.itemsize)
        return self._views(records, np.zeros(b, bool), np.zeros(b, bool))

    def decode(self, records: list[bytes], sent: list, batch) -> dict[str, np.ndarray]:
        rec = wire.unpack_records(records, self.dtype)
        n = rec.shape[0]
        views = self._views(rec, np.zeros(n, bool), np.ones(n, bool))
        out = {f: np.array(getattr(views, f)) for f in self.fields}
        codes = np.full((n, self.shape[0]), LEAVE_LIGHT, np.int32)
        m = min(n, len(sent))
        if m:
            codes[:m] = np.frombuffer(b"".join(sent[:m]), "<i4").reshape(m, -1)
        return {**out, "phase_set": codes}
