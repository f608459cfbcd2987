"""The Q-network and what goes in and out of it (SPEC 7).

- Input (O = 6), unnormalised: (n_NS, n_EW, co2_NS, co2_EW, B_NS, B_EW), n the OBSERVED (noisy)
  counts, CO2 in raw mg/s, B the exact bus counts.
- Q-network O -> 128 -> 128 -> A (A = 2) with ReLU; float32 whatever `jax_enable_x64` says, so a
  checkpoint means the same thing in every process.
- Reward observed at tick t for the action taken at t - 1:
  r_t = -(idle_NS + idle_EW) - 1e-4 (co2_NS + co2_EW) - 0.5 (B_NS + B_EW).
"""

from __future__ import annotations

from typing import Any

import flax.linen as nn
import jax
import jax.numpy as jnp

from traffic_control.dqn.config import DQNConfig
from traffic_control.types import NUM_ACTIONS, Measurement, Observation

Array = jax.Array

OBS_DIM: int = 6
FEATURES: tuple[str, ...] = ("n_NS", "n_EW", "co2_NS", "co2_EW", "B_NS", "B_EW")
SPEC7 = DQNConfig()


def obs_vector(obs: Observation) -> Array:
    """(..., O) network input (n_NS, n_EW, co2_NS, co2_EW, B_NS, B_EW), float32, unnormalised."""
    parts = []
    for name in ("count", "co2", "bus"):
        leaf = jnp.asarray(getattr(obs, name))
        if leaf.ndim < 1 or leaf.shape[-1] != 2:
            raise ValueError(f"Observation.{name} must have shape (..., 2), got {leaf.shape}")
        parts.append(leaf.astype(jnp.float32))
    if not parts[0].shape == parts[1].shape == parts[2].shape:
        raise ValueError(
            "Observation fields must share one shape, got "
            f"count {parts[0].shape}, co2 {parts[1].shape}, bus {parts[2].shape}"
        )
    return jnp.concatenate(parts, axis=-1)


def reward(measurement: Measurement, cfg: DQNConfig = SPEC7) -> Array:
    """r = -(idle_NS + idle_EW) - 1e-4 (co2_NS + co2_EW) - 0.5 (B_NS + B_EW), SPEC 7.

    Uses the TRUE measurement at tick t; it is the reward for the action chosen at t - 1.
    Works on one measurement or a batch (sums over the last axis).
    """
    idle = jnp.asarray(measurement.idle, jnp.float32)
    co2 = jnp.asarray(measurement.co2, jnp.float32)
    bus = jnp.asarray(measurement.bus, jnp.float32)
    for name, leaf in (("idle", idle), ("co2", co2), ("bus", bus)):
        if leaf.ndim < 1 or leaf.shape[-1] != 2:
            raise ValueError(f"Measurement.{name} must have shape (..., 2), got {leaf.shape}")
    return -(
        cfg.reward_idle * idle.sum(-1) + cfg.reward_co2 * co2.sum(-1) + cfg.reward_bus * bus.sum(-1)
    )


class QNetwork(nn.Module):
    """MLP O -> hidden... -> A with ReLU, float32 parameters and arithmetic."""

    hidden: tuple[int, ...] = (128, 128)
    num_actions: int = NUM_ACTIONS

    @nn.compact
    def __call__(self, x: Array) -> Array:  # (..., O) -> (..., A)
        x = jnp.asarray(x, jnp.float32)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width, dtype=jnp.float32, param_dtype=jnp.float32)(x))
        return nn.Dense(self.num_actions, dtype=jnp.float32, param_dtype=jnp.float32)(x)


def network_init(key: Array, cfg: DQNConfig) -> Any:
    """Fresh network variables ({"params": {...}}) for `cfg.hidden`."""
    return QNetwork(cfg.hidden).init(key, jnp.zeros((OBS_DIM,), jnp.float32))


def q_values(params: Any, obs_vec: Array) -> Array:
    """Q(s, .) for one input (O,) -> (A,), or a batch (..., O) -> (..., A).

    The layer widths are read off the parameter shapes (static under jit), so callers need only
    the params, not the config they were built with.
    """
    obs_vec = jnp.asarray(obs_vec)
    if obs_vec.ndim < 1 or obs_vec.shape[-1] != OBS_DIM:
        raise ValueError(f"obs_vec must have shape (..., {OBS_DIM}), got {obs_vec.shape}")
    layers = params["params"]
    hidden = tuple(int(layers[f"Dense_{i}"]["bias"].shape[0]) for i in range(len(layers) - 1))
    return QNetwork(hidden).apply(params, obs_vec)


def act(key: Array, params: Any, obs_vec: Array, eps: Array | float) -> Array:
    """Epsilon-greedy action for one input (O,): uniform random w.p. eps, else argmax_a Q."""
    k_explore, k_action = jax.random.split(key)
    greedy = jnp.argmax(q_values(params, obs_vec), axis=-1).astype(jnp.int32)
    random_action = jax.random.randint(k_action, (), 0, NUM_ACTIONS, dtype=jnp.int32)
    explore = jax.random.uniform(k_explore, ()) < eps
    return jnp.where(explore, random_action, greedy)
