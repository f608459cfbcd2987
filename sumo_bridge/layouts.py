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
    net_batch_views,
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
    """A network: (B, L) greens (action indices), -1 = keep; records of `net_record_dtype`,
    kept in a (B,) record array that the batch's fields view, so a row's record is one copy."""

    fields = NetTickBatch._fields

    def __init__(self, plans: Sequence):
        self.greens = np.array([len(p.greens) for p in plans], np.int64)  # (L,)
        lights = len(plans)
        lanes = max(len(p.lanes) for p in plans)
        out_lanes = max(max(len(p.out_lanes) for p in plans), 1)
        self.shape = (lights, lanes, out_lanes)
        self.dtype = net_record_dtype(*self.shape)
        self._rows = np.zeros((0, self.dtype.itemsize), np.uint8)

    def empty(self, b: int) -> NetTickBatch:
        records = np.zeros(b, self.dtype)
        records["phase"] = -1
        self._rows = records.view(np.uint8).reshape(b, self.dtype.itemsize)
        return net_batch_views(records, np.zeros(b, bool), np.zeros(b, bool))

    def write(self, batch: NetTickBatch, row: int, payload: bytes) -> None:
        self._rows[row] = np.frombuffer(payload, np.uint8)  # the batch's fields view these bytes

    def codes(self, actions: np.ndarray, b: int, ready: Sequence[int]) -> list:
        lights = self.shape[0]
        if actions.shape != (b, lights) or actions.dtype.kind not in "iu":
            raise ValueError(
                f"actions: expected ({b}, {lights}) integers (a green per light, -1 = keep), "
                f"got {actions.dtype} {actions.shape}"
            )
        codes: list = [None] * b
        if not ready:
            return codes
        sub = actions[ready]
        bad = (sub < LEAVE_LIGHT) | (sub >= self.greens)
        if bad.any():  # validate every row before any worker moves
            r, k = np.argwhere(bad)[0]
            raise ValueError(
                f"actions[{ready[r]}, {k}]: expected -1 or a green below {self.greens[k]}, "
                f"got {sub[r, k]}"
            )
        wire_rows = sub.astype("<i4")
        for r, i in enumerate(ready):
            codes[i] = wire_rows[r].tobytes()
        return codes

    def decode(
        self, records: list[bytes], sent: list, batch: NetTickBatch
    ) -> dict[str, np.ndarray]:
        rec = wire.unpack_records(records, self.dtype)
        n = rec.shape[0]
        views = net_batch_views(rec, np.ones(n, bool), np.zeros(n, bool))
        out = {f: np.array(getattr(views, f), dtype=getattr(batch, f).dtype) for f in self.fields}
        codes = np.full((n, self.shape[0]), LEAVE_LIGHT, np.int32)
        m = min(n, len(sent))
        if m:
            codes[:m] = np.frombuffer(b"".join(sent[:m]), "<i4").reshape(m, -1)
        return _trace(out, n, self.fields, codes)


def _trace(out: dict, n: int, fields: Sequence[str], codes: np.ndarray) -> dict[str, np.ndarray]:
    """Batch fields with a leading T (`valid` all true, `done` all false) and "phase_set"."""
    out["valid"], out["done"] = np.ones(n, bool), np.zeros(n, bool)
    return {**{f: out[f] for f in fields}, "phase_set": codes}
