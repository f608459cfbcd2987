"""One environment's simulation: a one-worker pool, reset(seed) and step(actions) as per-light
ticks (sumo_bridge.env.ticks), the agents' static facts, the end of an episode and its errors.

An episode is one pool run: `reset(seed)` starts it (SUMO's seed = seed; an unfinished run is
ended first with the END_RUN code, sumo_bridge.wire), each `step` is one round trip (one int32
green per light down, one packed record up). After the last decision the run is finished at once
(its last, empty tick), so the worker is free for the next reset. A worker that dies is replaced
and the run replayed once by the pool; a second failure raises EnvError naming it.
"""

from __future__ import annotations

import os
from collections.abc import Sequence
from typing import Any

import numpy as np

from sumo_bridge.env.junction import green_of, junction_info, junction_tick
from sumo_bridge.env.options import EnvError, EnvOptions, lane_facts, net_file_of, scenario_of
from sumo_bridge.env.ticks import MIN_GAP, VEHICLE_LENGTH, LightInfo, LightTick, SumoRLTick
from sumo_bridge.pool import SumoPool
from sumo_bridge.types import LEAVE_LIGHT, RunFailure
from sumo_bridge.wire import END_RUN

_LANE_FIELDS = ("count", "halting", "queue", "approach", "wait", "speed", "bus", "heavy", "co2",
                "idle")  # fmt: skip


class Episode:
    """The simulation behind one environment (module doc)."""

    def __init__(self, opts: EnvOptions):
        self.opts = opts
        self.scenario = scenario_of(opts)
        self.junction = self.scenario.signals is None
        self.sumo_rl = opts.mode == "sumo-rl"
        self.end = float(self.scenario.simulation.end)
        if self.junction:
            self.pool = SumoPool(self.scenario, workers=1, timeout_s=opts.timeout_s,
                                 trip_outputs=False, max_time=self.end)  # fmt: skip
            self.infos = (junction_info(self.scenario, self.pool.files.net_file, opts),)
            self.action_phases = tuple(self.scenario.signal.action_phases)
        elif self.sumo_rl:
            from sumo_bridge.env.sumorl import SumoRLPool, light_infos

            self.pool: SumoPool = SumoRLPool(self.scenario, opts)
            self.infos = light_infos(self.pool.plans, opts, float(self.scenario.signals.yellow_s))
        else:
            self.pool = SumoPool(self.scenario, workers=1, timeout_s=opts.timeout_s,
                                 trip_outputs=False)  # fmt: skip
            self.infos = _project_infos(self.pool.plans, self.scenario, opts)
        self.agents = tuple(info.tls_id for info in self.infos)
        self.delta = float(self.scenario.simulation.decision_interval)
        self.sensing = None
        if not self.sumo_rl and self.scenario.disturbances.noise:
            from sumo_bridge.env.sensing import JunctionSensing, Sensing  # JAX, here only

            self.sensing = (JunctionSensing(self.scenario) if self.junction
                            else Sensing(self.scenario, len(self.agents)))  # fmt: skip
        self.seed: int | None = None
        self.live = False  # a run is in the worker
        self.over = True  # the episode has ended (or never started)
        self.time = 0.0
        self._green = np.zeros(len(self.agents), np.int64)
        self._since = np.zeros(len(self.agents))

    # -- lifecycle -------------------------------------------------------------------------

    def reset(self, seed: int) -> list[LightTick | SumoRLTick]:
        self._finish()
        start: dict[str, Any] = {}
        if self.junction:
            start = {"initial_phase": None} if self.opts.fixed_ts else {}
        elif not self.sumo_rl:
            start = {"detection_m": self.opts.detection_m}
            if self.opts.fixed_ts:
                start["light_policy"] = "program"
        self.seed = int(seed)
        batch = self._checked(self.pool.start([self.seed], **start))
        self.live, self.over = True, False
        self._green[:] = 0
        self._since[:] = 0.0
        return self._ticks(batch, first=True)

    def step(self, actions: Sequence[int]) -> tuple[list[LightTick | SumoRLTick], bool]:
        """Apply one green per light and run to the next decision: (ticks, episode over)."""
        if self.over:
            raise EnvError("step() after the episode ended (or before reset()); call reset()")
        codes = np.asarray(actions, np.int64).reshape(1, -1)
        if self.junction:
            codes = np.asarray(self.action_phases, np.int64)[codes]
        if self.opts.fixed_ts:
            codes = np.full_like(codes, LEAVE_LIGHT)
        batch = self._checked(self.pool.tick(codes.astype(np.int32)))
        ticks = self._ticks(batch, first=False)
        if self.time >= self.end - 1e-9 or not self.live:
            self.over = True
            self._finish()
        return ticks, self.over

    def close(self) -> None:
        self.live = self.over = False
        self.pool.close()

    def _finish(self) -> None:
        """End the worker's run (its last empty tick, or END_RUN before the end)."""
        if not self.live:
            return
        self.live = False
        self.over = True
        code = LEAVE_LIGHT if self.time >= self.end - 1e-9 else END_RUN
        batch = self.pool.tick(np.full((1, len(self.agents)), code, np.int32))
        if not batch.done[0]:
            raise EnvError(f"{self._where()}: the worker's run did not end when asked")

    def _where(self) -> str:
        return f"{self.scenario.label} seed {self.seed}"

    def _checked(self, batch: Any) -> Any:
        if bool(batch.done[0]):
            self.live = False
            self.over = True
            result = self.pool.result(0)
            if isinstance(result, RunFailure):
                raise EnvError(f"{self._where()}: the simulation failed twice (its worker died "
                               f"or raised): {result.error}")  # fmt: skip
            if self.junction and batch.tick[0] > 0:  # its network emptied: the episode is over
                return batch
            raise EnvError(f"{self._where()}: the run ended before the episode's end "
                           f"({self.end} s)")  # fmt: skip
        return batch

    # -- ticks -----------------------------------------------------------------------------

    def _ticks(self, batch: Any, first: bool) -> list[LightTick | SumoRLTick]:
        self.time = float(batch.time[0])
        if self.sumo_rl:
            from sumo_bridge.env.sumorl import sumo_rl_ticks

            return sumo_rl_ticks(batch, self.infos)
        if self.junction:
            return [self._junction_tick(batch, first)]
        phase = batch.phase[0]
        changed = (phase != self._green) & ~first
        self._since = np.where(changed, self.delta, self._since + (0.0 if first else self.delta))
        self._green = np.where(phase >= 0, phase, self._green)
        fields = {f: getattr(batch, f)[0] for f in (*_LANE_FIELDS, "out_queue")}
        if self.sensing is not None:
            fields["phase"], fields["weather"] = phase, batch.weather[0]
            fields.update(self.sensing(self.seed or 0, int(batch.tick[0]), fields))
        out = []
        for light, info in enumerate(self.infos):
            n, k = len(info.lanes), len(info.out_lanes)
            lanes = {f: np.asarray(fields[f][light, :n]) for f in _LANE_FIELDS}
            out.append(LightTick(info=info, time=self.time, green=int(self._green[light]),
                                 since_switch=float(self._since[light]),
                                 out_queue=np.asarray(fields["out_queue"][light, :k]),
                                 **lanes))  # fmt: skip
        return out

    def _junction_tick(self, batch: Any, first: bool) -> LightTick:
        green = green_of(int(batch.phase[0, 0]), self.action_phases, int(self._green[0]))
        since = 0.0 if first else (self.delta if green != self._green[0] else
                                   self._since[0] + self.delta)  # fmt: skip
        self._green[0], self._since[0] = green, since
        count = self.sensing(self.seed or 0, batch) if self.sensing is not None else None
        return junction_tick(batch, self.infos[0], green, float(since), count)


def _project_infos(plans: Any, scenario: Any, opts: EnvOptions) -> tuple[LightInfo, ...]:
    facts = lane_facts(net_file_of(scenario))
    yellow = float(scenario.signals.yellow_s)
    infos = []
    for p in plans:
        missing = [ln for ln in p.lanes if ln not in facts]
        if missing:
            raise EnvError(f"light {p.tls_id!r}: lanes {missing} are not in the net file")
        length = np.array([facts[ln][0] for ln in p.lanes])
        stretch = np.minimum(length, opts.detection_m)
        infos.append(LightInfo(
            tls_id=p.tls_id, greens=tuple(p.greens), lanes=tuple(p.lanes),
            out_lanes=tuple(p.out_lanes), inbound=np.asarray(p.inbound),
            outbound=np.asarray(p.outbound),
            capacity=np.maximum(stretch / (MIN_GAP + VEHICLE_LENGTH), 1.0),
            speed_limit=np.array([max(facts[ln][1], 1e-9) for ln in p.lanes]),
            min_green=float(opts.min_green), yellow=yellow,
        ))  # fmt: skip
    return tuple(infos)


def fresh_seed() -> int:
    """A seed from the OS (sumo_seed='random')."""
    return int.from_bytes(os.urandom(4), "little") & 0x7FFFFFFF
