"""A supervised pool of libsumo worker processes driven in lockstep.

Each worker is a process started with the `spawn` method; it imports libsumo and numpy, never JAX,
and hosts one simulation at a time. The parent drives every live simulation one decision tick per
call: `tick(phases) -> TickBatch` with fixed shapes (B,) and (B, D), where B is the batch size given
to `start` (at most the number of workers; `run_batch` runs more seeds in consecutive chunks, the
last one padded with rows that are done from the start). Rows whose runs ended are masked
(`done`), never dropped, so the controller sees the same shapes from the first tick to the last.

Supervision: a worker that crashes, hangs past `timeout_s` or raises produces a `BridgeError`
naming the scenario and seed; the pool kills it, starts a fresh worker and replays that run from
its start with the same seed and the phases sent so far (SUMO is deterministic, and the replayed
records are checked against the ones already delivered), then carries on. If the retry fails too,
the run is recorded as a `RunFailure` and its row is done. Errors are kept in `pool.errors` and
logged; `summaries()` has one entry per seed. `close()` (also on Ctrl-C through the context
manager, and at interpreter exit) shuts every worker down; workers also die with their parent
(Linux PR_SET_PDEATHSIG, which follows the *thread* that started them: create and tick the pool
from a thread that outlives it, e.g. the main thread). Workers do not re-import the driver's
__main__ module, so a driver that imports JAX never gets JAX into its workers.

Messages are small binary frames (sumo_bridge.wire): per tick a phase code down and a fixed-layout
record up. Measurement per tick (SPEC 4) uses 4 edge queries, one vehicle list and two calls per
vehicle on the incoming edges ("ordered", published summation order) or 12 per-edge aggregates
plus type look-ups cached per vehicle ("edge").
"""

from __future__ import annotations

import contextlib
import logging
import multiprocessing as mp
import select
import sys
import time
import weakref
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace
from multiprocessing.connection import Connection, wait
from typing import Any

import numpy as np

from sumo_bridge import wire
from sumo_bridge.generate import SumoFiles, build_scenario, check_network, sumo_version
from sumo_bridge.scenario import Scenario
from sumo_bridge.types import (
    LEAVE_LIGHT,
    BridgeError,
    RunConfig,
    RunFailure,
    RunSummary,
    TickBatch,
    empty_batch,
    write_record,
)

log = logging.getLogger("sumo_bridge")
_CTX = mp.get_context("spawn")


def action_phases(scenario: Scenario, actions: np.ndarray, set_mask: np.ndarray | None = None):
    """Map actions (0 = NS green, 1 = EW green) to SUMO phase indices; -1 where not `set_mask`."""
    actions = np.asarray(actions)
    if actions.ndim != 1 or not np.isin(actions, (0, 1)).all():
        raise ValueError(f"actions: expected a (B,) array of 0/1, got {actions!r}")
    table = np.asarray(scenario.signal.action_phases, dtype=np.int32)
    phases = table[actions.astype(np.int64)]
    if set_mask is not None:
        phases = np.where(np.asarray(set_mask, dtype=bool), phases, np.int32(LEAVE_LIGHT))
    return phases.astype(np.int32)


def _worker_entry(conn: Connection) -> None:
    """Spawned worker's entry: libsumo is imported here, in the worker, never in the driver."""
    from sumo_bridge.worker import worker_main

    worker_main(conn)


@contextlib.contextmanager
def _without_main_module():
    """Keep spawn from re-importing the driver's __main__ in the worker (it may import JAX).

    multiprocessing's spawn re-runs the parent's main module (as __mp_main__) in each child when
    it has a __spec__ or __file__; the worker needs nothing from it, so both are hidden while the
    child's start-up data is computed.
    """
    main = sys.modules.get("__main__")
    saved = {k: main.__dict__[k] for k in ("__spec__", "__file__") if main and k in main.__dict__}
    try:
        if main is not None:
            main.__dict__.pop("__file__", None)
            main.__spec__ = None
        yield
    finally:
        if main is not None:
            main.__dict__.update(saved)


class _Slot:
    """One worker process and its pipe."""

    def __init__(self) -> None:
        parent, child = _CTX.Pipe(duplex=True)
        self.proc = _CTX.Process(target=_worker_entry, args=(child,), daemon=True)
        with _without_main_module():
            self.proc.start()
        child.close()
        self.conn: Connection = parent  # owns the socket; frames go through its fd
        self.fd = parent.fileno()
        self._poller = select.poll()  # persistent: cheaper per tick than Connection.poll
        self._poller.register(parent.fileno(), select.POLLIN)

    def send(self, msg: tuple) -> None:
        if msg[0] == "tick":
            wire.send_tick(self.fd, msg[1])
        else:
            wire.send_obj(self.fd, msg)

    def poll(self, timeout_s: float) -> bool:
        """True once a message (or EOF: the worker died) can be read, False after timeout."""
        return bool(self._poller.poll(max(0, int(timeout_s * 1000 + 0.999))))

    def recv(self) -> Any:
        """The next message; ("rec", packed bytes) for a tick record (see sumo_bridge.wire)."""
        return wire.decode(*wire.recv_frame(self.fd))

    def stop(self, grace_s: float = 2.0) -> None:
        if self.proc.is_alive():
            try:
                self.send(("close",))
            except (OSError, ValueError):
                pass
            self.proc.join(grace_s)
        if self.proc.is_alive():
            self.proc.terminate()
            self.proc.join(1.0)
        if self.proc.is_alive():
            self.proc.kill()
            self.proc.join(1.0)
        self.conn.close()

    def kill(self) -> None:
        if self.proc.is_alive():
            self.proc.kill()
        self.proc.join(2.0)
        self.conn.close()


@dataclass
class _Row:
    cfg: RunConfig
    faults: tuple[str, int, int] | None  # (kind, at_tick, attempts it applies to)
    attempt: int = 1
    records: list | None = None
    phases: list | None = None
    done: bool = False
    result: RunSummary | RunFailure | None = None
    first_error: str = ""

    def config(self) -> RunConfig:
        if self.faults is not None and self.attempt <= self.faults[2]:
            return replace(self.cfg, fault=(self.faults[0], self.faults[1]))
        return replace(self.cfg, fault=None)


class SumoPool:
    """Supervised libsumo workers for one scenario, stepped in lockstep (see the module doc)."""

    def __init__(
        self,
        scenario: Scenario,
        workers: int = 2,
        timeout_s: float = 60.0,
        *,
        max_ticks: int | None = None,
        max_time: float | None = None,
        measure_mode: str = "ordered",
        trip_outputs: bool = True,
        cache_dir: str | None = None,
    ):
        if workers < 1:
            raise ValueError(f"workers: expected >= 1, got {workers}")
        if timeout_s <= 0:
            raise ValueError(f"timeout_s: expected > 0, got {timeout_s}")
        if measure_mode not in ("ordered", "edge"):
            raise ValueError(f"measure_mode: expected 'ordered' or 'edge', got {measure_mode!r}")
        self.scenario = scenario
        self.files: SumoFiles = build_scenario(scenario, cache_dir)
        self.num_phases = check_network(scenario, self.files.net_file)
        self.timeout_s = float(timeout_s)
        self.max_ticks = max_ticks
        self.max_time = max_time
        self.measure_mode = measure_mode
        self.trip_outputs = trip_outputs
        self.sumo_version = sumo_version()
        self.errors: list[BridgeError] = []
        self._slots: list[_Slot | None] = [None] * workers
        self._rows: list[_Row] = []
        self._batch: TickBatch | None = None
        self._closed = False
        self._finalizer = weakref.finalize(self, _stop_all, self._slots)
        for i in range(workers):
            self._slots[i] = _Slot()

    # -- context management ----------------------------------------------------------------

    def __enter__(self) -> SumoPool:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.close()

    def close(self) -> None:
        """Shut every worker down (graceful close, then terminate/kill); idempotent."""
        self._closed = True
        _stop_all(self._slots)

    @property
    def workers(self) -> int:
        return len(self._slots)

    def probe_workers(self) -> list[dict[str, Any]]:
        """Diagnostics from each idle worker: its pid and the modules it has imported."""
        out = []
        for slot in self._slots:
            assert slot is not None
            slot.send(("probe",))
            if not slot.poll(self.timeout_s):
                raise BridgeError(f"worker {slot.proc.pid} did not answer a probe")
            kind, payload = slot.recv()
            if kind != "probe":
                raise BridgeError(f"worker {slot.proc.pid}: unexpected reply {kind!r} to a probe")
            out.append(payload)
        return out

    def worker_pids(self) -> list[int | None]:
        return [s.proc.pid if s is not None else None for s in self._slots]

    # -- runs --------------------------------------------------------------------------------

    def run_config(self, seed: int, **overrides: Any) -> RunConfig:
        sc, files = self.scenario, self.files
        cfg = RunConfig(
            scenario=sc.label,
            seed=int(seed),
            net_file=files.net_file,
            route_files=files.route_files,
            directions=sc.directions,
            tls_id=sc.signal.tls_id,
            sumo_version=self.sumo_version,
            initial_phase=sc.signal.start_phase,
            begin=sc.simulation.begin,
            end=sc.simulation.end,
            time_to_teleport=sc.simulation.time_to_teleport,
            decision_interval=sc.simulation.decision_interval,
            sumo_options=sc.simulation.sumo_options,
            disturbances=sc.disturbances,
            max_ticks=self.max_ticks,
            max_time=self.max_time,
            measure_mode=self.measure_mode,
            trip_outputs=self.trip_outputs,
        )
        return replace(cfg, **overrides)

    def start(
        self,
        seeds: Sequence[int],
        *,
        batch_size: int | None = None,
        initial_phase: int | str | None = "scenario",
        initial_duration: float | None = None,
        faults: dict[int, tuple[str, int, int]] | None = None,
    ) -> TickBatch:
        """Start one run per seed (row i = seeds[i]) and return the first tick (t = interval).

        The initial light is set before the first step: `initial_phase` (default: the scenario's,
        EW green; None leaves the program alone) and optionally `initial_duration` (s). Rows from
        len(seeds) to batch_size are padding, done from the start. `faults` is a test hook:
        row -> (kind "raise" | "hang" | "exit", at_tick, number of attempts it hits).
        """
        if self._closed:
            raise RuntimeError("SumoPool is closed")
        if self._rows and not all(r.done for r in self._rows):
            raise RuntimeError("start() while runs are still live; tick them to the end first")
        b = len(seeds) if batch_size is None else batch_size
        if len(seeds) > self.workers or b > self.workers or b < len(seeds):
            raise ValueError(
                f"seeds: {len(seeds)} seeds in a batch of {b} rows need batch <= workers "
                f"({self.workers}); use run_batch() to run more seeds in chunks"
            )
        if len(set(int(s) for s in seeds)) != len(seeds):
            raise ValueError(f"seeds: duplicates in {list(seeds)}")
        overrides: dict[str, Any] = {"initial_duration": initial_duration}
        if initial_phase != "scenario":
            overrides["initial_phase"] = initial_phase
        faults = faults or {}
        self._rows = [
            _Row(self.run_config(s, **overrides), faults.get(i), records=[], phases=[])
            for i, s in enumerate(seeds)
        ]
        batch = empty_batch(b)
        batch.done[len(seeds) :] = True
        self._batch = batch
        live = list(range(len(self._rows)))
        for i in live:
            self._send(i, ("start", self._rows[i].config()))
        return self._collect(live)

    def tick(self, phases: np.ndarray | Sequence[int]) -> TickBatch:
        """Set each live row's phase (-1 = leave the light alone), step to the next decision."""
        if self._batch is None:
            raise RuntimeError("tick() before start()")
        phases = np.asarray(phases)
        b = self._batch.done.shape[0]
        if phases.shape != (b,) or not np.issubdtype(phases.dtype, np.integer):
            raise ValueError(f"phases: expected ({b},) integers, got {phases.dtype} {phases.shape}")
        live = [i for i, r in enumerate(self._rows) if not r.done]
        for i in live:  # validate every row before any worker moves
            p = int(phases[i])
            if not LEAVE_LIGHT <= p < self.num_phases:
                raise ValueError(
                    f"phases[{i}]: expected -1 or a phase index below {self.num_phases}, got {p}"
                )
        for i in live:
            p = int(phases[i])
            self._rows[i].phases.append(p)
            self._send(i, ("tick", p))
        return self._collect(live)

    def bare_runs(
        self, seeds: Sequence[int], trip_outputs: bool | None = None
    ) -> list[tuple[int, float]]:
        """Baseline: each seed stepped to the end with the static program and no measurement,
        handed to whichever worker is free; returns (steps, end time) per seed. Unsupervised.
        `trip_outputs` (default: the pool's) keeps SUMO's tripinfo/emission/statistics outputs."""
        outputs = self.trip_outputs if trip_outputs is None else trip_outputs
        if self._rows and not all(r.done for r in self._rows):
            raise RuntimeError("bare_runs() while runs are still live")
        todo = list(enumerate(seeds))
        out: dict[int, tuple[int, float]] = {}
        busy: dict[Connection, int] = {}
        idle = [s for s in self._slots if s is not None]
        while todo or busy:
            while todo and idle:
                slot = idle.pop()
                k, seed = todo.pop(0)
                cfg = self.run_config(seed, measure=False, initial_phase=None, trip_outputs=outputs)
                slot.send(("bare", cfg))
                busy[slot.conn] = k
            ready = wait(list(busy), timeout=self.timeout_s * 100)
            if not ready:
                raise BridgeError(f"bare runs: no worker answered within {self.timeout_s * 100} s")
            for conn in ready:
                slot = next(s for s in self._slots if s is not None and s.conn is conn)
                kind, payload = slot.recv()
                k = busy.pop(conn)  # type: ignore[call-overload]
                if kind != "bare":
                    raise BridgeError(f"bare run of seed {seeds[k]} failed: {payload}")
                out[k] = payload
                idle.append(slot)
        return [out[k] for k in range(len(seeds))]

    @property
    def all_done(self) -> bool:
        return bool(self._rows) and all(r.done for r in self._rows)

    def summaries(self) -> list[RunSummary | RunFailure]:
        """One entry per seed of the last start(), in row order (all runs must have ended)."""
        if not self.all_done:
            raise RuntimeError("summaries() before every run has ended")
        return [r.result for r in self._rows]  # type: ignore[misc]

    # -- internals ---------------------------------------------------------------------------

    def _send(self, i: int, msg: tuple) -> None:
        slot = self._slots[i]
        assert slot is not None
        try:
            slot.send(msg)
        except (OSError, ValueError):
            pass  # a dead worker is detected (and handled) while collecting

    def _collect(self, live: list[int]) -> TickBatch:
        batch = self._batch
        assert batch is not None
        batch.valid[:] = False
        replies = self._gather(live, {i: self.timeout_s for i in live})
        for i in live:
            kind, payload = replies[i]
            while kind in ("crash", "hang", "error"):
                kind, payload = self._recover(i, kind, payload)
            self._apply(i, kind, payload)
        return TickBatch(*(a.copy() for a in batch))

    def _gather(self, rows: list[int], timeouts: dict[int, float]) -> dict[int, tuple[str, Any]]:
        """Wait for one reply per row; a dead or silent worker yields a crash/hang marker.

        All replies are needed, so the pipes are polled one after another against a common
        deadline (cheaper per tick than a selector); a dead worker's pipe reads as EOF.
        """
        out: dict[int, tuple[str, Any]] = {}
        start = time.monotonic()
        for i in rows:
            slot = self._slots[i]
            assert slot is not None
            left = timeouts[i] - (time.monotonic() - start)
            try:
                if not slot.poll(max(left, 0.0)):
                    out[i] = ("hang", timeouts[i])
                    continue
                out[i] = slot.recv()
            except (EOFError, OSError):
                slot.proc.join(1.0)
                out[i] = ("crash", slot.proc.exitcode)
        return out

    def _describe(self, i: int, kind: str, payload: Any) -> BridgeError:
        row = self._rows[i]
        n = len(row.records)
        if kind == "crash":
            what = f"worker process died (exit code {payload})"
        elif kind == "hang":
            what = f"worker did not answer within {float(payload):.1f} s (hung)"
        else:
            what = f"worker raised:\n{payload}"
        message = (
            f"scenario {row.cfg.scenario!r} seed {row.cfg.seed} (attempt {row.attempt}, after "
            f"{n} ticks): {what}"
        )
        return BridgeError(message, scenario=row.cfg.scenario, seed=row.cfg.seed, detail=kind)

    def _replace_worker(self, i: int) -> None:
        slot = self._slots[i]
        if slot is not None:
            slot.kill()
        self._slots[i] = _Slot()

    def _recover(self, i: int, kind: str, payload: Any) -> tuple[str, Any]:
        """Record the error, replace the worker, and replay the run once; else record failure."""
        row = self._rows[i]
        err = self._describe(i, kind, payload)
        self.errors.append(err)
        log.error("%s", err)
        self._replace_worker(i)
        if row.attempt >= 2:
            return ("failed", err)
        row.first_error = str(err)
        row.attempt += 1
        self._send(i, ("replay", row.config(), list(row.phases)))
        n = len(row.phases) + 1
        reply = self._gather([i], {i: self.timeout_s * (2 + n / 20)})[i]
        kind2, payload2 = reply
        if kind2 != "recs":
            return reply
        recs, summary = payload2
        if recs[:-1] != row.records:
            bad = next(k for k, (a, b) in enumerate(zip(recs, row.records, strict=False)) if a != b)
            return (
                "error",
                f"replay diverged from the delivered records at tick {bad + 1} "
                f"(non-deterministic simulation?)",
            )
        last = recs[-1]
        return ("rec", last) if last is not None else ("done", summary)

    def _apply(self, i: int, kind: str, payload: Any) -> None:
        row, batch = self._rows[i], self._batch
        assert batch is not None
        if kind == "rec":
            row.records.append(payload)
            write_record(batch, i, wire.unpack_record(payload))
            batch.valid[i] = True
        elif kind == "done":
            summary: RunSummary = payload
            if row.attempt > 1:
                summary = replace(summary, retried=True)
            row.result, row.done = summary, True
            batch.done[i] = True
        elif kind == "failed":
            row.result = RunFailure(
                scenario=row.cfg.scenario,
                seed=row.cfg.seed,
                sumo_version=self.sumo_version,
                error=str(payload),
                first_error=row.first_error,
                n_ticks=len(row.records),
            )
            row.done = True
            batch.done[i] = True
        else:
            raise BridgeError(f"unexpected worker reply {kind!r}", scenario=row.cfg.scenario)


def _stop_all(slots: list[_Slot | None]) -> None:
    for i, slot in enumerate(slots):
        if slot is not None:
            slot.stop()
            slots[i] = None


# ----------------------------------------------------------------------------------------------
# Convenience: many seeds, any batch size


@dataclass(frozen=True)
class RunResult:
    """One run: its summary (or failure) and its per-tick trace (T rows, only valid ticks)."""

    seed: int
    summary: RunSummary | RunFailure
    trace: dict[str, np.ndarray]  # TickBatch fields with leading T, plus "phase_set" (T,)


Policy = Callable[[TickBatch], np.ndarray]


def run_batch(
    scenario: Scenario,
    seeds: Sequence[int],
    make_policy: Callable[[Sequence[int]], Policy],
    *,
    workers: int = 2,
    timeout_s: float = 60.0,
    pool: SumoPool | None = None,
    **start_kwargs: Any,
) -> list[RunResult]:
    """Run every seed to the end, W at a time (chunks padded to W rows: fixed shapes).

    `make_policy(chunk_seeds)` returns a fresh policy for each chunk: `policy(batch) -> (W,)
    phase codes` (SUMO phase index, -1 = leave the light), called once per tick.
    """
    own = pool is None
    pool = pool or SumoPool(scenario, workers=workers, timeout_s=timeout_s)
    results: list[RunResult] = []
    try:
        w = pool.workers
        for c in range(0, len(seeds), w):
            chunk = list(seeds[c : c + w])
            policy = make_policy(chunk)
            traces: list[list] = [[] for _ in chunk]
            sets: list[list] = [[] for _ in chunk]
            batch = pool.start(chunk, batch_size=w, **start_kwargs)
            while True:
                for r in range(len(chunk)):
                    if batch.valid[r]:
                        traces[r].append([np.asarray(a[r]) for a in batch])
                if batch.done.all():
                    break
                phases = np.asarray(policy(batch), dtype=np.int32)
                for r in range(len(chunk)):
                    if batch.valid[r]:
                        sets[r].append(int(phases[r]))
                batch = pool.tick(phases)
            for r, (seed, summary) in enumerate(zip(chunk, pool.summaries(), strict=True)):
                trace = {
                    f: np.array([t[k] for t in traces[r]]) for k, f in enumerate(TickBatch._fields)
                }
                trace["phase_set"] = np.array(sets[r], dtype=np.int32)
                results.append(RunResult(int(seed), summary, trace))
    finally:
        if own:
            pool.close()
    return results
