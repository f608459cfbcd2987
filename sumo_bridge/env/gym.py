"""The Gymnasium form, and the Gymnasium ids of RESCO's maps.

`gym_env(...)` on a one-light scenario is a plain Env: the light's observation and Discrete
action, its reward. On a map of several lights it is the joint form one controller of every light
sees: a Dict observation (one entry per light), a MultiDiscrete action (one green per light, in
agent order) and the sum of the lights' rewards (each in info["rewards"]).

Ids: "aifjax-traffic/<map>-v0" for each of RESCO's eight maps (`gymnasium.make`, after `import
sumo_bridge.env`), with the project's conventions; options pass through as keyword arguments.
"""

from __future__ import annotations

from typing import Any, ClassVar

import gymnasium
import numpy as np
from gymnasium import spaces

from sumo_bridge.env.options import EnvOptions
from sumo_bridge.env.parallel import SumoParallelEnv

NAMESPACE = "aifjax-traffic"
RESCO_MAPS = ("cologne1", "cologne3", "cologne8", "ingolstadt1", "ingolstadt7", "ingolstadt21",
              "grid4x4", "arterial4x4")  # fmt: skip


class SumoGymEnv(gymnasium.Env):
    """sumo_bridge.env.gym_env's environment (module doc)."""

    metadata: ClassVar[dict] = {"render_modes": []}

    def __init__(self, opts: EnvOptions | SumoParallelEnv):
        """From options, or over an existing parallel environment (which it then closes)."""
        self._env = opts if isinstance(opts, SumoParallelEnv) else SumoParallelEnv(opts)
        self.agents = list(self._env.possible_agents)
        self._single = len(self.agents) == 1
        if self._single:
            self.observation_space = self._env.observation_space(self.agents[0])
            self.action_space = self._env.action_space(self.agents[0])
        else:
            self.observation_space = spaces.Dict(
                {a: self._env.observation_space(a) for a in self.agents}
            )
            self.action_space = spaces.MultiDiscrete(
                [int(self._env.action_space(a).n) for a in self.agents]
            )

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        obs, infos = self._env.reset(seed=seed, options=options)
        return self._obs(obs), self._info(infos)

    def step(self, action: Any):
        if self._single:
            actions = {self.agents[0]: action}
        else:
            flat = np.asarray(action).reshape(-1)
            if flat.shape != (len(self.agents),):
                from sumo_bridge.env.options import EnvError

                raise EnvError(f"action: expected one green per light ({len(self.agents)}), got "
                               f"shape {np.shape(action)}")  # fmt: skip
            actions = dict(zip(self.agents, flat.tolist(), strict=True))
        obs, rewards, terms, truncs, infos = self._env.step(actions)
        info = self._info(infos)
        if self._single:
            reward = rewards[self.agents[0]]
        else:
            reward = float(sum(rewards.values()))
            info["rewards"] = rewards
        return self._obs(obs), reward, any(terms.values()), any(truncs.values()), info

    def _obs(self, obs: dict) -> Any:
        return obs[self.agents[0]] if self._single else obs

    def _info(self, infos: dict) -> dict:
        return dict(infos[self.agents[0]]) if self._single else {"agents": infos}

    def close(self) -> None:
        self._env.close()


def register_maps() -> None:
    """Register "aifjax-traffic/<map>-v0" for RESCO's maps (once)."""
    for name in RESCO_MAPS:
        env_id = f"{NAMESPACE}/{name}-v0"
        if env_id not in gymnasium.registry:
            gymnasium.register(id=env_id, entry_point="sumo_bridge.env:gym_env",
                               kwargs={"name": f"resco/{name}"})  # fmt: skip
