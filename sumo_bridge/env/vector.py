"""N simulations stepped together in the pool's worker processes, in Gymnasium's vector API.

`vector_env(name, num_envs=N, **options)` is a `gymnasium.vector.VectorEnv` of N copies of
`gym_env(name, **options)`: one light's observation and Discrete action, or on a map of several
lights the joint form (a Dict observation per light, a MultiDiscrete action, the sum of the
lights' rewards; each light's in infos["rewards"][agent], (N,)). `vector_env(...,
multi_agent=True)` is the multi-agent form: PettingZoo's parallel API with a leading N on every
value (obs[agent] (N, ...), actions[agent] (N,), rewards, terminations and truncations (N,)).

- One `SumoPool` with N workers (sumo_bridge.pool): a step is one lockstep tick, each worker
  running its own simulation concurrently, one packed record per simulation up.
- Autoreset: Gymnasium 1.x's next-step mode (metadata["autoreset_mode"]): the step that ends an
  episode returns its last observation with truncated = True; the next step ignores that
  simulation's actions and returns the first observation of its next episode, reward 0, not
  terminated nor truncated. Episodes last the scenario's hour, so the N simulations end together.
- Seeds: `reset(seed=s)` runs simulation i with SUMO seed s + i (the sensor's keys from it too);
  each autoreset moves it on by N (episode k of simulation i: s + i + k N), so a seed replays the
  whole sequence. `reset()` without a seed continues the sequence (the first from `sumo_seed`).
- Observations and rewards are sumo_bridge.env.functions' on the per-light ticks (the same
  functions as parallel_env; "sumo-rl" conventions are not vectorised).
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces
from gymnasium.vector import AutoresetMode
from gymnasium.vector.utils import batch_space

from sumo_bridge.env.episode import _LANE_FIELDS, _project_infos, fresh_seed
from sumo_bridge.env.functions import OBSERVATIONS, REWARDS, observation_bounds
from sumo_bridge.env.options import MAX_SEED, EnvError, EnvOptions, scenario_of
from sumo_bridge.env.parallel import _Padding
from sumo_bridge.env.ticks import LightInfo, LightTick
from sumo_bridge.pool import SumoPool
from sumo_bridge.types import LEAVE_LIGHT, RunFailure
from sumo_bridge.wire import END_RUN


class VectorCore:
    """N lockstep simulations of one scenario: per-light ticks in, per-agent (N, ...) arrays out."""

    def __init__(self, opts: EnvOptions, num_envs: int):
        if not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise EnvError(f"num_envs: expected an int >= 1, got {num_envs!r}")
        if opts.mode != "project":
            raise EnvError("vector_env: only the project's conventions are vectorised (a scenario "
                           "by name); sumo-rl conventions run in parallel_env")  # fmt: skip
        if opts.fixed_ts:
            raise EnvError("vector_env: fixed_ts is not supported (use parallel_env)")
        self.opts, self.n = opts, int(num_envs)
        self.scenario = scenario_of(opts)
        if self.scenario.signals is None:
            raise EnvError("the paper junction is not yet an environment; use a network map")
        self.pool = SumoPool(self.scenario, workers=self.n, timeout_s=opts.timeout_s,
                             trip_outputs=False)  # fmt: skip
        self.infos: tuple[LightInfo, ...] = _project_infos(self.pool.plans, self.scenario, opts)
        self.agents = [i.tls_id for i in self.infos]
        self.sizes = np.array([i.num_greens for i in self.infos], np.int64)  # (L,)
        self.delta = float(self.scenario.simulation.decision_interval)
        self.end = float(self.scenario.simulation.end)
        obs_fn, reward_fn = opts.observation_fn, opts.reward_fn
        self.obs_fn: Callable = OBSERVATIONS[obs_fn] if isinstance(obs_fn, str) else obs_fn
        self.reward_fn: Callable = REWARDS[reward_fn] if isinstance(reward_fn, str) else reward_fn
        self.pad = _Padding(self.infos, opts) if opts.padded else None
        self.sensing = None
        if self.scenario.disturbances.noise:
            from sumo_bridge.env.sensing import Sensing  # JAX, in this process only

            self.sensing = Sensing(self.scenario, len(self.agents))
        self.seeds = np.zeros(self.n, np.int64)
        self.live = False
        self.time = 0.0
        self.green = np.zeros((self.n, len(self.agents)), np.int64)
        self.since = np.zeros((self.n, len(self.agents)))
        self.prev: list[list[LightTick]] = []
        self.closed = False

    def obs_space(self, info: LightInfo) -> spaces.Space:
        o = self.opts
        if o.observation_space is not None:
            sp = o.observation_space
            return sp[info.tls_id] if isinstance(sp, dict) else sp
        if not isinstance(o.observation_fn, str):
            raise EnvError("observation_fn: a callable observation needs observation_space=")
        low, high, shape = observation_bounds(o.observation_fn, info)
        return spaces.Box(low, high, self.pad.shape if self.pad else shape, np.float32)

    def act_space(self, info: LightInfo) -> spaces.Discrete:
        return spaces.Discrete(int(self.sizes.max()) if self.pad else info.num_greens)

    # -- episodes --------------------------------------------------------------------------

    def start(self, seeds: np.ndarray) -> tuple[dict[str, np.ndarray], dict[str, Any]]:
        """End any live runs, start one run per simulation: the first observations."""
        self.finish(END_RUN)
        self.seeds = np.asarray(seeds, np.int64) % (MAX_SEED + 1)
        batch = self._checked(self.pool.start([int(s) for s in self.seeds],
                                              detection_m=self.opts.detection_m))  # fmt: skip
        self.live = True
        ticks = self._ticks(batch, first=True)
        self.prev = ticks
        return self._obs(ticks), self._info(ticks)

    def step(self, codes: np.ndarray):
        """One lockstep tick: (obs, rewards (N, L), over)."""
        batch = self._checked(self.pool.tick(codes.astype(np.int32)))
        ticks = self._ticks(batch, first=False)
        rewards = np.array([[self.reward_fn(t, p) for t, p in zip(row, prow, strict=True)]
                            for row, prow in zip(ticks, self.prev, strict=True)])  # fmt: skip
        self.prev = ticks
        over = self.time >= self.end - 1e-9
        if over:
            self.finish(LEAVE_LIGHT)
        return self._obs(ticks), self._info(ticks), rewards, over

    def finish(self, code: int) -> None:
        """End the live runs (their last empty tick at the end, END_RUN before it)."""
        if not self.live:
            return
        self.live = False
        batch = self.pool.tick(np.full((self.n, len(self.agents)), code, np.int32))
        if not batch.done.all():
            raise EnvError(f"{self.scenario.label}: a worker's run did not end when asked")

    def close(self) -> None:
        if not self.closed:
            self.closed = True
            self.live = False
            self.pool.close()

    def _checked(self, batch: Any) -> Any:
        if bool(batch.done.any()):
            self.live = False
            row = int(np.flatnonzero(batch.done)[0])
            where = f"{self.scenario.label} seed {int(self.seeds[row])} (simulation {row})"
            result = self.pool.result(row)
            if isinstance(result, RunFailure):
                raise EnvError(f"{where}: the simulation failed twice (its worker died or "
                               f"raised): {result.error}")  # fmt: skip
            raise EnvError(f"{where}: the run ended before the episode's end ({self.end} s)")
        return batch

    # -- ticks -----------------------------------------------------------------------------

    def _ticks(self, batch: Any, first: bool) -> list[list[LightTick]]:
        """Per simulation, one LightTick per light (as sumo_bridge.env.episode cuts one row)."""
        self.time = float(batch.time[0])
        phase = batch.phase
        changed = (phase != self.green) & ~first
        self.since = np.where(changed, self.delta, self.since + (0.0 if first else self.delta))
        self.green = np.where(phase >= 0, phase, self.green)
        out = []
        for b in range(self.n):
            fields = {f: getattr(batch, f)[b] for f in (*_LANE_FIELDS, "out_queue")}
            if self.sensing is not None:
                fields["phase"], fields["weather"] = phase[b], batch.weather[b]
                fields.update(self.sensing(int(self.seeds[b]), int(batch.tick[b]), fields))
            row = []
            for light, info in enumerate(self.infos):
                n, k = len(info.lanes), len(info.out_lanes)
                lanes = {f: np.asarray(fields[f][light, :n]) for f in _LANE_FIELDS}
                row.append(LightTick(info=info, time=self.time, green=int(self.green[b, light]),
                                     since_switch=float(self.since[b, light]),
                                     out_queue=np.asarray(fields["out_queue"][light, :k]),
                                     **lanes))  # fmt: skip
            out.append(row)
        return out

    def _obs(self, ticks: list[list[LightTick]]) -> dict[str, np.ndarray]:
        out = {}
        for light, agent in enumerate(self.agents):
            per = [self.obs_fn(row[light]) for row in ticks]
            if self.pad is not None:
                per = [self.pad(o, self.infos[light]) for o in per]
            out[agent] = np.stack(per)
        return out

    def _info(self, ticks: list[list[LightTick]]) -> dict[str, Any]:
        info: dict[str, Any] = {"time": np.full(self.n, self.time),
                                "green": self.green.copy(), "seed": self.seeds.copy()}  # fmt: skip
        if self.pad is not None:
            info["action_mask"] = np.stack([self.pad.masks[a] for a in self.agents])  # (L, P)
        return info


class SumoVectorParallelEnv:
    """The multi-agent form (module doc): PettingZoo's parallel API over N simulations."""

    metadata: ClassVar[dict] = {"name": "aifjax_traffic_vector_v0",
                                "autoreset_mode": AutoresetMode.NEXT_STEP}  # fmt: skip

    def __init__(self, opts: EnvOptions, num_envs: int):
        self._core = VectorCore(opts, num_envs)
        self.num_envs = self._core.n
        self.possible_agents = list(self._core.agents)
        self.agents = list(self.possible_agents)
        self._obs_spaces = {i.tls_id: self._core.obs_space(i) for i in self._core.infos}
        self._act_spaces = {i.tls_id: self._core.act_space(i) for i in self._core.infos}
        self._next: np.ndarray | None = None  # seeds of the next episodes
        self._autoreset = False
        self._started = False

    @property
    def action_sizes(self) -> np.ndarray:
        """(L,) each light's number of greens, in agent order."""
        return self._core.sizes.copy()

    @property
    def light_infos(self) -> tuple[LightInfo, ...]:
        return self._core.infos

    def observation_space(self, agent: str) -> spaces.Space:
        """One simulation's observation space of `agent`."""
        return self._obs_spaces[self._known(agent)]

    def action_space(self, agent: str) -> spaces.Space:
        return self._act_spaces[self._known(agent)]

    def _known(self, agent: str) -> str:
        if agent not in self._obs_spaces:
            raise EnvError(f"unknown agent {agent!r}; agents: {self.possible_agents}")
        return agent

    def reset(self, seed: int | None = None, options: dict | None = None):
        if self._core.closed:
            raise EnvError("reset() on a closed environment")
        if seed is None:
            if self._next is None:
                s = self._core.opts.sumo_seed
                base = fresh_seed() if s == "random" else int(s)
                self._next = base + np.arange(self.num_envs)
        elif not (isinstance(seed, (int, np.integer)) and 0 <= seed <= MAX_SEED):
            raise EnvError(f"seed: expected an int in [0, {MAX_SEED}], got {seed!r}")
        else:
            self._next = int(seed) + np.arange(self.num_envs)
        obs, info = self._core.start(self._next)
        self._next = self._next + self.num_envs
        self._autoreset, self._started = False, True
        return obs, info

    def step(self, actions: dict[str, Any]):
        if not self._started:
            raise EnvError("step() before reset(); call reset()")
        n, core = self.num_envs, self._core
        if self._autoreset:  # next-step autoreset: actions ignored, the next episodes start
            obs, info = core.start(self._next)
            self._next = self._next + n
            self._autoreset = False
            zeros = {a: np.zeros(n) for a in self.possible_agents}
            false = {a: np.zeros(n, bool) for a in self.possible_agents}
            return obs, zeros, false, dict(false), info
        codes = self._codes(actions)
        obs, info, rewards, over = core.step(codes)
        self._autoreset = over
        r = {a: rewards[:, i] for i, a in enumerate(self.possible_agents)}
        terms = {a: np.zeros(n, bool) for a in self.possible_agents}  # the time runs out
        truncs = {a: np.full(n, over) for a in self.possible_agents}
        return obs, r, terms, truncs, info

    def _codes(self, actions: dict[str, Any]) -> np.ndarray:
        n, sizes = self.num_envs, self._core.sizes
        if not isinstance(actions, dict):
            raise EnvError(f"actions: expected a dict agent -> (num_envs,) ints, got "
                           f"{type(actions).__name__}")  # fmt: skip
        extra = sorted(set(actions) - set(self.possible_agents))
        if extra:
            raise EnvError(f"actions: unknown agent {extra[0]!r}; agents: {self.possible_agents}")
        codes = np.empty((n, len(sizes)), np.int64)
        for i, agent in enumerate(self.possible_agents):
            if agent not in actions:
                raise EnvError(f"actions: no action for agent {agent!r}")
            a = np.asarray(actions[agent])
            if a.shape != (n,) or not np.issubdtype(a.dtype, np.integer):
                raise EnvError(f"actions[{agent!r}]: expected ({n},) ints (one per simulation), "
                               f"got {a.dtype} of shape {a.shape}")  # fmt: skip
            bad = (a < 0) | (a >= sizes[i])
            if bad.any():
                b = int(np.flatnonzero(bad)[0])
                raise EnvError(f"actions[{agent!r}][{b}]: expected an int in [0, {sizes[i]}) "
                               f"(its greens), got {int(a[b])}")  # fmt: skip
            codes[:, i] = a
        return codes

    def close(self) -> None:
        self._core.close()

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass


class SumoVectorEnv(gymnasium.vector.VectorEnv):
    """`vector_env`'s Gymnasium form (module doc): N copies of `gym_env` in one pool."""

    metadata: ClassVar[dict] = {"autoreset_mode": AutoresetMode.NEXT_STEP}

    def __init__(self, opts: EnvOptions, num_envs: int):
        self._env = SumoVectorParallelEnv(opts, num_envs)
        self.num_envs = self._env.num_envs
        self.agents = list(self._env.possible_agents)
        self._single = len(self.agents) == 1
        if self._single:
            self.single_observation_space = self._env.observation_space(self.agents[0])
            self.single_action_space = self._env.action_space(self.agents[0])
        else:
            self.single_observation_space = spaces.Dict(
                {a: self._env.observation_space(a) for a in self.agents}
            )
            self.single_action_space = spaces.MultiDiscrete(
                [int(self._env.action_space(a).n) for a in self.agents]
            )
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)

    @property
    def action_sizes(self) -> np.ndarray:
        return self._env.action_sizes

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        obs, info = self._env.reset(seed=seed, options=options)
        return self._obs(obs), info

    def step(self, actions: Any):
        a = np.asarray(actions)
        want = (self.num_envs,) if self._single else (self.num_envs, len(self.agents))
        if a.shape != want:
            raise EnvError(f"actions: expected shape {want} (one green per simulation"
                           f"{'' if self._single else ' and light'}), got {a.shape}")  # fmt: skip
        per = {self.agents[0]: a} if self._single else {
            agent: a[:, i] for i, agent in enumerate(self.agents)}  # fmt: skip
        obs, rewards, terms, truncs, info = self._env.step(per)
        if self._single:
            reward = rewards[self.agents[0]]
        else:
            reward = np.sum([rewards[x] for x in self.agents], axis=0)
            info = {**info, "rewards": rewards}
        term = np.any([terms[x] for x in self.agents], axis=0)
        trunc = np.any([truncs[x] for x in self.agents], axis=0)
        return self._obs(obs), reward, term, trunc, info

    def _obs(self, obs: dict[str, np.ndarray]) -> Any:
        return obs[self.agents[0]] if self._single else obs

    def close(self, **kwargs: Any) -> None:
        self._env.close()


def vector_env(
    name: str | None = None, num_envs: int = 1, disturbances: str = "S0", *,
    multi_agent: bool = False, **options: Any,
) -> SumoVectorEnv | SumoVectorParallelEnv:  # fmt: skip
    """N simulations of `parallel_env(name, disturbances, **options)` in one pool of N workers:
    the Gymnasium VectorEnv of `gym_env`, or with `multi_agent` the per-agent form (module doc)."""
    from sumo_bridge.env.options import make_options

    opts = make_options(name, disturbances, dict(options))
    return (SumoVectorParallelEnv if multi_agent else SumoVectorEnv)(opts, num_envs)
