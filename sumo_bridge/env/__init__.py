"""Gymnasium and PettingZoo environments over the bridge's worker pool (docs/env.md).

    parallel_env(name=None, disturbances="S0", **options) -> PettingZoo ParallelEnv
    env(...) -> the AEC form;  gym_env(...) -> a Gymnasium Env (one light; or all lights jointly)
    gymnasium.make("aifjax-traffic/<map>-v0", **options): RESCO's eight maps

`name`: "resco/<map>" (RESCO's eight maps), "paper" (the paper's junction,
sumo_bridge.env.junction), any scenario file; or `net_file` and `route_file` (a user's, with
sumo-rl's conventions: sumo_bridge.env.sumorl). Options keep sumo-rl 1.4.5's names
(sumo_bridge.env.options.EnvOptions).

Internal interface (for code built on these environments, e.g. a vectorised form):
- A simulation is a run of a `SumoPool` row (sumo_bridge.pool): `Episode` (sumo_bridge.env.episode)
  owns a one-worker pool; `pool.start([seed], detection_m=D)` starts the run in the worker (a child
  forked for it) and returns the first decision's `TickBatch` at `begin`; `pool.tick(codes)`, codes
  (B, L) int32 = one green (action index) per light, is one round trip: the worker applies RESCO's
  yellow then the greens, runs Δ s of SUMO and sends one packed record. A row of END_RUN codes
  (sumo_bridge.wire) ends a run early (a reset); after the decision at `end` one more tick (-1)
  finishes it. `pool.launch(row, seed)` starts the next run in a free row (autoreset).
  In sumo-rl mode the pool is `sumo_bridge.env.sumorl.SumoRLPool` (sumo-rl's phases, stepping and
  measures in the worker; its batch is `SumoRLBatch`).
- Per tick the batch holds, per row b, light l, lane n (padded; `pool.plans[l]` has the real
  lanes): count, halting, queue, approach, wait, speed, bus, heavy, co2, idle (B, L, N),
  out_queue (B, L, K), phase (B, L) the green shown, time, tick, weather (B,).
- `Episode._ticks` cuts a row into one `LightTick` per light (sumo_bridge.env.ticks: the light's own
  lanes, its `LightInfo`, green and seconds since its last switch), after the sensor channel
  (sumo_bridge.env.sensing) when the disturbances are noisy. Observation functions are
  `fn(tick) -> np.ndarray`, rewards `fn(tick, prev_tick) -> float` (sumo_bridge.env.functions).
"""

from __future__ import annotations

from typing import Any

from sumo_bridge.env.gym import NAMESPACE, SumoGymEnv, register_maps
from sumo_bridge.env.options import EnvError, EnvOptions, make_options
from sumo_bridge.env.parallel import SumoParallelEnv
from sumo_bridge.env.ticks import LightInfo, LightTick, SumoRLTick
from sumo_bridge.env.vector import SumoVectorEnv, SumoVectorParallelEnv, vector_env


def parallel_env(name: str | None = None, disturbances: str = "S0", **options: Any):
    """A PettingZoo ParallelEnv over one simulation: one agent per controlled light.

    `name`: a scenario ("resco/cologne8", ...) or None with `net_file` and `route_file`;
    `disturbances`: "S0" (RESCO's clean detectors) to "S4" (the paper's noisy sensing, weather,
    occlusion, the accident). Options: sumo-rl's (delta_time, yellow_time, min_green, max_green,
    begin_time, num_seconds, reward_fn, observation_fn, sumo_seed, time_to_teleport,
    max_depart_delay, waiting_time_memory, additional_sumo_cmd, sumo_warnings, fixed_ts, ...)
    and the project's (conventions, detection_m, padded, observation_space, timeout_s).
    """
    return SumoParallelEnv(make_options(name, disturbances, dict(options)))


def env(name: str | None = None, disturbances: str = "S0", **options: Any):
    """The AEC form of `parallel_env` (PettingZoo's parallel_to_aec), as `sumo_rl.env`."""
    from pettingzoo.utils.conversions import parallel_to_aec

    return parallel_to_aec(parallel_env(name, disturbances, **options))


def gym_env(name: str | None = None, disturbances: str = "S0", **options: Any) -> SumoGymEnv:
    """A Gymnasium Env: one light's own spaces, or every light jointly (sumo_bridge.env.gym)."""
    return SumoGymEnv(make_options(name, disturbances, dict(options)))


register_maps()  # the Gymnasium ids NAMESPACE/<map>-v0


__all__ = [
    "NAMESPACE",
    "EnvError",
    "EnvOptions",
    "LightInfo",
    "LightTick",
    "SumoGymEnv",
    "SumoParallelEnv",
    "SumoRLTick",
    "SumoVectorEnv",
    "SumoVectorParallelEnv",
    "env",
    "gym_env",
    "parallel_env",
    "vector_env",
]
