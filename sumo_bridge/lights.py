"""How a simulation drives its lights and steps SUMO between decisions: the scenario's strategy
(`make_lights`), with SPEC 3's disturbances along the way.

`PhaseLight`, the paper junction's (the published runner): the initial light is set before the
first step; while SUMO expects vehicles, step; t = time; weather update; accident update; on a
decision tick (t == next_eval) stop, and the driver's SUMO phase code (-1 leaves the light) is set
before the next step. Times of the disturbances are the scenario's, as the runner reads them.

`GreenLights`, a network's (RESCO's protocol): `start` installs on each controlled light a static
program of its greens (1e6 s: a green never runs out) then its yellows (Y s each), RESCO.md 3.3,
in green 0 (RESCO's action 0 is the green the net shows at begin whenever that is a green), and
the first observation is at `begin`. `advance(actions)`, one green per light (-1 keeps it), is
RESCO's step (RESCO.md 2): a light whose green changes shows the yellow between the two greens at
once when there is one; after Y s every changed light gets its new green (a direct switch waits
those Y s too); after Δ s everything is measured. Light policy "program": the net's own programs
run and the actions are not applied. Lights outside the plans are never touched. The run ends at
`end` (RESCO: exactly (end - begin) / Δ decisions after the observation at begin): the record at
`end` is the last, its actions are not applied. SUMO runs Δ (or Y) one-second steps per call;
only an armed or running accident needs them one by one. Disturbance times count from `begin`.

`SumoRLLights` (light policy "sumo-rl"): sumo-rl 1.4.5's TrafficSignal driving, for an
environment under its conventions (sumo_bridge.env.sumorl).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Protocol

import numpy as np

from sumo_bridge._libsumo import libsumo
from sumo_bridge.layouts import sumo_rl_greens, yellow_index
from sumo_bridge.scenario import BUSIEST
from sumo_bridge.types import LEAVE_LIGHT, RunConfig

SUMO_RL = "sumo-rl"  # the light policy of sumo-rl's conventions (sumo_bridge.env.sumorl)
GREEN_S = 1e6  # an installed green's duration: it never runs out between two decisions
# libsumo's simulationStep wraps the C++ step with TraCI step-listener bookkeeping; the bridge
# registers no listeners, so both its loop and the bare baseline call the step itself.
_STEP = getattr(libsumo, "_libsumo_step", libsumo.simulationStep)


class Sampler(Protocol):
    """What the light driving needs of the run's measurement (sumo_bridge.measure): binding it
    once the lights are installed, and sampling it after a step (the junction's per-second
    sums)."""

    def bind(self) -> None: ...
    def second(self, t: float) -> None: ...


class Lights(Protocol):
    """A simulation's light driving: `Simulation` runs it, whatever the scenario."""

    time: float  # simulation time reached, s
    truncated: bool  # stopped by max_ticks / max_time before the run's end
    switches: list[int]  # per light
    events: dict[str, object]  # the accident's, if one happened

    def start(self, advance: bool) -> bool: ...
    def advance(self, actions: int | bytes | Sequence[int], ticks: int) -> bool: ...
    def weather(self, t: float) -> bool: ...
    def shown(self) -> list[int]: ...
    def run_to_end(self, beat: Callable[[], None] | None) -> int: ...


def make_lights(cfg: RunConfig, measure) -> PhaseLight | GreenLights | SumoRLLights:
    """The run's light driving: sumo-rl's (light policy "sumo-rl"), a network's (`cfg.plans`)
    or the paper junction's."""
    if cfg.light_policy == SUMO_RL:
        return SumoRLLights(cfg, measure)
    return GreenLights(cfg, measure) if cfg.plans else PhaseLight(cfg, measure)


def actions_of(actions: int | bytes | Sequence[int], lights: int) -> list[int]:
    """One code per light: from the wire's int32 bytes, a sequence, or -1 for all (keep)."""
    if isinstance(actions, (int, np.integer)):
        if actions != LEAVE_LIGHT:
            raise ValueError(f"actions: a single code must be -1 (keep every light), got {actions}")
        return [LEAVE_LIGHT] * lights
    out = np.frombuffer(actions, "<i4") if isinstance(actions, bytes) else np.asarray(actions)
    if out.shape != (lights,):
        raise ValueError(f"actions: expected one per light ({lights}), got shape {out.shape}")
    return out.tolist()


def _weather(cfg: RunConfig, t: float, origin: float) -> bool:
    d = cfg.disturbances
    return bool(d.weather and origin + d.weather_start <= t < origin + d.weather_end)


class Accident:
    """SPEC 3's accident: armed at `origin` + arm time; the victim is the vehicle furthest along
    within the window before the lane's end; it stops, stays stopped for the duration, and is
    removed. Which vehicles are candidates is the scenario's (`pick`)."""

    def __init__(self, cfg: RunConfig, origin: float, pick: Callable[[Accident], tuple]):
        d = cfg.disturbances
        self.arm_at = origin + d.accident_arm_time
        self.window, self.duration = d.accident_window_m, d.accident_duration_s
        self.edge = None if d.accident_edge == BUSIEST else d.accident_edge
        self.pick = pick
        self.state = "armed"  # armed / active / over
        self.victim = ""
        self.stop_time = 0.0
        self.events: dict[str, object] = {}
        self.approaches: tuple[str, ...] = ()
        self.lane_len = 0.0
        self.removed: set[str] = set()  # the vehicles it removed (the measurement skips them)

    @property
    def live(self) -> bool:
        return self.state != "over"

    def __call__(self, t: float) -> None:
        if self.state == "armed":
            if t < self.arm_at:
                return
            best, victim = self.pick(self)
            if victim is not None:
                self.victim, self.stop_time, self.state = victim, t, "active"
                stop_victim(victim, best, t, self.events)
            return
        if hold_victim(self.victim, t, self.stop_time + self.duration, self.events):
            self.state = "over"
            if self.events["accident_end"] == "removed":
                self.removed.add(self.victim)


def _in_list_order(acc: Accident) -> tuple[float, str | None]:
    """The junction's victim (the published runner): on the named edge, within the window before
    the end of its lane 0, furthest along; vehicle.getIDList order, the first wins ties."""
    veh, edge = libsumo.vehicle, acc.edge
    assert edge is not None
    best, victim = -1.0, None
    threshold = acc.lane_len - acc.window
    on_edge = set(libsumo.edge.getLastStepVehicleIDs(edge))
    if not on_edge:
        return best, victim
    for v in veh.getIDList():  # list order: the first wins ties (strict >)
        if v in on_edge:
            pos = veh.getLanePosition(v)
            if pos >= threshold and pos > best:
                best, victim = pos, v
    return best, victim


def _on_busiest(acc: Accident) -> tuple[float, str | None]:
    """A network's victim: on the edge named, or the busiest controlled approach when armed (most
    vehicles; the first in light order on a tie), within the window before its own lane's end."""
    veh = libsumo.vehicle
    if acc.edge is None:
        counts = [libsumo.edge.getLastStepVehicleNumber(e) for e in acc.approaches]
        acc.edge = acc.approaches[int(np.argmax(counts))]
        acc.events["accident_edge"] = acc.edge
    best, victim = -1.0, None
    for v in libsumo.edge.getLastStepVehicleIDs(acc.edge):
        pos = veh.getLanePosition(v)
        if pos >= libsumo.lane.getLength(veh.getLaneID(v)) - acc.window and pos > best:
            best, victim = pos, v
    if victim is not None:
        acc.events["accident_edge"] = acc.edge
    return best, victim


def stop_victim(victim: str, position: float, t: float, events: dict) -> None:
    """An accident's victim stops where it is (SPEC 3), recorded in `events`."""
    veh = libsumo.vehicle
    events.update(
        accident_victim=victim,
        accident_lane=veh.getLaneIndex(victim),
        accident_position=position,
        accident_stop_time=t,
    )
    veh.setSpeed(victim, 0.0)
    veh.setSpeedMode(victim, 0)


def hold_victim(victim: str, t: float, end: float, events: dict) -> bool:
    """The stopped victim stays stopped until `end`, then is removed; True once the accident is
    over (removed, or it had left the network), recorded in `events`."""
    veh = libsumo.vehicle
    if t >= end:
        try:
            veh.remove(victim)
            events.update(accident_end="removed", accident_end_time=t)
        except libsumo.TraCIException:
            events.update(accident_end="left", accident_end_time=t)
        return True
    try:
        veh.setSpeed(victim, 0.0)
    except libsumo.TraCIException:  # the victim has left the network: the accident is over
        events.update(accident_end="left", accident_end_time=t)
        return True
    return False


class PhaseLight:
    """The paper junction's light: SUMO phase codes, the published runner's 1 s step loop."""

    def __init__(self, cfg: RunConfig, measure: Sampler):
        self.cfg, self.measure = cfg, measure
        self.time = cfg.begin
        self.truncated = False
        self.switches = [0]
        self._next_eval = cfg.begin + cfg.decision_interval
        accident = cfg.disturbances.accident
        self._accident = Accident(cfg, 0.0, _in_list_order) if accident else None
        self.events = self._accident.events if self._accident is not None else {}

    def start(self, advance: bool) -> bool:
        """Set the initial light (both kinds of run); the first decision comes after stepping."""
        cfg, tl = self.cfg, libsumo.trafficlight
        if cfg.initial_phase is not None:
            tl.setPhase(cfg.tls_id, cfg.initial_phase)
        if cfg.initial_duration is not None:
            tl.setPhaseDuration(cfg.tls_id, cfg.initial_duration)
        if self._accident is not None:
            self._accident.lane_len = libsumo.lane.getLength(f"{self._accident.edge}_0")
        return advance and self._step(0)

    def advance(self, actions: int | bytes | Sequence[int], ticks: int) -> bool:
        """Set the phase code (-1: leave the light), step to the next decision tick; False once
        the run is over."""
        (phase,) = actions_of(actions, 1)
        if phase != LEAVE_LIGHT:
            libsumo.trafficlight.setPhase(self.cfg.tls_id, phase)
        return self._step(ticks)

    def weather(self, t: float) -> bool:
        return _weather(self.cfg, t, 0.0)

    def shown(self) -> list[int]:
        return [libsumo.trafficlight.getPhase(self.cfg.tls_id)]

    def _step(self, ticks: int) -> bool:
        cfg = self.cfg
        if cfg.max_ticks is not None and ticks >= cfg.max_ticks:
            self.truncated = True
            return False
        step, expected = _STEP, libsumo.simulation.getMinExpectedNumber
        get_time = libsumo.simulation.getTime
        acc, max_time, next_eval = self._accident, cfg.max_time, self._next_eval
        second = self.measure.second if cfg.per_second else None
        while expected() > 0:
            if max_time is not None and self.time >= max_time:
                self.truncated = True
                return False
            step()
            t = get_time()
            self.time = t
            if second is not None:
                second(t)
            if acc is not None and acc.live:
                acc(t)
            if t == next_eval:
                self._next_eval += cfg.decision_interval
                return True
        return False

    def run_to_end(self, beat: Callable[[], None] | None = None) -> int:
        """Step with the light untouched until the network is empty (bare baseline); steps.
        `beat` (the relay floor): called after the step that reaches each decision tick."""
        steps = 0
        step, expected = _STEP, libsumo.simulation.getMinExpectedNumber
        if beat is None:  # the baseline's loop stays as bare as it can be: no tick counting
            while expected() > 0:
                step()
                steps += 1
        else:
            every = self._steps_per_tick()
            while expected() > 0:
                step()
                steps += 1
                if steps % every == 0:
                    beat()
        self.time = libsumo.simulation.getTime()
        return steps

    def _steps_per_tick(self) -> int:
        interval, dt = self.cfg.decision_interval, libsumo.simulation.getDeltaT()
        every = round(interval / dt)
        if every < 1 or abs(every * dt - interval) > 1e-9:
            raise ValueError(
                f"decision interval {interval} s is not a whole number of {dt} s steps"
            )
        return every


class GreenLights:
    """A network's lights: one green per light, RESCO's yellows, Δ-second steps (module doc)."""

    def __init__(self, cfg: RunConfig, measure: Sampler):
        self.cfg, self.measure = cfg, measure
        plans = cfg.plans
        self.time = cfg.begin
        self.truncated = False
        accident = cfg.disturbances.accident
        self._accident = Accident(cfg, cfg.begin, _on_busiest) if accident else None
        self.events = self._accident.events if self._accident is not None else {}
        if self._accident is not None:
            self._accident.removed = measure.gone  # type: ignore[attr-defined]
        self._tls = [p.tls_id for p in plans]
        self._yellows = [p.yellows for p in plans]
        self._greens = [len(p.greens) for p in plans]
        self._green_of_state = [{g: i for i, g in enumerate(p.greens)} for p in plans]
        self._program = cfg.light_policy == "program"
        self._green = [0] * len(plans)  # the green each light shows (protocol)
        self._shown = [-1] * len(plans)  # the last green seen (program policy)
        self.switches = [0] * len(plans)
        self._dt = 1.0

    def start(self, advance: bool) -> bool:
        """Unless `advance` is False (bare runs: the net's programs, no measurement), install
        the programs; the first observation is at `begin`."""
        self.time = libsumo.simulation.getTime()
        self._dt = libsumo.simulation.getDeltaT()
        if not advance:
            return False
        if not self._program:
            self._install()
        self.measure.bind()
        if self._accident is not None:
            lanes = [ln for t in self._tls for ln in libsumo.trafficlight.getControlledLanes(t)]
            edges = dict.fromkeys(libsumo.lane.getEdgeID(ln) for ln in lanes)
            self._accident.approaches = tuple(edges)
        return True

    def _install(self) -> None:
        tl, y = libsumo.trafficlight, float(self.cfg.yellow_s)
        for tls, plan in zip(self._tls, self.cfg.plans, strict=True):
            phases = [tl.Phase(GREEN_S, g) for g in plan.greens]
            if y > 0:
                phases += [tl.Phase(y, s) for s in plan.yellow_states]
            program = tl.getAllProgramLogics(tls)[0].programID
            tl.setProgramLogic(tls, tl.Logic(program, 0, 0, phases))
            tl.setPhase(tls, 0)

    def advance(self, actions: int | bytes | Sequence[int], ticks: int) -> bool:
        """Apply one green per light (-1 = keep), run Δ s; False once the run is over."""
        cfg = self.cfg
        if self.time >= cfg.end:
            return False
        if (cfg.max_ticks is not None and ticks >= cfg.max_ticks) or (
            cfg.max_time is not None and self.time >= cfg.max_time
        ):
            self.truncated = True
            return False
        t = self.time
        if not self._program:
            self._switch(actions_of(actions, len(self._tls)), t)
        self._step_to(t + cfg.decision_interval)
        return True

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
            self.switches[i] += 1

    def _step_to(self, target: float) -> None:
        """Run SUMO to `target` (s) in one call; one step at a time while an accident is due."""
        acc, step, now = self._accident, libsumo.simulationStep, libsumo.simulation.getTime
        while self.time < target:
            nxt = target
            if acc is not None and acc.live:
                nxt = min(target, acc.arm_at) if self.time < acc.arm_at else self.time + self._dt
            step(nxt)
            self.time = now()
            if acc is not None and acc.live:
                acc(self.time)

    def weather(self, t: float) -> bool:
        return _weather(self.cfg, t, self.cfg.begin)

    def shown(self) -> list[int]:
        """The green each light shows; under the net's programs the green seen (-1: none), its
        changes between ticks counted as switches."""
        if not self._program:
            return self._green
        state = libsumo.trafficlight.getRedYellowGreenState
        phase = [
            g.get(state(tls), -1) for g, tls in zip(self._green_of_state, self._tls, strict=True)
        ]
        for i, p in enumerate(phase):  # switches: changes of the green seen at ticks
            if p >= 0:
                if 0 <= self._shown[i] != p:
                    self.switches[i] += 1
                self._shown[i] = p
        return phase

    def run_to_end(self, beat: Callable[[], None] | None = None) -> int:
        """Bare: the net's programs, no measurement, to `end` in Δ-second calls (`beat` after
        each: the relay floor); the number of SUMO steps."""
        cfg, step, now = self.cfg, libsumo.simulationStep, libsumo.simulation.getTime
        t = self.time
        while t < cfg.end:
            step(min(t + cfg.decision_interval, cfg.end))
            t = now()
            if beat is not None:
                beat()
        self.time = t
        return round((t - cfg.begin) / self._dt)


class SumoRLLights:
    """sumo-rl 1.4.5's light driving (sumo_bridge.env.sumorl): per light its TrafficSignal's state
    (green_phase, is_yellow, time_since_last_phase_change, next_action_time), its program of
    greens (60 s) and pair yellows installed at start, states set with setRedYellowGreenState.

    A decision at t sets each light's next green when it differs and the light has shown its
    green for yellow + min green s (the yellow at once), else re-sets its green; SUMO then runs to
    t + Δ, the yellows turning green after Y s (sumo-rl's per-second update, in two calls: t + Y,
    t + Δ; with Y = 0 a light stays in its yellow, as sumo-rl's does). `fixed` plans: the net's
    programs run, nothing is set (sumo-rl's fixed_ts). The run ends once t >= end.
    """

    def __init__(self, cfg: RunConfig, measure):
        self.cfg = cfg
        self.time = cfg.begin
        self.truncated = False
        self.events: dict[str, object] = {}
        self.plans = cfg.plans
        n = len(self.plans)
        self.switches = [0] * n
        self.green = [0] * n
        self.since = [0] * n
        self._yellow = [False] * n
        self._fixed = bool(self.plans[0].fixed)
        self.measure = measure
        measure.lights = self  # the measurement reads green and since

    def start(self, advance: bool) -> bool:
        tl = libsumo.trafficlight
        self.time = libsumo.simulation.getTime()
        if not advance:
            return False
        ids = list(tl.getIDList())
        order = [p.tls_id for p in self.plans]
        if ids != order:
            raise ValueError(f"sumo-rl plans: lights {order} differ from the net's {ids}")
        y = float(self.cfg.yellow_s)
        for p in self.plans:
            logic = tl.getAllProgramLogics(p.tls_id)[0]
            states = [ph.state for ph in logic.phases]
            lanes = tuple(dict.fromkeys(tl.getControlledLanes(p.tls_id)))
            greens = states[: len(states) // 2] if p.fixed else sumo_rl_greens(states)
            if tuple(greens) != p.greens or lanes != p.lanes:
                raise ValueError(f"light {p.tls_id!r}: the running net's greens or lanes differ "
                                 "from the plan read from the net file")  # fmt: skip
            if p.fixed:
                continue
            phases = [tl.Phase(60, g) for g in p.greens]
            phases += [tl.Phase(y, s) for s in p.yellow_states]
            logic.type = 0
            logic.phases = phases
            tl.setProgramLogic(p.tls_id, logic)
            tl.setRedYellowGreenState(p.tls_id, p.greens[0])
        self.measure.bind()
        return True

    def advance(self, actions: int | bytes | Sequence[int], ticks: int) -> bool:
        cfg = self.cfg
        if self.time >= cfg.end:
            return False
        if (cfg.max_ticks is not None and ticks >= cfg.max_ticks) or (
            cfg.max_time is not None and self.time >= cfg.max_time
        ):
            self.truncated = True
            return False
        t, delta, y = self.time, cfg.decision_interval, int(cfg.yellow_s)
        step, now = libsumo.simulationStep, libsumo.simulation.getTime
        if self._fixed:
            step(t + delta)
            self.time = now()
            return True
        set_state = libsumo.trafficlight.setRedYellowGreenState
        codes = actions_of(actions, len(self.plans))
        for i, (p, a) in enumerate(zip(self.plans, codes, strict=True)):
            if a == LEAVE_LIGHT:
                a = self.green[i]
            if not 0 <= a < len(p.greens):
                raise ValueError(f"actions[{i}]: light {p.tls_id!r} has no green {a}")
            if a == self.green[i] or self.since[i] < y + p.min_green:
                set_state(p.tls_id, p.greens[self.green[i]])
            else:
                set_state(p.tls_id, p.yellow_states[yellow_index(self.green[i], a, len(p.greens))])
                self.green[i] = a
                self._yellow[i] = True
                self.since[i] = 0
                self.switches[i] += 1
        if y > 0 and any(self._yellow):  # sumo-rl: green once time_since == yellow_time
            step(t + y)
            for i, p in enumerate(self.plans):
                if self._yellow[i] and self.since[i] == 0:
                    set_state(p.tls_id, p.greens[self.green[i]])
                    self._yellow[i] = False
        step(t + delta)
        self.time = now()
        self.since = [s + delta for s in self.since]
        return True

    def weather(self, t: float) -> bool:
        return _weather(self.cfg, t, self.cfg.begin)

    def shown(self) -> list[int]:
        return self.green

    def run_to_end(self, beat: Callable[[], None] | None = None) -> int:
        raise ValueError("sumo-rl runs are stepped by their environment, not run bare")
