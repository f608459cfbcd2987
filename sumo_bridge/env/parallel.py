"""The PettingZoo ParallelEnv: one agent per controlled light (named by its traffic-light id).

Spaces: each agent its own (Discrete(its greens), a Box of its observation), or with
`padded=True` every agent the same (the largest light's; observations padded per segment, the
action mask in each agent's info as "action_mask"). Seeding: `reset(seed=s)` runs SUMO with seed s
(and the sensor's keys from s): the same seed and actions replay the same episode; `reset()` without
a seed takes the next seed (the last + 1; the first is the `sumo_seed` option, 0 by default).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import numpy as np
from gymnasium import spaces
from pettingzoo import ParallelEnv

from sumo_bridge.env.episode import Episode, fresh_seed
from sumo_bridge.env.functions import OBSERVATIONS, REWARDS, observation_bounds
from sumo_bridge.env.options import MAX_SEED, EnvError, EnvOptions
from sumo_bridge.env.ticks import LightInfo


class SumoParallelEnv(ParallelEnv):
    """sumo_bridge.env.parallel_env's environment (module doc)."""

    metadata: ClassVar[dict] = {
        "name": "aifjax_traffic_v0",
        "render_modes": [],
        "is_parallelizable": True,
    }
    render_mode = None

    def __init__(self, opts: EnvOptions):
        self.opts = opts
        self._episode = Episode(opts)
        infos = self._episode.infos
        self.possible_agents = list(self._episode.agents)
        self.agents: list[str] = []
        self._info = dict(zip(self.possible_agents, infos, strict=True))
        self._obs_fn: Callable = (
            OBSERVATIONS[opts.observation_fn] if isinstance(opts.observation_fn, str)
            else opts.observation_fn
        )  # fmt: skip
        self._reward_fn: Callable = (
            REWARDS[opts.reward_fn] if isinstance(opts.reward_fn, str) else opts.reward_fn
        )
        self._pad = _Padding(infos, opts) if opts.padded else None
        self._obs_spaces = {a: self._obs_space(i) for a, i in self._info.items()}
        p_max = max(i.num_greens for i in infos)
        self._act_spaces = {
            a: spaces.Discrete(p_max if opts.padded else i.num_greens)
            for a, i in self._info.items()
        }
        self._prev: list[Any] = [None] * len(infos)
        self._seed: int | None = None
        self._closed = False

    # -- spaces ----------------------------------------------------------------------------

    def _obs_space(self, info: LightInfo) -> spaces.Space:
        o = self.opts
        if o.observation_space is not None:
            sp = o.observation_space
            return sp[info.tls_id] if isinstance(sp, dict) else sp
        if isinstance(o.observation_fn, str):
            low, high, shape = observation_bounds(o.observation_fn, info)
            if self._pad is not None:
                shape = self._pad.shape
            return spaces.Box(low, high, shape, np.float32)
        raise EnvError("observation_fn: a callable observation needs observation_space= (a "
                       "gymnasium Space, or a dict of one per agent)")  # fmt: skip

    def observation_space(self, agent: str) -> spaces.Space:
        return self._obs_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self._info:
            raise EnvError(f"unknown agent {agent!r}; agents: {self.possible_agents}")
        return agent

    @property
    def unwrapped(self) -> SumoParallelEnv:
        return self

    # -- episodes --------------------------------------------------------------------------

    def reset(self, seed: int | None = None, options: dict | None = None):
        if self._closed:
            raise EnvError("reset() on a closed environment")
        if seed is None:
            if self._seed is not None:
                seed = (self._seed + 1) % (MAX_SEED + 1)
            else:
                s = self.opts.sumo_seed
                seed = fresh_seed() if s == "random" else int(s)
        elif not (isinstance(seed, (int, np.integer)) and 0 <= seed <= MAX_SEED):
            raise EnvError(f"seed: expected an int in [0, {MAX_SEED}], got {seed!r}")
        self._seed = int(seed)
        ticks = self._episode.reset(self._seed)
        self.agents = list(self.possible_agents)
        # sumo-rl computes no reward at reset: its first diff-waiting-time starts from 0
        self._prev = [None] * len(ticks) if self._episode.sumo_rl else list(ticks)
        return self._observations(ticks), self._infos(ticks)

    def step(self, actions: dict[str, Any]):
        if not self.agents:
            raise EnvError("step() after the episode ended (or before reset()); call reset()")
        codes = []
        for agent, info in self._info.items():
            if agent not in actions:
                raise EnvError(f"actions: no action for agent {agent!r}")
            a = actions[agent]
            if not (np.ndim(a) == 0 and float(a) == int(a)) or not 0 <= int(a) < info.num_greens:
                raise EnvError(f"actions[{agent!r}]: expected an int in [0, {info.num_greens}) "
                               f"(its greens), got {a!r}")  # fmt: skip
            codes.append(int(a))
        extra = sorted(set(actions) - set(self._info))
        if extra:
            raise EnvError(f"actions: unknown agent {extra[0]!r}; agents: {self.possible_agents}")
        ticks, over = self._episode.step(codes)
        rewards = {}
        for i, (agent, tick) in enumerate(zip(self.possible_agents, ticks, strict=True)):
            rewards[agent] = float(self._reward_fn(tick, self._prev[i]))
            self._prev[i] = tick
        obs, infos = self._observations(ticks), self._infos(ticks)
        terminations = {a: False for a in self.agents}  # no terminal states: the time runs out
        truncations = {a: over for a in self.agents}
        if over:
            self.agents = []
        return obs, rewards, terminations, truncations, infos

    def _observations(self, ticks: list) -> dict[str, np.ndarray]:
        out = {}
        for agent, tick in zip(self.possible_agents, ticks, strict=True):
            o = self._obs_fn(tick)
            out[agent] = self._pad(o, tick.info) if self._pad is not None else o
        return out

    def _infos(self, ticks: list) -> dict[str, dict]:
        out = {}
        for agent, tick in zip(self.possible_agents, ticks, strict=True):
            info: dict[str, Any] = {"time": tick.time, "green": tick.green}
            if self._pad is not None:
                info["action_mask"] = self._pad.masks[agent]
            out[agent] = info
        return out

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._episode.close()

    def render(self) -> None:
        return None

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


class _Padding:
    """Identical spaces for every agent: observations padded per segment to the largest light."""

    def __init__(self, infos: tuple[LightInfo, ...], opts: EnvOptions):
        self.p = max(i.num_greens for i in infos)
        self.n = max(len(i.lanes) for i in infos)
        self.name = opts.observation_fn if isinstance(opts.observation_fn, str) else None
        if self.name is None and opts.observation_space is None:
            raise EnvError("padded=True with a callable observation needs observation_space=")
        self.shape = None
        if self.name is not None:
            p, n = self.p, self.n
            big = LightInfo("", ("",) * p, ("",) * n, (), np.zeros((p, n)), np.zeros((p, 0)),
                            np.ones(n), np.ones(n), 0.0, 0.0)  # fmt: skip
            self.shape = observation_bounds(self.name, big)[2]
        self.masks = {i.tls_id: np.arange(self.p) < i.num_greens for i in infos}

    def __call__(self, obs: np.ndarray, info: LightInfo) -> np.ndarray:
        p, n = info.num_greens, len(info.lanes)
        if self.name == "sumo-rl":
            parts = [obs[:p], obs[p : p + 1], obs[p + 1 : p + 1 + n], obs[p + 1 + n :]]
            sizes = [self.p, 1, self.n, self.n]
        elif self.name == "mplight":
            parts, sizes = [obs[:1], obs[1:]], [1, self.p]
        elif self.name == "drq":
            out = np.zeros((self.n, 5), np.float32)
            out[:n] = obs
            return out
        else:
            return obs
        padded = [np.pad(x, (0, s - len(x))) for x, s in zip(parts, sizes, strict=True)]
        return np.concatenate(padded)
