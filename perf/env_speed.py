"""Environment speed: sumo-rl 1.4.5 against `sumo_bridge.env`, the same random actions, same cores.

One measurement = `steps` decisions of every simulation after its first reset (a simulation that
ends is reset and goes on; that time counts), uniform random actions over each agent's own action
space from a seeded numpy generator. Figures: env steps/s (decisions of one simulation per second,
summed over the simulations) and agent-steps/s (times the lights each decides).

- sumo-rl in its fastest form found here: libsumo (`LIBSUMO_AS_TRACI=1`), its multi-agent
  `SumoEnvironment` called directly (the PettingZoo wrappers only add Python), no CSV, no info
  metrics (`add_system_info=False`, `add_per_agent_info=False`), no warnings; one process, and P
  independent spawned processes started together after their resets (plain multiprocessing: no
  vector wrapper's synchronisation, so an upper bound on AsyncVectorEnv or SuperSuit).
- This environment: `parallel_env` (one simulation) and `vector_env(num_envs=N)` (N simulations
  in the pool's workers, stepped in lockstep).

Both run the same files, begin and decision interval (RESCO's hour: 360 decisions of 10 s,
yellow 3 s) from the project's scenario `resco/<map>`.
"""

from __future__ import annotations

import multiprocessing as mp
import os
import time
from dataclasses import dataclass
from typing import Any

import numpy as np

from sumo_bridge import load_scenario
from sumo_bridge.scenario import SCENARIO_DIR

MAP_DIR = SCENARIO_DIR / "resco"


@dataclass(frozen=True)
class Speed:
    """One measurement."""

    label: str  # "sumo-rl x1", "env x8", ...
    map: str
    sims: int  # simulations stepped at once
    agents: int  # lights deciding in each simulation
    steps: int  # env steps done, over all simulations
    wall_s: float

    @property
    def steps_per_s(self) -> float:
        return self.steps / self.wall_s

    @property
    def agent_steps_per_s(self) -> float:
        return self.steps * self.agents / self.wall_s


def _scenario(map_name: str):
    path = MAP_DIR / f"{map_name}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in MAP_DIR.glob("*.toml")))
        raise ValueError(f"unknown map {map_name!r}; known maps: {known}")
    return load_scenario(path)


def sumo_rl_kwargs(map_name: str) -> dict[str, Any]:
    """sumo-rl's `SumoEnvironment` arguments for the map's files and RESCO's hour."""
    sc = _scenario(map_name)
    files = sc.network
    sim = sc.simulation
    return dict(
        net_file=files.net_file, route_file=",".join(files.route_files),
        begin_time=int(sim.begin), num_seconds=int(sim.end - sim.begin),
        delta_time=int(sim.decision_interval), yellow_time=int(sc.signals.yellow_s),
        time_to_teleport=-1, add_system_info=False, add_per_agent_info=False,
        sumo_warnings=False, use_gui=False,
    )  # fmt: skip


def _sumo_rl_process(kwargs, steps, seed, barrier, results) -> None:
    try:
        results.put(_sumo_rl_run(kwargs, steps, seed, barrier))
    except BaseException as err:  # the parent names it (a dead child would leave it waiting)
        barrier.abort()
        results.put(f"{type(err).__name__}: {err}")


def _sumo_rl_run(kwargs, steps, seed, barrier) -> tuple[int, float, float]:
    os.environ["LIBSUMO_AS_TRACI"] = "1"  # before sumo_rl imports traci
    from sumo_rl import SumoEnvironment

    env = SumoEnvironment(**kwargs, sumo_seed=seed)
    rng = np.random.default_rng(seed)
    env.reset()
    agents = list(env.ts_ids)
    sizes = [env.action_spaces(a).n for a in agents]
    barrier.wait()
    t0 = time.monotonic()
    for _ in range(steps):
        actions = {a: int(rng.integers(n)) for a, n in zip(agents, sizes, strict=True)}
        *_, dones, _info = env.step(actions)
        if dones["__all__"]:
            env.reset()
    t1 = time.monotonic()
    env.close()
    return len(agents), t0, t1


def sumo_rl_speed(map_name: str, processes: int, steps: int, seed: int = 1) -> Speed:
    """sumo-rl on libsumo in `processes` spawned processes (one simulation each)."""
    ctx = mp.get_context("spawn")
    barrier, results = ctx.Barrier(processes), ctx.Queue()
    kwargs = sumo_rl_kwargs(map_name)
    procs = [ctx.Process(target=_sumo_rl_process, args=(kwargs, steps, seed + i, barrier, results))
             for i in range(processes)]  # fmt: skip
    for p in procs:
        p.start()
    try:
        out = [results.get(timeout=1800) for _ in procs]
    except BaseException:  # Ctrl-C or a time-out: no process left behind
        for p in procs:
            p.kill()
        raise
    for p in procs:
        p.join(timeout=60)
        if p.is_alive():
            p.kill()
    errors = [o for o in out if isinstance(o, str)]
    if errors:
        raise RuntimeError(f"sumo-rl failed on {map_name}: {errors[0]}")
    wall = max(o[2] for o in out) - min(o[1] for o in out)
    return Speed(f"sumo-rl x{processes}", map_name, processes, out[0][0], steps * processes, wall)


def env_speed(map_name: str, num_envs: int, steps: int, seed: int = 1) -> Speed:
    """This environment: `parallel_env` for one simulation, `vector_env` for more."""
    from sumo_bridge.env import parallel_env, vector_env

    rng = np.random.default_rng(seed)
    if num_envs == 1:
        env = parallel_env(f"resco/{map_name}", timeout_s=600)
        try:
            env.reset(seed=seed)
            agents = list(env.possible_agents)
            sizes = [env.action_space(a).n for a in agents]
            t0 = time.monotonic()
            for _ in range(steps):
                actions = {a: int(rng.integers(n)) for a, n in zip(agents, sizes, strict=True)}
                env.step(actions)
                if not env.agents:
                    env.reset()
            wall = time.monotonic() - t0
        finally:
            env.close()
        return Speed("env x1", map_name, 1, len(agents), steps, wall)
    venv = vector_env(f"resco/{map_name}", num_envs=num_envs, multi_agent=True, timeout_s=600)
    try:
        venv.reset(seed=seed)
        agents, sizes = venv.possible_agents, venv.action_sizes  # (L,) each light's greens
        t0 = time.monotonic()
        for _ in range(steps):
            a = (rng.random((num_envs, len(sizes))) * sizes).astype(np.int64)
            venv.step({x: a[:, i] for i, x in enumerate(agents)})
        wall = time.monotonic() - t0
    finally:
        venv.close()
    return Speed(f"env x{num_envs}", map_name, num_envs, len(sizes), steps * num_envs, wall)


def table(rows: list[Speed]) -> list[str]:
    """Lines of the results table, each row's ratio against sumo-rl's best on its map."""
    best = {}
    for r in rows:
        if r.label.startswith("sumo-rl"):
            best[r.map] = max(best.get(r.map, 0.0), r.steps_per_s)
    lines = [f"{'map':<12} {'run':<12} {'agents':>6} {'env steps/s':>12} {'agent-steps/s':>14} "
             f"{'vs sumo-rl best':>15}"]  # fmt: skip
    for r in rows:
        ratio = r.steps_per_s / best[r.map] if r.map in best else float("nan")
        lines.append(f"{r.map:<12} {r.label:<12} {r.agents:>6} {r.steps_per_s:>12.1f} "
                     f"{r.agent_steps_per_s:>14.1f} {ratio:>14.2f}x")  # fmt: skip
    return lines


def min_ratio(rows: list[Speed]) -> float:
    """The worst map's best vectorised ratio against sumo-rl's best on that map."""
    ratios = []
    for m in dict.fromkeys(r.map for r in rows):
        ref = max(r.steps_per_s for r in rows if r.map == m and r.label.startswith("sumo-rl"))
        ours = max(r.steps_per_s for r in rows if r.map == m and r.label.startswith("env"))
        ratios.append(ours / ref)
    return min(ratios)
