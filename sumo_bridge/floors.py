"""Benchmark floors: what a pool's workers cost with less and less of the bridge around them.

Each seed's run is handed to whichever of the pool's workers is free, with a trivial parent loop
and no supervision (a failure raises `BridgeError`); no run of the pool may be live. The lights
run their own programs (`SumoPool.program_config`; a network's bare runs stop at its `end`).
- `bare_runs`: SUMO stepped to the end with its static program, no measurement (the baseline).
- `relay_runs`: the same, plus the bridge's pipe round trip at every decision tick.
- `echo_runs`: the bridge's own worker path (full measurement, records, trip-level summary) with
  each record answered at once, unread: no batch, no policy.
"""

from __future__ import annotations

import select
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

from sumo_bridge import wire
from sumo_bridge.pool import SumoPool
from sumo_bridge.slots import Slot
from sumo_bridge.types import LEAVE_LIGHT, BridgeError


class Answered(NamedTuple):
    """A floor's results, one per seed, and how many frames the parent loop answered."""

    results: list
    answered: int  # relay: round trips (one per decision tick); echo: records


def bare_runs(
    pool: SumoPool, seeds: Sequence[int], *, trip_outputs: bool | None = None
) -> list[tuple[int, float]]:
    """(steps, end time) per seed, stepped with the static program and no measurement.
    `trip_outputs` (default: the pool's) keeps SUMO's tripinfo/emission/statistics outputs."""
    return _bare(pool, seeds, trip_outputs, relay=False).results


def relay_runs(pool: SumoPool, seeds: Sequence[int]) -> Answered:
    """The relay floor: `bare_runs`, but at each decision tick the worker sends a tick frame and
    waits for the one this loop sends straight back (the bridge's round trip, nothing else)."""
    return _bare(pool, seeds, None, relay=True)


def echo_runs(pool: SumoPool, seeds: Sequence[int]) -> Answered:
    """The echo floor: each seed run on the bridge's worker path with SUMO's program left
    running, each record answered with -1 at once, unread; the results are the runs' summaries
    (list[RunSummary])."""

    def message(seed: int) -> tuple:
        return ("start", pool.program_config(seed))

    return _free_runs(pool, "echo", seeds, message, wire.RECORD, "done")


def _bare(pool: SumoPool, seeds: Sequence[int], trip_outputs: bool | None, relay: bool):
    outputs = pool.trip_outputs if trip_outputs is None else trip_outputs

    def message(seed: int) -> tuple:
        cfg = pool.program_config(seed, measure=False, trip_outputs=outputs)
        return ("bare", cfg, relay)

    return _free_runs(pool, "bare", seeds, message, wire.TICK, "bare")


def _free_runs(
    pool: SumoPool,
    what: str,
    seeds: Sequence[int],
    message: Callable[[int], tuple],
    answer: int,
    last: str,
) -> Answered:
    """Each seed's run (`message(seed)` starts it) handed to whichever worker is free; every
    frame of kind `answer` is answered at once with a LEAVE_LIGHT tick until the run's `last`
    reply, whose payload is the seed's result."""
    idle = pool.idle_slots(what)
    todo = list(enumerate(seeds))
    out: dict[int, Any] = {}
    busy: dict[int, tuple[Slot, int]] = {}  # fd -> (slot, index of its seed)
    poller = select.poll()
    answered = 0
    wait_s = pool.timeout_s * 100  # a whole run, not one tick
    while todo or busy:
        while todo and idle:
            slot = idle.pop()
            k, seed = todo.pop(0)
            slot.send(message(seed))
            busy[slot.fd] = (slot, k)
            poller.register(slot.fd, select.POLLIN)
        events = poller.poll(int(wait_s * 1000))
        if not events:
            raise BridgeError(f"{what} runs: no worker answered within {wait_s} s")
        for fd, _ in events:
            slot, k = busy[fd]
            frame = wire.recv_frame(fd)
            if frame[0] == answer:
                slot.send(("tick", LEAVE_LIGHT))
                answered += 1
                continue
            kind, payload = wire.decode(*frame)
            if kind != last:
                raise BridgeError(f"{what} run of seed {seeds[k]} failed: {payload}")
            poller.unregister(fd)
            del busy[fd]
            out[k] = payload
            idle.append(slot)
    return Answered([out[k] for k in range(len(seeds))], answered)
