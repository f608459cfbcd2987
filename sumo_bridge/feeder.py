"""Many seeds through a streamed pool: which seed each batch row runs, and `run_batch`.

A row whose run has ended is handed the next seed still to start (`SumoPool.launch`), so every
worker stays busy whatever the number of seeds.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from sumo_bridge.pool import SumoPool
from sumo_bridge.scenario import Scenario
from sumo_bridge.types import RunFailure, RunSummary, TickBatch


@dataclass(frozen=True)
class RunResult:
    """One run: its summary (or failure) and its per-tick trace (T rows, only valid ticks)."""

    seed: int
    summary: RunSummary | RunFailure
    trace: dict[str, np.ndarray]  # TickBatch fields with leading T, plus "phase_set" (T, L)


Policy = Callable[[TickBatch], np.ndarray]
Ended = tuple[int, int, "RunSummary | RunFailure", "dict[str, np.ndarray] | None"]


class RowFeeder:
    """Which seed each batch row of a streamed pool runs, and the seeds still to start.

    `first` goes to `pool.start(first, batch_size=pool.workers, ...)`; after each batch,
    `turn_over(batch)` collects the runs that ended and launches the next seed in each freed row.
    `with_ticks`: each ended run also brings its delivered ticks (`SumoPool.ticks`).
    """

    def __init__(
        self, pool: SumoPool, seeds: Sequence[int], *, with_ticks: bool = False, **light: Any
    ):
        if len(set(int(s) for s in seeds)) != len(seeds):
            raise ValueError(f"seeds: duplicates in {list(seeds)}")
        self.pool, self.light, self.with_ticks = pool, light, with_ticks
        self.queue = deque(int(s) for s in seeds)
        self.owner: list[int | None] = [
            self.queue.popleft() if self.queue else None for _ in range(pool.workers)
        ]
        self.first = [s for s in self.owner if s is not None]

    @property
    def finished(self) -> bool:
        return all(s is None for s in self.owner)

    def turn_over(self, batch: TickBatch) -> tuple[list[Ended], list[int]]:
        """(row, seed, result, ticks or None) of each run that has ended in `batch`, and the rows
        where the next seed was launched (their new seeds are in `owner`)."""
        ended: list[Ended] = []
        launched: list[int] = []
        done = batch.done.tolist()
        for r, seed in enumerate(self.owner):
            if seed is None or not done[r]:
                continue
            ticks = self.pool.ticks(r) if self.with_ticks else None
            ended.append((r, seed, self.pool.result(r), ticks))
            self.owner[r] = None
            if self.queue:
                self.owner[r] = self.queue.popleft()
                self.pool.launch(r, self.owner[r], **self.light)
                launched.append(r)
        return ended, launched


def run_batch(
    scenario: Scenario,
    seeds: Sequence[int],
    policy: Policy,
    *,
    workers: int = 2,
    timeout_s: float = 60.0,
    pool: SumoPool | None = None,
    min_ready: int | None = None,
    faults: dict[int, tuple[str, int, int]] | None = None,
    **light: Any,
) -> list[RunResult]:
    """Run every seed to the end in `pool.workers` rows; a row whose run ends starts the next seed.

    `policy(batch) -> (W, L) codes` (the junction's SUMO phase index, `action_phases`; a
    network's greens; -1 = leave the light) is called once per batch; only the valid rows'
    entries are used.
    `min_ready` as in `SumoPool.tick` (None: lockstep). `light`: `initial_phase` /
    `initial_duration` (a network: `detection_m` / `light_policy`) as in `start`; `faults` (test
    hook) applies to the first W seeds. Results come in the order of `seeds`.
    """
    own = pool is None
    pool = pool or SumoPool(scenario, workers=workers, timeout_s=timeout_s)
    try:
        w = pool.workers
        feeder = RowFeeder(pool, seeds, with_ticks=True, **light)
        results: dict[int, RunResult] = {}
        batch = pool.start(feeder.first, batch_size=w, faults=faults, **light)
        while True:
            for _, seed, summary, ticks in feeder.turn_over(batch)[0]:
                assert ticks is not None
                results[seed] = RunResult(seed, summary, ticks)
            if feeder.finished:
                break
            codes = np.asarray(policy(batch), dtype=np.int32)
            batch = pool.tick(codes, min_ready=min_ready)
    finally:
        if own:
            pool.close()
    return [results[int(s)] for s in seeds]
