"""sumo_bridge.env in sumo-rl mode against sumo-rl 1.4.5 itself: the same files, seed and actions,
every step of an episode; the largest absolute difference of observations and of each reward.

sumo-rl runs in a subprocess of its own (`python -m perf.env_equality --reference SPEC OUT`) on
libsumo (LIBSUMO_AS_TRACI=1: libsumo allows one simulation per process), with its PettingZoo
parallel_env and the given reward; the other three rewards are read there from its
TrafficSignal's own functions after each step (they only read SUMO). This environment records
the four rewards through a callable reward that applies sumo_bridge.env.functions' named ones.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import subprocess
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

REWARD_NAMES = ("diff-waiting-time", "average-speed", "queue", "pressure")


def sumo_rl_dir() -> Path:
    spec = importlib.util.find_spec("sumo_rl")  # not imported: it needs SUMO_HOME at import
    if spec is None or spec.origin is None:
        raise RuntimeError("sumo-rl is not installed (pip install '.[traffic]')")
    return Path(spec.origin).parent


def map_kwargs(name: str) -> dict[str, Any]:
    """sumo-rl's keyword arguments of a map: RESCO's cologne maps as sumo_rl.environment.resco_envs
    builds them, or sumo-rl's own single-intersection (its default 20,000 s)."""
    nets = sumo_rl_dir() / "nets"
    if name in ("cologne1", "cologne3", "cologne8"):
        d = nets / "RESCO" / name
        return dict(net_file=str(d / f"{name}.net.xml"), route_file=str(d / f"{name}.rou.xml"),
                    begin_time=25200, num_seconds=3600)  # fmt: skip
    if name == "single-intersection":
        d = nets / "single-intersection"
        net, routes = d / "single-intersection.net.xml", d / "single-intersection.rou.xml"
        return dict(net_file=str(net), route_file=str(routes), num_seconds=20000)
    raise ValueError(
        f"map: expected cologne1, cologne3, cologne8 or single-intersection, got {name!r}"
    )


@dataclass(frozen=True)
class Equality:
    """One map's comparison."""

    name: str
    steps: int  # decisions compared after the reset's observation
    agents: int
    obs_max_diff: float
    reward_max_diff: dict[str, float]  # per reward name
    ours_s: float  # wall time of this environment's steps (after its reset), all four rewards
    sumo_rl_s: float  # of sumo-rl's steps (in its subprocess), the other rewards read too

    @property
    def worst(self) -> float:
        return max(self.obs_max_diff, *self.reward_max_diff.values())


def _actions(steps: int, sizes: dict[str, int], seed: int) -> list[dict[str, int]]:
    rng = np.random.default_rng(seed)
    return [{a: int(rng.integers(n)) for a, n in sizes.items()} for _ in range(steps)]


def ours(kwargs: dict, reward: str, steps: int, seed: int, action_seed: int):
    """(observations per step, {reward: per step}, the random actions, wall s) of this
    environment."""
    from sumo_bridge.env import parallel_env
    from sumo_bridge.env.functions import REWARDS

    seen: list[dict[str, float]] = []

    def record(tick, prev):
        values = {name: REWARDS[name](tick, prev) for name in REWARD_NAMES}
        seen.append(values)
        return values[reward]

    env = parallel_env(**kwargs, sumo_seed=seed, reward_fn=record, observation_fn="sumo-rl")
    sizes = {a: int(env.action_space(a).n) for a in env.possible_agents}
    actions = _actions(steps, sizes, action_seed)
    try:
        obs, _ = env.reset(seed=seed)
        t0 = time.perf_counter()
        observations = [obs]
        rewards: dict[str, list] = {name: [] for name in REWARD_NAMES}
        for act in actions:
            if not env.agents:
                break
            seen.clear()
            obs, _, _, _, _ = env.step(act)
            observations.append(obs)
            for name in REWARD_NAMES:
                rewards[name].append({a: v[name] for a, v in zip(env.possible_agents, seen,
                                                                 strict=True)})  # fmt: skip
        wall = time.perf_counter() - t0
    finally:
        env.close()
    return observations, rewards, actions, wall


def reference(kwargs: dict, reward: str, actions: list[dict[str, int]], seed: int):
    """sumo-rl's run of the same episode, in a subprocess: (observations, rewards, wall s)."""
    import sumo

    env = dict(os.environ, SUMO_HOME=sumo.SUMO_HOME, LIBSUMO_AS_TRACI="1")
    with tempfile.TemporaryDirectory(prefix="env_equality_") as tmp:
        spec, out = Path(tmp) / "spec.json", Path(tmp) / "out.json"
        spec.write_text(json.dumps({"kwargs": kwargs, "reward": reward, "actions": actions,
                                    "seed": seed}))  # fmt: skip
        proc = subprocess.run([sys.executable, "-m", "perf.env_equality", "--reference",
                               str(spec), str(out)], env=env, capture_output=True, text=True,
                              cwd=Path(__file__).resolve().parents[1])  # fmt: skip
        if proc.returncode != 0:
            raise RuntimeError(f"sumo-rl's reference run failed:\n{proc.stderr[-3000:]}")
        data = json.loads(out.read_text())
    obs = [{a: np.asarray(v, np.float32) for a, v in o.items()} for o in data["obs"]]
    return obs, data["rewards"], data["wall_s"]


def _reference_main(spec_path: str, out_path: str) -> None:
    """In the subprocess: sumo-rl 1.4.5's parallel_env, stepped with the given actions."""
    import sumo_rl

    spec = json.loads(Path(spec_path).read_text())
    env = sumo_rl.parallel_env(**spec["kwargs"], sumo_seed=spec["seed"], reward_fn=spec["reward"],
                               sumo_warnings=False)  # fmt: skip
    obs, _ = env.reset(seed=spec["seed"])
    t0 = time.perf_counter()
    base = env.unwrapped.env
    observations = [{a: o.tolist() for a, o in obs.items()}]
    rewards: dict[str, list] = {name: [] for name in REWARD_NAMES}
    for act in spec["actions"]:
        if not env.agents:
            break
        obs, rew, _, _, _ = env.step(act)
        observations.append({a: o.tolist() for a, o in obs.items()})
        signals = base.traffic_signals
        for name in REWARD_NAMES:
            if name == spec["reward"]:
                rewards[name].append({a: float(rew[a]) for a in signals})
            else:
                fn = signals[next(iter(signals))].reward_fns[name]
                rewards[name].append({a: float(fn(ts)) for a, ts in signals.items()})
    wall = time.perf_counter() - t0
    env.close()
    Path(out_path).write_text(json.dumps({"obs": observations, "rewards": rewards,
                                          "wall_s": wall}))  # fmt: skip


def compare(name: str, steps: int | None = None, reward: str = "diff-waiting-time",
            seed: int = 7, action_seed: int = 0, **overrides: Any) -> Equality:  # fmt: skip
    """Run both on map `name` (map_kwargs, with `overrides`), `steps` decisions (None: the whole
    episode), random actions from `action_seed`; the largest absolute differences."""
    kwargs = {**map_kwargs(name), **overrides}
    delta = kwargs.get("delta_time", 5)
    total = int(np.ceil(kwargs["num_seconds"] / delta))
    n = total if steps is None else min(steps, total)
    if steps is not None:
        kwargs["num_seconds"] = n * delta
    mine_obs, mine_rew, actions, mine_s = ours(kwargs, reward, n, seed, action_seed)
    ref_obs, ref_rew, ref_s = reference(kwargs, reward, actions, seed)
    if len(mine_obs) != len(ref_obs):
        raise AssertionError(f"{name}: {len(mine_obs)} observations here, {len(ref_obs)} in "
                             "sumo-rl")  # fmt: skip
    obs_diff = 0.0
    for a, b in zip(mine_obs, ref_obs, strict=True):
        if set(a) != set(b):
            raise AssertionError(f"{name}: agents differ: {sorted(a)} vs {sorted(b)}")
        for agent in a:
            if a[agent].shape != b[agent].shape:
                raise AssertionError(f"{name}: {agent}'s observation is {a[agent].shape} here, "
                                     f"{b[agent].shape} in sumo-rl")  # fmt: skip
            obs_diff = max(obs_diff, float(np.abs(a[agent] - b[agent]).max(initial=0.0)))
    rew_diff = {}
    for rname in REWARD_NAMES:
        d = 0.0
        for a, b in zip(mine_rew[rname], ref_rew[rname], strict=True):
            d = max(d, max(abs(a[k] - b[k]) for k in b))
        rew_diff[rname] = d
    return Equality(name, len(mine_obs) - 1, len(mine_obs[0]), obs_diff, rew_diff, mine_s, ref_s)


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description="sumo-rl's side of perf.env_equality")
    parser.add_argument("--reference", nargs=2, metavar=("SPEC", "OUT"), required=True)
    args = parser.parse_args()
    _reference_main(*args.reference)
