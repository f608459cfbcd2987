"""sumo-rl 1.4.5's conventions, for a user moving over from `sumo_rl.parallel_env` (its keyword
arguments, its phases, stepping, SUMO options, observation and rewards), run in the pool's worker
(sumo_bridge.lights.SumoRLLights, sumo_bridge.measure.SumoRLMeasure).

sumo-rl's quirks, each kept so that observations and rewards equal its own (and named here):
- QUIRK_LIGHTS_ALL: every traffic light of the net is an agent, in SUMO's id order.
- QUIRK_GREENS: a light's greens are its first program's phases without 'y' that are not all
  red (duplicates kept); a yellow is made for every ordered pair, even one that changes no link.
- QUIRK_MIN_GREEN: an action is ignored (the green re-set) until the light has shown its green
  for yellow_time + min_green s; the first green counts from the episode's start.
- QUIRK_ZERO_YELLOW: with yellow_time = 0 a switched light stays in its yellow state until the
  next decision sets a state.
- QUIRK_FIRST_DIFF: no reward is computed at reset, so the first diff-waiting-time is
  0 - W(first step), not W(reset) - W(first step).
- QUIRK_WAIT_BOOK: the accumulated waiting time of a vehicle is split over the lanes it was seen
  on (one dict over all lights, never pruned), updated at every decision from the reset on
  (sumo-rl's per-agent info does it; with add_per_agent_info=False from the first step).
- QUIRK_MAX_GREEN: max_green is accepted and ignored.
- QUIRK_OPTIONS: SUMO runs with --max-depart-delay, --waiting-time-memory 1000 and
  --time-to-teleport -1 by default, as sumo-rl starts it.
- QUIRK_FIXED_TS: with fixed_ts the net's programs run, a light has len(program) // 2 "greens",
  its green stays 0 and its time since the last change stays 0.
- QUIRK_DONE: the episode ends once the time reaches begin_time + num_seconds (truncation, no
  termination).
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

import numpy as np

from sumo_bridge.env.options import EnvError, EnvOptions, net_file_of
from sumo_bridge.env.ticks import LightInfo, SumoRLTick
from sumo_bridge.layouts import SumoRLLayout, SumoRLPlan, sumo_rl_greens, sumo_rl_yellows
from sumo_bridge.lights import SUMO_RL
from sumo_bridge.pool import SumoPool
from sumo_bridge.scenario import Scenario
from sumo_bridge.signals import read_net_lights
from sumo_bridge.types import RunConfig

WAIT_REWARDS = ("diff-waiting-time",)
SPEED_REWARDS = ("average-speed",)


def sumo_rl_plans(net_file: str, opts: EnvOptions) -> tuple[SumoRLPlan, ...]:
    """Every light of the net as sumo-rl builds its TrafficSignal (QUIRK_LIGHTS_ALL, _GREENS)."""
    lights = read_net_lights(net_file)
    custom = callable(opts.reward_fn)
    plans = []
    for tls in sorted(lights, key=str.encode):
        light = lights[tls]
        states = [s for s, _ in light.phases]
        greens = states[: len(states) // 2] if opts.fixed_ts else sumo_rl_greens(states)
        if not greens:
            raise EnvError(f"light {tls!r} of {net_file}: its program has no green phase")
        lanes = tuple(dict.fromkeys(i for _, i, _ in light.links))
        out_lanes = tuple(dict.fromkeys(o for _, _, o in light.links))
        plans.append(SumoRLPlan(
            tls_id=tls, greens=tuple(greens),
            yellow_states=() if opts.fixed_ts else tuple(sumo_rl_yellows(greens)),
            lanes=lanes, out_lanes=out_lanes, min_green=int(opts.min_green),
            wait=custom or opts.reward_fn in WAIT_REWARDS,
            speed=custom or opts.reward_fn in SPEED_REWARDS, fixed=bool(opts.fixed_ts),
            wait_from_reset=bool(opts.add_per_agent_info),
        ))  # fmt: skip
    return tuple(plans)


def sumo_options(opts: EnvOptions) -> tuple[str, ...]:
    """sumo-rl's SUMO options beyond the bridge's (QUIRK_OPTIONS)."""
    out = ["--max-depart-delay", str(opts.max_depart_delay),
           "--waiting-time-memory", str(opts.waiting_time_memory)]  # fmt: skip
    if opts.additional_sumo_cmd:
        out += opts.additional_sumo_cmd.split()
    return tuple(out)


class SumoRLPool(SumoPool):
    """A pool whose runs follow sumo-rl's conventions: its plans and batch layout
    (sumo_bridge.layouts.SumoRLLayout), light policy "sumo-rl", its SUMO options, no outputs."""

    def __init__(self, scenario: Scenario, opts: EnvOptions, workers: int = 1):
        self._opts = opts
        super().__init__(scenario, workers=workers, timeout_s=opts.timeout_s, trip_outputs=False)

    def set_scenario(self, scenario: Scenario) -> None:
        super().set_scenario(scenario)
        self.plans = sumo_rl_plans(net_file_of(scenario), self._opts)  # type: ignore[assignment]
        self.layout = SumoRLLayout(self.plans)

    def run_config(self, seed: int, **overrides: Any) -> RunConfig:
        overrides.pop("detection_m", None)
        overrides.pop("light_policy", None)
        cfg = super().run_config(seed, **overrides)
        return replace(cfg, light_policy=SUMO_RL, sumo_options=sumo_options(self._opts))


def light_infos(plans: tuple[SumoRLPlan, ...], opts: EnvOptions,
                yellow: float) -> tuple[LightInfo, ...]:  # fmt: skip
    """Each agent's static facts (capacity and speed limit are the default mode's: unused)."""
    out = []
    for p in plans:
        n, k = len(p.lanes), len(p.out_lanes)
        out.append(LightInfo(
            tls_id=p.tls_id, greens=p.greens, lanes=p.lanes, out_lanes=p.out_lanes,
            inbound=np.zeros((len(p.greens), n), np.int64), outbound=np.zeros((len(p.greens), k),
                                                                             np.int64),
            capacity=np.ones(n), speed_limit=np.ones(n), min_green=float(opts.min_green),
            yellow=yellow,
        ))  # fmt: skip
    return tuple(out)


def sumo_rl_ticks(batch: Any, infos: tuple[LightInfo, ...]) -> list[SumoRLTick]:
    """Row 0 of a SumoRLBatch as one SumoRLTick per light (its own lanes)."""
    t = float(batch.time[0])
    out = []
    for light, info in enumerate(infos):
        n = len(info.lanes)
        out.append(SumoRLTick(
            info=info, time=t, green=int(batch.green[0, light]),
            since_switch=float(batch.since[0, light]),
            vehicles=batch.vehicles[0, light, :n], halting=batch.halting[0, light, :n],
            vehicle_length=batch.vehicle_length[0, light, :n],
            lane_length=batch.lane_length[0, light, :n], acc_wait=batch.acc_wait[0, light, :n],
            speed_ratio=batch.speed_ratio[0, light, :n],
            out_vehicles=int(batch.out_vehicles[0, light]),
        ))  # fmt: skip
    return out
