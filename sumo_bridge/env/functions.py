"""Observation and reward functions of one light (numpy; sumo_bridge.env.ticks says what they see).

Observations (float32):
- "sumo-rl": [green one-hot (P), min-green flag, lane densities (N), lane queues (N)]. In sumo-rl
  mode exactly sumo-rl 1.4.5's (density = vehicles / (length / (2.5 m + mean vehicle length)),
  queue = halting vehicles likewise, each clipped to 1); in the default mode the project's measures
  within the detection distance: density = detected vehicles / capacity, queue = RESCO's queue /
  capacity, capacity = the observed stretch / (2.5 m + 5 m).
- "drq": RESCO's drq_norm (N, 5), one row per lane: [1 if the row index is the green's index,
  approach / 28, wait / 28, queue / 28, speed sum / 20 / 28] (RESCO.md 8).
- "mplight": [green index, per green the pressure of its phase pair: the queue on its inbound
  lanes minus the outbound lanes' queue as their owners measure it] (RESCO.md 6, per green
  rather than per movement: the plans hold the pairs' lane sets).
Rewards (float, `fn(tick, prev)`: prev is the light's previous decision, None before any):
- "diff-waiting-time": the fall of the summed waiting time / 100 since the previous decision
  (sumo-rl's accumulated waiting times in sumo-rl mode, RESCO's waits in the default mode).
- "average-speed": mean over the vehicles of speed / speed limit (1 with no vehicle); sumo-rl
  mode: each vehicle's allowed speed; default mode: its lane's speed limit.
- "queue": minus the halting vehicles (sumo-rl mode) or RESCO's queue (default mode).
- "pressure": vehicles on the outbound lanes minus those on the inbound lanes (sumo-rl mode);
  the outbound lanes' RESCO queue minus the inbound lanes' (default mode, RESCO's MPLight form).
- "wait_norm": RESCO's clip(-sum of waits / 224, -4, 4) (default mode only).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from sumo_bridge.env.ticks import MIN_GAP, LightInfo, LightTick, SumoRLTick

DRQ_NORM, SPEED_NORM = 28.0, 20.0  # RESCO's drq_norm divisors
WAIT_NORM, WAIT_CLIP = 224.0, 4.0  # RESCO's wait_norm
Tick = LightTick | SumoRLTick


def _one_hot(tick: Tick) -> np.ndarray:
    out = np.zeros(tick.info.num_greens, np.float64)
    out[tick.green] = 1.0
    return out


def _min_green(tick: Tick) -> float:
    info = tick.info
    return 0.0 if tick.since_switch < info.min_green + info.yellow else 1.0


def sumo_rl_obs(tick: Tick) -> np.ndarray:
    """(P + 1 + 2 N,) sumo-rl's default observation (module doc)."""
    if isinstance(tick, SumoRLTick):
        per = tick.lane_length / (MIN_GAP + tick.vehicle_length)  # vehicles the lane holds
        density = np.minimum(1.0, tick.vehicles / per)
        queue = np.minimum(1.0, tick.halting / per)
    else:
        cap = tick.info.capacity
        density = np.minimum(1.0, tick.count / cap)
        queue = np.minimum(1.0, tick.queue / cap)
    parts = (_one_hot(tick), [_min_green(tick)], density, queue)
    return np.concatenate(parts).astype(np.float32)


def _default_only(tick: Tick, what: str) -> LightTick:
    if not isinstance(tick, LightTick):
        raise ValueError(
            f"{what} needs RESCO's measures: it is a default-mode function, not one of sumo-rl "
            f"mode (sumo-rl's observations and rewards are 'sumo-rl', 'diff-waiting-time', "
            f"'average-speed', 'queue', 'pressure')"
        )
    return tick


def drq_obs(tick: Tick) -> np.ndarray:
    """(N, 5) RESCO's drq_norm."""
    t = _default_only(tick, "observation 'drq'")
    n = len(t.info.lanes)
    cols = (
        (np.arange(n) == t.green).astype(np.float64),
        t.approach / DRQ_NORM,
        t.wait / DRQ_NORM,
        t.queue / DRQ_NORM,
        t.speed / SPEED_NORM / DRQ_NORM,
    )
    return np.stack(cols, axis=-1).astype(np.float32)


def mplight_obs(tick: Tick) -> np.ndarray:
    """(1 + P,) [green index, per green its pair's pressure]."""
    t = _default_only(tick, "observation 'mplight'")
    info = t.info
    pressure = info.inbound @ t.queue - info.outbound @ t.out_queue
    return np.concatenate([[float(t.green)], pressure]).astype(np.float32)


def diff_waiting_time(tick: Tick, prev: Tick | None) -> float:
    def total(t: Tick | None) -> float:
        if t is None:
            return 0.0
        return float(sum(t.acc_wait if isinstance(t, SumoRLTick) else t.wait)) / 100.0

    return total(prev) - total(tick)


def average_speed(tick: Tick, prev: Tick | None) -> float:
    if isinstance(tick, SumoRLTick):
        n = int(tick.vehicles.sum())
        return 1.0 if n == 0 else float(tick.speed_ratio.sum()) / n
    n = int(tick.count.sum())
    return 1.0 if n == 0 else float((tick.speed / tick.info.speed_limit).sum()) / n


def queue_reward(tick: Tick, prev: Tick | None) -> float:
    if isinstance(tick, SumoRLTick):
        return -float(tick.halting.sum())
    return -float(tick.queue.sum())


def pressure_reward(tick: Tick, prev: Tick | None) -> float:
    if isinstance(tick, SumoRLTick):
        return float(tick.out_vehicles - int(tick.vehicles.sum()))
    return float(tick.out_queue.sum() - tick.queue.sum())


def wait_norm(tick: Tick, prev: Tick | None) -> float:
    t = _default_only(tick, "reward 'wait_norm'")
    w = np.float32(-np.sum(t.wait.astype(np.float32)) / np.float32(WAIT_NORM))
    return float(np.clip(w, -WAIT_CLIP, WAIT_CLIP))


OBSERVATIONS: dict[str, Callable[[Tick], np.ndarray]] = {
    "sumo-rl": sumo_rl_obs,
    "drq": drq_obs,
    "mplight": mplight_obs,
}
REWARDS: dict[str, Callable[[Tick, Tick | None], float]] = {
    "diff-waiting-time": diff_waiting_time,
    "average-speed": average_speed,
    "queue": queue_reward,
    "pressure": pressure_reward,
    "wait_norm": wait_norm,
}
SUMO_RL_ONLY_DEFAULT = ("drq", "mplight", "wait_norm")  # the functions sumo-rl mode cannot give


def observation_bounds(name: str, info: LightInfo) -> tuple[Any, Any, tuple[int, ...]]:
    """(low, high, shape) of a named observation's Box."""
    p, n = info.num_greens, len(info.lanes)
    if name == "sumo-rl":
        return 0.0, 1.0, (p + 1 + 2 * n,)
    if name == "drq":
        return 0.0, np.inf, (n, 5)
    if name == "mplight":
        return -np.inf, np.inf, (1 + p,)
    raise KeyError(name)
