"""What a pool's batch looks like for a scenario: the paper junction's `TickBatch` (one phase code
per row) or a network's `NetTickBatch` (one green per light and row); how a worker's record
fills a row, how the driver's commands are checked and coded for the wire, and how a run's
records decode (in one `np.frombuffer`).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from sumo_bridge import wire
from sumo_bridge.types import (
    LEAVE_LIGHT,
    NetTickBatch,
    TickBatch,
    empty_batch,
    empty_net_batch,
    net_record_dtype,
    write_record,
)


class JunctionLayout:
    """The paper junction: (B,) SUMO phase codes, -1 = leave the light."""

    fields = TickBatch._fields

    def __init__(self, num_phases: int):
        self.num_phases = num_phases

    def empty(self, b: int) -> TickBatch:
        return empty_batch(b)

    def write(self, batch: TickBatch, row: int, payload: bytes) -> None:
        write_record(batch, row, wire.unpack_record(payload))

    def codes(self, phases: np.ndarray, b: int, ready: Sequence[int]) -> list:
        """Each row's code for the wire; the rows in `ready` are checked."""
        if phases.shape != (b,) or phases.dtype.kind not in "iu":
            raise ValueError(f"phases: expected ({b},) integers, got {phases.dtype} {phases.shape}")
        codes = phases.tolist()
        top = self.num_phases
        for i in ready:  # validate every row before any worker moves
            if not LEAVE_LIGHT <= codes[i] < top:
                raise ValueError(
                    f"phases[{i}]: expected -1 or a phase index below {top}, got {codes[i]}"
                )
        return codes

    def decode(self, records: list[bytes], sent: list, batch: TickBatch) -> dict[str, np.ndarray]:
        rec = wire.unpack_records(records)
        n = rec.shape[0]
        out = {f: np.asarray(rec[f], dtype=getattr(batch, f).dtype) for f in rec.dtype.names}
        codes = np.full(n, LEAVE_LIGHT, np.int32)
        codes[: min(n, len(sent))] = sent[:n]
        return _trace(out, n, self.fields, codes)


class NetLayout:
    """A network: (B, L) greens (action indices), -1 = keep; records of `net_record_dtype`."""

    fields = NetTickBatch._fields

    def __init__(self, plans: Sequence):
        self.greens = np.array([len(p.greens) for p in plans], np.int64)  # (L,)
        lights = len(plans)
        lanes = max(len(p.lanes) for p in plans)
        out_lanes = max(max(len(p.out_lanes) for p in plans), 1)
        self.shape = (lights, lanes, out_lanes)
        self.dtype = net_record_dtype(*self.shape)
        self._names = self.dtype.names

    def empty(self, b: int) -> NetTickBatch:
        return empty_net_batch(b, *self.shape)

    def write(self, batch: NetTickBatch, row: int, payload: bytes) -> None:
        rec = np.frombuffer(payload, self.dtype)[0]
        for f in self._names:
            getattr(batch, f)[row] = rec[f]

    def codes(self, actions: np.ndarray, b: int, ready: Sequence[int]) -> list:
        lights = self.shape[0]
        if actions.shape != (b, lights) or actions.dtype.kind not in "iu":
            raise ValueError(
                f"actions: expected ({b}, {lights}) integers (a green per light, -1 = keep), "
                f"got {actions.dtype} {actions.shape}"
            )
        codes: list = [None] * b
        for i in ready:  # validate every row before any worker moves
            row = actions[i]
            bad = np.flatnonzero((row < LEAVE_LIGHT) | (row >= self.greens))
            if bad.size:
                k = int(bad[0])
                raise ValueError(
                    f"actions[{i}, {k}]: expected -1 or a green below {self.greens[k]}, "
                    f"got {row[k]}"
                )
            codes[i] = row.astype("<i4").tobytes()
        return codes

    def decode(
        self, records: list[bytes], sent: list, batch: NetTickBatch
    ) -> dict[str, np.ndarray]:
        rec = wire.unpack_records(records, self.dtype)
        n = rec.shape[0]
        out = {f: np.array(rec[f], dtype=getattr(batch, f).dtype) for f in self._names}
        codes = np.full((n, self.shape[0]), LEAVE_LIGHT, np.int32)
        done = [c for c in sent[:n] if isinstance(c, bytes)]
        if done:
            codes[: len(done)] = np.frombuffer(b"".join(done), "<i4").reshape(len(done), -1)
        return _trace(out, n, self.fields, codes)


def _trace(out: dict, n: int, fields: Sequence[str], codes: np.ndarray) -> dict[str, np.ndarray]:
    """Batch fields with a leading T (`valid` all true, `done` all false) and "phase_set"."""
    out["valid"], out["done"] = np.ones(n, bool), np.zeros(n, bool)
    return {**{f: out[f] for f in fields}, "phase_set": codes}
