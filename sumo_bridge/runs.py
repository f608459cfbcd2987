"""One run in a pool's batch row: what it was started with, what it delivered, how it ended.

The pool keeps every delivered record and every phase sent, so that a run whose worker failed
can be replayed once on a fresh worker with the same seed and phases, and the replay checked
against what was already delivered (SUMO is deterministic).
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Any

from sumo_bridge.types import BridgeError, Reply, RunConfig, RunFailure, RunSummary


@dataclass
class Run:
    cfg: RunConfig
    faults: tuple[str, int, int] | None  # test hook: (kind, at_tick, attempts it applies to)
    attempt: int = 1
    records: list[bytes] = field(default_factory=list)  # packed, as delivered (sumo_bridge.wire)
    phases: list[bytes] = field(default_factory=list)  # the codes sent after each record
    done: bool = False
    result: RunSummary | RunFailure | None = None
    first_error: str = ""

    def config(self) -> RunConfig:
        """The worker's config for this attempt (with the test fault while it applies)."""
        if self.faults is not None and self.attempt <= self.faults[2]:
            return replace(self.cfg, fault=(self.faults[0], self.faults[1]))
        return replace(self.cfg, fault=None)

    def error(self, kind: str, payload: Any) -> BridgeError:
        """A worker's "crash" (exit code), "hang" (s waited) or "error" (traceback), named."""
        if kind == "crash":
            what = f"worker process died (exit code {payload})"
        elif kind == "hang":
            what = f"worker did not answer within {float(payload):.1f} s (hung)"
        else:
            what = f"worker raised:\n{payload}"
        message = (
            f"scenario {self.cfg.scenario!r} seed {self.cfg.seed} (attempt {self.attempt}, after "
            f"{len(self.records)} ticks): {what}"
        )
        return BridgeError(message, scenario=self.cfg.scenario, seed=self.cfg.seed, detail=kind)

    def replay(self) -> tuple:
        """The next attempt's message: start again and apply the phases sent so far."""
        self.attempt += 1
        return ("replay", self.config(), list(self.phases))

    def replayed(self, reply: Reply) -> Reply:
        """A replay's reply as the reply to the outstanding message: its last record (or the
        run's end), or an error if the replayed records differ from the delivered ones."""
        kind, payload = reply
        if kind != "recs":
            return reply
        recs, summary = payload
        if recs[:-1] != self.records:
            bad = next(
                k for k, (a, b) in enumerate(zip(recs, self.records, strict=False)) if a != b
            )
            return (
                "error",
                f"replay diverged from the delivered records at tick {bad + 1} "
                f"(non-deterministic simulation?)",
            )
        last = recs[-1]
        return ("rec", last) if last is not None else ("done", summary)

    def end(self, summary: RunSummary) -> None:
        self.result = replace(summary, retried=True) if self.attempt > 1 else summary
        self.done = True

    def fail(self, error: str, sumo_version: str) -> None:
        self.result = RunFailure(
            scenario=self.cfg.scenario,
            seed=self.cfg.seed,
            sumo_version=sumo_version,
            error=error,
            first_error=self.first_error,
            n_ticks=len(self.records),
        )
        self.done = True
