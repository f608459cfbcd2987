"""One libsumo simulation of a network scenario in the calling process: RESCO's protocol.

`start` launches SUMO (seeded), installs on each controlled light a static program of its greens
(1e6 s: a green never runs out) then its yellows (Y s each), RESCO.md 3.3, in green 0 (RESCO's
action 0 is the green the net shows at begin whenever that is a green), and observes at `begin`.
`tick(actions)`, one green per light (-1 keeps it), is RESCO's step (RESCO.md 2): a light whose
green changes shows the yellow between the two greens at once when there is one; after Y s every
changed light gets its new green (a direct switch waits those Y s too); after Δ s everything is
measured (sumo_bridge.netmeasure). Light policy "program": the net's own programs run and the
actions are not applied. Lights outside the plans are never touched. The run ends at `end`
(RESCO: exactly (end - begin) / Δ decisions after the observation at begin): the record at `end`
is the last, its actions are not applied. SUMO runs Δ (or Y) one-second steps per call; only an
armed or running accident needs them one by one.

`close` adds RESCO's metrics (sumo_bridge.delay) from the tripinfo, written with the unfinished
vehicles when SUMO closes, and the route files.
"""

from __future__ import annotations

import functools
import os
import tempfile
from collections.abc import Callable, Sequence

import numpy as np

from sumo_bridge._libsumo import libsumo
from sumo_bridge.delay import read_schedule, resco_metrics
from sumo_bridge.netmeasure import NetMeasure
from sumo_bridge.scenario import BUSIEST
from sumo_bridge.simulation import Simulation, _inject, hold_victim, stop_victim
from sumo_bridge.truth import read_net_truth
from sumo_bridge.types import LEAVE_LIGHT, RunConfig, RunSummary

GREEN_S = 1e6  # an installed green's duration: it never runs out between two decisions


@functools.lru_cache(maxsize=4)
def _schedule(stamps: tuple[tuple[str, float], ...]) -> dict[str, tuple[str, float]]:
    return read_schedule([path for path, _ in stamps])


def _actions(actions: int | bytes | Sequence[int], lights: int) -> list[int]:
    """One green per light: from the wire's int32 bytes, a sequence, or -1 for all (keep)."""
    if isinstance(actions, (int, np.integer)):
        if actions != LEAVE_LIGHT:
            raise ValueError(f"actions: a single code must be -1 (keep every light), got {actions}")
        return [LEAVE_LIGHT] * lights
    out = np.frombuffer(actions, "<i4") if isinstance(actions, bytes) else np.asarray(actions)
    if out.shape != (lights,):
        raise ValueError(f"actions: expected one per light ({lights}), got shape {out.shape}")
    return out.tolist()


class Accident:
    """SPEC 3's accident on a network: armed at begin + arm time; the edge named, or the busiest
    controlled approach then (most vehicles; the first in light order on a tie); the victim is
    the vehicle furthest along its lane within the window before the lane's end."""

    def __init__(self, cfg: RunConfig):
        d = cfg.disturbances
        self.arm_at = cfg.begin + d.accident_arm_time
        self.window, self.duration = d.accident_window_m, d.accident_duration_s
        self.edge = None if d.accident_edge == BUSIEST else d.accident_edge
        self.state = "armed"  # armed / active / over
        self.victim = ""
        self.stop_time = 0.0
        self.events: dict[str, object] = {}
        self.approaches: tuple[str, ...] = ()
        self.removed: set[str] = set()  # the vehicles it removed (the measurement skips them)

    def bind(self, tls_ids: Sequence[str]) -> None:
        lanes = [ln for t in tls_ids for ln in libsumo.trafficlight.getControlledLanes(t)]
        self.approaches = tuple(dict.fromkeys(libsumo.lane.getEdgeID(ln) for ln in lanes))

    @property
    def live(self) -> bool:
        return self.state != "over"

    def __call__(self, t: float) -> None:
        veh = libsumo.vehicle
        if self.state == "armed":
            if t < self.arm_at:
                return
            if self.edge is None:
                counts = [libsumo.edge.getLastStepVehicleNumber(e) for e in self.approaches]
                self.edge = self.approaches[int(np.argmax(counts))]
                self.events["accident_edge"] = self.edge
            best, victim = -1.0, None
            for v in libsumo.edge.getLastStepVehicleIDs(self.edge):
                pos = veh.getLanePosition(v)
                if pos >= libsumo.lane.getLength(veh.getLaneID(v)) - self.window and pos > best:
                    best, victim = pos, v
            if victim is not None:
                self.victim, self.stop_time, self.state = victim, t, "active"
                self.events["accident_edge"] = self.edge
                stop_victim(victim, best, t, self.events)
            return
        if hold_victim(self.victim, t, self.stop_time + self.duration, self.events):
            self.state = "over"
            if self.events["accident_end"] == "removed":
                self.removed.add(self.victim)


class NetSimulation(Simulation):
    """One run of a network scenario and seed (the paper's `Simulation` lifecycle: command,
    outputs, cleanup; its own protocol and measurement)."""

    def __init__(self, cfg: RunConfig):
        super().__init__(cfg)
        plans = cfg.plans
        self._net = NetMeasure(cfg)
        self._accident = Accident(cfg) if cfg.disturbances.accident else None
        if self._accident is not None:
            self._accident.removed = self._net.gone
        self._tls = [p.tls_id for p in plans]
        self._yellows = [p.yellows for p in plans]
        self._greens = [len(p.greens) for p in plans]
        self._green_of_state = [{g: i for i, g in enumerate(p.greens)} for p in plans]
        self._program = cfg.light_policy == "program"
        self._green = [0] * len(plans)  # the green each light shows (protocol)
        self._shown = [-1] * len(plans)  # the last green seen (program policy)
        self._switches = [0] * len(plans)
        self._dt = 1.0

    def start(self, advance: bool = True) -> bytes | None:  # type: ignore[override]
        """Start SUMO; unless `advance` is False (bare runs: the net's programs, no measurement),
        install the programs and return the observation at `begin`."""
        cfg = self.cfg
        self._outdir = tempfile.mkdtemp(prefix=f"sumo_bridge_{cfg.seed}_", dir=cfg.out_root)
        libsumo.start(self.command())
        self._running = True
        self._version = libsumo.getVersion()[1].removeprefix("SUMO ").strip()
        self._time = libsumo.simulation.getTime()
        self._dt = libsumo.simulation.getDeltaT()
        if not advance:
            return None
        if not self._program:
            self._install()
        self._net.bind()
        if self._accident is not None:
            self._accident.bind(self._tls)
        return self._observe()

    def _install(self) -> None:
        tl, y = libsumo.trafficlight, float(self.cfg.yellow_s)
        for tls, plan in zip(self._tls, self.cfg.plans, strict=True):
            phases = [tl.Phase(GREEN_S, g) for g in plan.greens]
            if y > 0:
                phases += [tl.Phase(y, s) for s in plan.yellow_states]
            program = tl.getAllProgramLogics(tls)[0].programID
            tl.setProgramLogic(tls, tl.Logic(program, 0, 0, phases))
            tl.setPhase(tls, 0)

    def tick(self, actions: int | bytes | Sequence[int]) -> bytes | None:  # type: ignore[override]
        """Apply one green per light (-1 = keep), run Δ s, measure; None once the run is over."""
        cfg = self.cfg
        if not self._running:
            raise RuntimeError(f"{cfg.scenario} seed {cfg.seed}: simulation not running")
        if self._time >= cfg.end:
            return None
        if (cfg.max_ticks is not None and self._ticks >= cfg.max_ticks) or (
            cfg.max_time is not None and self._time >= cfg.max_time
        ):
            self._truncated = True
            return None
        t = self._time
        if not self._program:
            self._switch(_actions(actions, len(self._tls)), t)
        self._step_to(t + cfg.decision_interval)
        return self._observe()

    def _switch(self, actions: list[int], t: float) -> None:
        green, changed = self._green, []
        for i, a in enumerate(actions):
            if a == LEAVE_LIGHT or a == green[i]:
                continue
            if not 0 <= a < self._greens[i]:
                raise ValueError(f"actions[{i}]: light {self._tls[i]!r} has no green {a}")
            changed.append((i, a))
        if not changed:
            return
        set_phase, y = libsumo.trafficlight.setPhase, self.cfg.yellow_s
        if y > 0:
            for i, a in changed:
                yellow = self._yellows[i][green[i]][a]
                if yellow >= 0:
                    set_phase(self._tls[i], yellow)
            self._step_to(t + y)
        for i, a in changed:
            set_phase(self._tls[i], a)
            green[i] = a
            self._switches[i] += 1

    def _step_to(self, target: float) -> None:
        """Run SUMO to `target` (s) in one call; one step at a time while an accident is due."""
        acc, step, now = self._accident, libsumo.simulationStep, libsumo.simulation.getTime
        while self._time < target:
            nxt = target
            if acc is not None and acc.live:
                nxt = min(target, acc.arm_at) if self._time < acc.arm_at else self._time + self._dt
            step(nxt)
            self._time = now()
            if acc is not None and acc.live:
                acc(self._time)

    def _observe(self) -> bytes:
        cfg, t = self.cfg, self._time
        self._ticks += 1
        if cfg.fault is not None and cfg.fault[1] == self._ticks:
            _inject(cfg.fault[0], cfg)
        if self._program:
            state = libsumo.trafficlight.getRedYellowGreenState
            phase = [
                g.get(state(tls), -1)
                for g, tls in zip(self._green_of_state, self._tls, strict=True)
            ]
            for i, p in enumerate(phase):  # switches: changes of the green seen at ticks
                if p >= 0:
                    if 0 <= self._shown[i] != p:
                        self._switches[i] += 1
                    self._shown[i] = p
        else:
            phase = self._green
        d = cfg.disturbances
        weather = d.weather and cfg.begin + d.weather_start <= t < cfg.begin + d.weather_end
        return self._net(t, self._ticks, bool(weather), phase)

    def run_to_end(self, beat: Callable[[], None] | None = None) -> int:
        """Bare: the net's programs, no measurement, to `end` in Δ-second calls (`beat` after
        each: the relay floor); the number of SUMO steps."""
        cfg, step, now = self.cfg, libsumo.simulationStep, libsumo.simulation.getTime
        t = self._time
        while t < cfg.end:
            step(min(t + cfg.decision_interval, cfg.end))
            t = now()
            if beat is not None:
                beat()
        self._time = t
        return round((t - cfg.begin) / self._dt)

    def close(self) -> RunSummary:
        """Close SUMO (it writes the unfinished vehicles' trips), read the truth and RESCO's
        metrics, sum the lights' switches, idle and CO2."""
        cfg, net = self.cfg, self._net
        if self._running:
            libsumo.close()
            self._running = False
        truth: dict[str, float] = {}
        lights = {
            tls: {
                "switches": float(self._switches[i]),
                "cum_idle": float(net.cum_idle[i]),
                "cum_co2": float(net.cum_co2[i]),
            }
            for i, tls in enumerate(self._tls)
        }
        events = dict(self._accident.events) if self._accident is not None else {}
        try:
            if cfg.trip_outputs and self._outdir is not None:
                truth, trips = read_net_truth(self._outdir)
                truth["pending_max"] = float(net.pending_max)
                truth["pending_mean"] = net.pending_sum / max(self._ticks, 1)
                stamps = tuple((p, os.stat(p).st_mtime) for p in cfg.route_files)
                truth.update(resco_metrics(trips, _schedule(stamps), cfg.begin, self._time))
            for key in ("switches", "cum_idle", "cum_co2"):
                truth[key] = float(sum(light[key] for light in lights.values()))
            if cfg.keep_outputs and self._outdir is not None:
                events["outputs"] = self._outdir
                self._outdir = None  # left for the caller
        finally:
            self.cleanup()
        return RunSummary(
            scenario=cfg.scenario,
            seed=cfg.seed,
            sumo_version=self._version,
            n_ticks=self._ticks,
            end_time=self._time,
            truncated=self._truncated,
            truth=truth,
            events=events,
            lights=lights,
        )


def make_simulation(cfg: RunConfig) -> Simulation:
    """The run's simulation: a network's (`cfg.plans`) or the paper junction's."""
    return NetSimulation(cfg) if cfg.plans else Simulation(cfg)
