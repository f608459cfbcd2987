"""What a pool's batch looks like for a scenario: one `TickBatch` layout of L lights, N lanes and
K outbound lanes per light (the paper junction: one light, its two directions as lanes); how a
worker's record fills a row, how the driver's codes are checked and coded for the wire (one int32
per light: a SUMO phase for the junction, a green for a network), and how a run's records decode
(in one `np.frombuffer`).
"""

from __future__ import annotations

from collections.abc import Sequence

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
