"""One libsumo simulation in the calling process: start, step, measure, close (SPEC 3-4).

libsumo allows one simulation per process at a time; sumo_bridge.worker hosts one in a spawned
process. What the scenario chooses is a pair of strategies: how the lights are driven and SUMO
stepped between decisions (sumo_bridge.lights: the paper junction's published runner, or RESCO's
protocol on a network) and what is measured at each decision (sumo_bridge.measure: SPEC 4's
per-direction sums, or RESCO's per-lane measures), both writing one record layout
(sumo_bridge.types.record_dtype). `close` reads the trip-level truth (sumo_bridge.truth; a
network's adds RESCO's metrics, sumo_bridge.delay, from the tripinfo written with the unfinished
vehicles when SUMO closes, and the route files).
"""

from __future__ import annotations

import contextlib
import os
import shutil
import tempfile
import time
from collections.abc import Callable, Sequence

from sumo_bridge._libsumo import libsumo
from sumo_bridge.lights import Lights, make_lights
from sumo_bridge.measure import make_measure
from sumo_bridge.types import RunConfig, RunSummary
from sumo_bridge.wire import ends_run


class Simulation:
    """One run of one scenario and seed, stepped tick by tick from the calling process."""

    def __init__(self, cfg: RunConfig):
        self.cfg = cfg
        self._outdir: str | None = None
        self._ticks = 0
        self._running = False
        self._version = cfg.sumo_version
        self.measure = make_measure(cfg)
        self.lights: Lights = make_lights(cfg, self.measure)

    # -- lifecycle ---------------------------------------------------------------------------

    def command(self) -> list[str]:
        cfg, out = self.cfg, self._outdir
        assert out is not None
        cmd = [
            "sumo",
            "--net-file", cfg.net_file,
            "--route-files", ",".join(cfg.route_files),
            "--begin", repr(cfg.begin),
            "--end", repr(cfg.end),
            "--time-to-teleport", repr(cfg.time_to_teleport),
            "--no-step-log", "--no-warnings",
            "--seed", str(cfg.seed),
        ]  # fmt: skip
        if cfg.trip_outputs:
            cmd += [
                "--tripinfo-output", os.path.join(out, "tripinfo.xml"),
                "--tripinfo-output.write-unfinished", "true",
                "--device.emissions.probability", "1",
                "--statistic-output", os.path.join(out, "statistics.xml"),
            ]  # fmt: skip
        return cmd + list(cfg.sumo_options)

    def start(self, advance: bool = True) -> bytes | None:
        """Start SUMO and the lights; unless `advance` is False (bare runs: no measurement), the
        first decision's record (None if the run ended before it)."""
        cfg = self.cfg
        self._outdir = tempfile.mkdtemp(prefix=f"sumo_bridge_{cfg.seed}_", dir=cfg.out_root)
        libsumo.start(self.command())
        self._running = True
        # the version actually running (eclipse-sumo and libsumo are pinned to the same release)
        self._version = libsumo.getVersion()[1].removeprefix("SUMO ").strip()
        return self._observe() if self.lights.start(advance) else None

    def tick(self, actions: int | bytes | Sequence[int]) -> bytes | None:
        """Apply one code per light (-1 = leave it), step to the next decision and measure; None
        once the run is over."""
        if not self._running:
            raise RuntimeError(f"{self.cfg.scenario} seed {self.cfg.seed}: simulation not running")
        if ends_run(actions):  # the caller ends the run here (sumo_bridge.wire.END_RUN)
            self.lights.truncated = True
            return None
        return self._observe() if self.lights.advance(actions, self._ticks) else None

    def _observe(self) -> bytes:
        cfg, lights = self.cfg, self.lights
        self._ticks += 1
        if cfg.fault is not None and cfg.fault[1] == self._ticks:
            _inject(cfg.fault[0], cfg)
        t = lights.time
        phase = lights.shown()
        return self.measure(t, self._ticks, lights.weather(t), phase)

    def run_to_end(self, beat: Callable[[], None] | None = None) -> int:
        """Bare: the lights untouched, no measurement, to the run's end; the number of SUMO
        steps. `beat` (the relay floor): called at each decision tick."""
        return self.lights.run_to_end(beat)

    def close(self) -> RunSummary:
        """Close SUMO (flushes its outputs: a network's unfinished vehicles' trips) and read the
        run's truth."""
        cfg, lights = self.cfg, self.lights
        if self._running:
            libsumo.close()
            self._running = False
        events = dict(lights.events)
        try:
            truth, per_light = self.measure.summary(
                self._outdir, cfg, self._ticks, lights.time, lights.switches
            )
            if cfg.keep_outputs and self._outdir is not None:
                events["outputs"] = self._outdir
                self._outdir = None  # left for the caller
        finally:
            self.cleanup()
        return RunSummary(
            scenario=cfg.scenario, seed=cfg.seed, sumo_version=self._version, n_ticks=self._ticks,
            end_time=lights.time, truncated=lights.truncated, truth=truth, events=events,
            lights=per_light,
        )  # fmt: skip

    @property
    def time(self) -> float:
        """Simulation time reached, s."""
        return self.lights.time

    def cleanup(self) -> None:
        if self._running:
            with contextlib.suppress(Exception):
                libsumo.close()
            self._running = False
        if self._outdir is not None:
            shutil.rmtree(self._outdir, ignore_errors=True)
            self._outdir = None


def _inject(kind: str, cfg: RunConfig) -> None:
    """Test hook: fail like a broken simulation would (real process death, hang or exception)."""
    if kind == "raise":
        raise RuntimeError(f"injected fault in {cfg.scenario} seed {cfg.seed}")
    if kind == "hang":
        time.sleep(3600)
    if kind == "exit":
        os._exit(3)
    raise ValueError(f"unknown fault kind {kind!r}")
