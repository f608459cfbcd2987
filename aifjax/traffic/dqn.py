"""The DQN baseline (SPEC 7): Q-network, replay buffer, TD update, epsilon schedule, controller.

Everything here is pure: keys come in, new states go out, nothing is read from disk. The driver
(`benchmarks/train_dqn.py`) wires it to the SUMO worker pool and writes the checkpoints.

Shapes: O = 6 input features, A = 2 actions, C = replay capacity, B = minibatch, N = transitions
in one add, W = simulations stepped in lockstep by the driver.

- Input vector (SPEC 7), unnormalised: (n_NS, n_EW, co2_NS, co2_EW, B_NS, B_EW) with n the
  OBSERVED (noisy) counts, CO2 in raw mg/s, B the exact bus counts.
- Q-network O -> 128 -> 128 -> A with ReLU (flax.linen); Adam (optax) on the mean squared TD error
  against r + gamma max_a' Q_target(s', a'); the target network is copied every `target_sync`
  updates. SPEC 7 counts 360 "decisions"; there is one update per decision once the buffer holds
  64 transitions, so counting updates shifts each sync by those first ~64 decisions only.
- Reward observed at tick t for the action taken at t - 1:
  r_t = -(idle_NS + idle_EW) - 1e-4 (co2_NS + co2_EW) - 0.5 (B_NS + B_EW).
- Epsilon linear from 1.0 to 0.05 over the first round(0.1 x episodes) episodes, then 0.05.

The network computes in float32 whatever `jax_enable_x64` says, so a checkpoint means the same
thing in every process.
"""

from __future__ import annotations

import dataclasses
import functools
import hashlib
import json
import math
from collections.abc import Mapping
from typing import Any, NamedTuple

import flax.linen as nn
import flax.serialization
import jax
import jax.numpy as jnp
import numpy as np
import optax

from aifjax.traffic.controller import Controller
from aifjax.traffic.types import ACTION_EW_GREEN, NUM_ACTIONS, Measurement, Observation

Array = jax.Array

OBS_DIM: int = 6
FEATURES: tuple[str, ...] = ("n_NS", "n_EW", "co2_NS", "co2_EW", "B_NS", "B_EW")
CHECKPOINT_FORMAT: str = "aifjax-dqn-checkpoint/1"


# --------------------------------------------------------------------------------------------
# Configuration


@dataclasses.dataclass(frozen=True)
class DQNConfig:
    """DQN hyperparameters; the defaults are SPEC 7. Hashable, so it is a static jit argument."""

    hidden: tuple[int, ...] = (128, 128)  # hidden layer widths
    buffer_capacity: int = 50_000
    batch_size: int = 64
    learning_starts: int = 64  # updates begin once the buffer holds this many transitions
    learning_rate: float = 1e-3
    gamma: float = 0.99
    target_sync: int = 360  # copy online -> target every this many updates
    eps_start: float = 1.0
    eps_end: float = 0.05
    eps_decay_fraction: float = 0.1  # epsilon reaches eps_end after round(this x episodes)
    reward_idle: float = 1.0
    reward_co2: float = 1e-4
    reward_bus: float = 0.5
    max_time: float = 4000.0  # training episodes are cut at this simulation time, s

    def __post_init__(self) -> None:
        if not isinstance(self.hidden, tuple) or not self.hidden:
            raise ValueError(f"DQNConfig.hidden must be a non-empty tuple, got {self.hidden!r}")
        for width in self.hidden:
            if not _is_int(width) or width < 1:
                raise ValueError(f"DQNConfig.hidden must hold positive ints, got {self.hidden!r}")
        for name in ("buffer_capacity", "batch_size", "learning_starts", "target_sync"):
            value = getattr(self, name)
            if not _is_int(value) or value < 1:
                raise ValueError(f"DQNConfig.{name} must be a positive int, got {value!r}")
        if self.learning_starts > self.buffer_capacity:
            raise ValueError(
                f"DQNConfig.learning_starts ({self.learning_starts}) exceeds buffer_capacity "
                f"({self.buffer_capacity})"
            )
        for name in (
            "learning_rate", "gamma", "eps_start", "eps_end", "eps_decay_fraction",
            "reward_idle", "reward_co2", "reward_bus", "max_time",
        ):  # fmt: skip
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int | float):
                raise ValueError(f"DQNConfig.{name} must be a number, got {value!r}")
            if not math.isfinite(value):
                raise ValueError(f"DQNConfig.{name} must be finite, got {value!r}")
        if self.learning_rate <= 0:
            raise ValueError(f"DQNConfig.learning_rate must be > 0, got {self.learning_rate}")
        if not 0.0 <= self.gamma < 1.0:
            raise ValueError(f"DQNConfig.gamma must be in [0, 1), got {self.gamma}")
        for name in ("eps_start", "eps_end", "eps_decay_fraction"):
            value = getattr(self, name)
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"DQNConfig.{name} must be in [0, 1], got {value}")
        if self.max_time <= 0:
            raise ValueError(f"DQNConfig.max_time must be > 0, got {self.max_time}")


def _is_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool)


def config_from_dict(table: Mapping[str, Any]) -> DQNConfig:
    """Build a `DQNConfig` from a flat mapping (the `[dqn]` table of configs/models/dqn.toml).

    Missing keys take the SPEC 7 defaults; unknown keys are an error (a typo must not be ignored).
    """
    if not isinstance(table, Mapping):
        raise ValueError(f"DQN config must be a mapping, got {type(table).__name__}")
    fields = {f.name for f in dataclasses.fields(DQNConfig)}
    unknown = sorted(set(table) - fields)
    if unknown:
        raise ValueError(f"unknown DQN config field(s): {', '.join(unknown)}")
    values = dict(table)
    if "hidden" in values:
        hidden = values["hidden"]
        if isinstance(hidden, str) or not isinstance(hidden, list | tuple):
            raise ValueError(f"DQN config field hidden must be a list of ints, got {hidden!r}")
        values["hidden"] = tuple(hidden)
    for name in ("buffer_capacity", "batch_size", "learning_starts", "target_sync"):
        if name in values and not _is_int(values[name]):
            raise ValueError(f"DQN config field {name} must be an int, got {values[name]!r}")
    return DQNConfig(**values)


def config_to_dict(cfg: DQNConfig) -> dict[str, Any]:
    """The config as plain JSON/TOML-compatible values (tuples become lists)."""
    out = dataclasses.asdict(cfg)
    out["hidden"] = list(cfg.hidden)
    return out


def config_hash(cfg: DQNConfig) -> str:
    """A short, stable fingerprint of the config (sha256 of its sorted JSON)."""
    text = json.dumps(config_to_dict(cfg), sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# --------------------------------------------------------------------------------------------
# Observation vector and reward (SPEC 7)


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


def reward(measurement: Measurement, cfg: DQNConfig = DQNConfig()) -> Array:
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


# --------------------------------------------------------------------------------------------
# Q-network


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
    n = len(layers)
    hidden = tuple(int(layers[f"Dense_{i}"]["bias"].shape[0]) for i in range(n - 1))
    return QNetwork(hidden).apply(params, obs_vec)


def act(key: Array, params: Any, obs_vec: Array, eps: Array | float) -> Array:
    """Epsilon-greedy action for one input (O,): uniform random w.p. eps, else argmax_a Q."""
    k_explore, k_action = jax.random.split(key)
    greedy = jnp.argmax(q_values(params, obs_vec), axis=-1).astype(jnp.int32)
    random_action = jax.random.randint(k_action, (), 0, NUM_ACTIONS, dtype=jnp.int32)
    explore = jax.random.uniform(k_explore, ()) < eps
    return jnp.where(explore, random_action, greedy)


# --------------------------------------------------------------------------------------------
# Replay buffer: a pytree ring buffer


class Transition(NamedTuple):
    """(s_prev, a_prev, r_t, s_t, done), SPEC 7. One transition, or N stacked on axis 0."""

    obs: Array  # (O,) float32
    action: Array  # () int32
    reward: Array  # () float32
    next_obs: Array  # (O,) float32
    done: Array  # () float32; always 0 in this task (episodes end by time, not by failure)


class ReplayBuffer(NamedTuple):
    data: Transition  # every leaf (C, ...)
    ptr: Array  # () int32, the slot the next transition goes to
    size: Array  # () int32, filled slots (<= C)


def buffer_init(capacity: int, obs_dim: int = OBS_DIM) -> ReplayBuffer:
    """An empty ring buffer of `capacity` slots."""
    if not _is_int(capacity) or capacity < 1:
        raise ValueError(f"buffer capacity must be a positive int, got {capacity!r}")
    if not _is_int(obs_dim) or obs_dim < 1:
        raise ValueError(f"buffer obs_dim must be a positive int, got {obs_dim!r}")
    data = Transition(
        obs=jnp.zeros((capacity, obs_dim), jnp.float32),
        action=jnp.zeros((capacity,), jnp.int32),
        reward=jnp.zeros((capacity,), jnp.float32),
        next_obs=jnp.zeros((capacity, obs_dim), jnp.float32),
        done=jnp.zeros((capacity,), jnp.float32),
    )
    return ReplayBuffer(data, jnp.zeros((), jnp.int32), jnp.zeros((), jnp.int32))


def buffer_add(
    buf: ReplayBuffer, transition: Transition, valid: Array | None = None
) -> ReplayBuffer:
    """Write one transition, or N stacked ones in order, overwriting the oldest when full.

    `valid` (N,) bool, optional: only the True rows are written (in order, contiguously); the
    driver uses it for simulations that have no previous state yet or have already finished.
    If more than C rows are valid, only the last C survive, as with N single adds.
    """
    capacity, obs_dim = buf.data.obs.shape
    obs = jnp.asarray(transition.obs)
    single = obs.ndim == 1
    if single:
        transition = jax.tree.map(lambda x: jnp.asarray(x)[None], transition)
    t = Transition(
        obs=jnp.asarray(transition.obs, jnp.float32),
        action=jnp.asarray(transition.action, jnp.int32),
        reward=jnp.asarray(transition.reward, jnp.float32),
        next_obs=jnp.asarray(transition.next_obs, jnp.float32),
        done=jnp.asarray(transition.done, jnp.float32),
    )
    n = t.obs.shape[0]
    for name in ("obs", "next_obs"):
        if getattr(t, name).shape != (n, obs_dim):
            raise ValueError(
                f"Transition.{name} must have shape ({obs_dim},) or (N, {obs_dim}), "
                f"got {getattr(transition, name).shape}"
            )
    for name in ("action", "reward", "done"):
        if getattr(t, name).shape != (n,):
            raise ValueError(
                f"Transition.{name} must have shape () or (N,) = ({n},), "
                f"got {jnp.shape(getattr(transition, name))}"
            )
    if valid is None:
        valid_b = jnp.ones((n,), bool)
    else:
        valid_b = jnp.asarray(valid, bool).reshape(-1) if single else jnp.asarray(valid, bool)
        if valid_b.shape != (n,):
            raise ValueError(f"valid must have shape ({n},), got {jnp.shape(valid)}")
    rank = jnp.cumsum(valid_b.astype(jnp.int32))  # 1-based position among valid rows
    n_valid = rank[-1]
    keep = valid_b & (n_valid - rank < capacity)  # of > C valid rows only the last C survive
    slots = jnp.where(keep, (buf.ptr + rank - 1) % capacity, capacity)  # capacity: dropped
    data = jax.tree.map(lambda store, new: store.at[slots].set(new, mode="drop"), buf.data, t)
    ptr = ((buf.ptr + n_valid) % capacity).astype(jnp.int32)
    size = jnp.minimum(buf.size + n_valid, capacity).astype(jnp.int32)
    return ReplayBuffer(data, ptr, size)


def buffer_sample(key: Array, buf: ReplayBuffer, batch_size: int) -> Transition:
    """`batch_size` transitions drawn uniformly, with replacement, from the filled slots.

    Sampling with replacement keeps the cost independent of C; from the second update on the
    buffer holds >= 64 distinct transitions, so duplicates in a batch are rare. Sampling an empty
    buffer returns slot 0 (zeros); callers gate on `size` (see `train_tick`).
    """
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree.map(lambda x: x[idx], buf.data)


# --------------------------------------------------------------------------------------------
# Learner


class TrainState(NamedTuple):
    params: Any  # online network variables
    target_params: Any  # target network variables
    opt_state: Any  # optax Adam state
    updates: Array  # () int32, gradient steps taken so far


def optimizer(cfg: DQNConfig) -> optax.GradientTransformation:
    """Adam with the SPEC 7 learning rate (optax defaults b1 0.9, b2 0.999, eps 1e-8)."""
    return optax.adam(cfg.learning_rate)


def train_init(key: Array, cfg: DQNConfig) -> TrainState:
    """Fresh online network, target = online, fresh Adam state."""
    params = network_init(key, cfg)
    return TrainState(
        params=params,
        target_params=jax.tree.map(jnp.copy, params),
        opt_state=optimizer(cfg).init(params),
        updates=jnp.zeros((), jnp.int32),
    )


class UpdateMetrics(NamedTuple):
    loss: Array  # () mean squared TD error before the step
    q_mean: Array  # () mean Q(s, a) of the batch
    target_mean: Array  # () mean TD target of the batch


def td_loss(
    params: Any, target_params: Any, batch: Transition, gamma: float
) -> tuple[Array, UpdateMetrics]:
    """mean_b (Q(s_b, a_b) - (r_b + gamma (1 - done_b) max_a' Q_target(s'_b, a')))^2."""
    q = q_values(params, batch.obs)  # (B, A)
    q_taken = jnp.take_along_axis(q, batch.action[:, None], axis=1)[:, 0]
    q_next = q_values(target_params, batch.next_obs).max(axis=1)
    target = batch.reward + gamma * (1.0 - batch.done) * q_next
    target = jax.lax.stop_gradient(target.astype(jnp.float32))
    loss = jnp.mean(jnp.square(q_taken - target))
    return loss, UpdateMetrics(loss, q_taken.mean(), target.mean())


def _update(
    cfg: DQNConfig, state: TrainState, batch: Transition
) -> tuple[TrainState, UpdateMetrics]:
    (_, metrics), grads = jax.value_and_grad(td_loss, has_aux=True)(
        state.params, state.target_params, batch, cfg.gamma
    )
    step, opt_state = optimizer(cfg).update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, step)
    updates = state.updates + 1
    sync = updates % cfg.target_sync == 0
    target_params = jax.tree.map(
        lambda online, target: jnp.where(sync, online, target), params, state.target_params
    )
    return TrainState(params, target_params, opt_state, updates), metrics


@functools.partial(jax.jit, static_argnums=0)
def update(
    cfg: DQNConfig, state: TrainState, batch: Transition
) -> tuple[TrainState, UpdateMetrics]:
    """One Adam step on the TD loss of `batch` (B transitions); copies online -> target every
    `cfg.target_sync` updates. Jitted; `cfg` is static. Returns (state, UpdateMetrics)."""
    return _update(cfg, state, batch)


# --------------------------------------------------------------------------------------------
# Epsilon schedule


def decay_episodes(cfg: DQNConfig, episodes: int) -> int:
    """round(eps_decay_fraction x episodes): 100 for 1,000 episodes, 50 for 500 (SPEC 7)."""
    if not _is_int(episodes) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    return round(cfg.eps_decay_fraction * episodes)


def epsilon(cfg: DQNConfig, episode: Array | int, episodes: int) -> Array:
    """Linear from eps_start at episode 0 to eps_end at episode round(0.1 episodes), then flat."""
    horizon = decay_episodes(cfg, episodes)
    if horizon == 0:
        return jnp.asarray(cfg.eps_end, jnp.float32)
    frac = jnp.clip(jnp.asarray(episode, jnp.float32) / horizon, 0.0, 1.0)
    return (cfg.eps_start + (cfg.eps_end - cfg.eps_start) * frac).astype(jnp.float32)


# --------------------------------------------------------------------------------------------
# One lockstep tick of W simulations (the driver's learning step)


class LearnerState(NamedTuple):
    """Everything the driver carries between decision ticks, apart from the simulations."""

    train: TrainState
    buffer: ReplayBuffer
    prev_obs: Array  # (W, O) input vector seen at the previous tick
    prev_action: Array  # (W,) int32 action chosen at the previous tick
    has_prev: Array  # (W,) bool, a previous tick exists in this episode


def learner_init(key: Array, cfg: DQNConfig, n_sims: int) -> LearnerState:
    """Fresh learner for W = n_sims simulations in lockstep."""
    if not _is_int(n_sims) or n_sims < 1:
        raise ValueError(f"n_sims must be a positive int, got {n_sims!r}")
    return LearnerState(
        train=train_init(key, cfg),
        buffer=buffer_init(cfg.buffer_capacity),
        prev_obs=jnp.zeros((n_sims, OBS_DIM), jnp.float32),
        prev_action=jnp.zeros((n_sims,), jnp.int32),
        has_prev=jnp.zeros((n_sims,), bool),
    )


def episode_reset(learner: LearnerState, slots: Array) -> LearnerState:
    """Forget the previous tick of the simulations in `slots` (W,) bool: a new episode starts."""
    return learner._replace(has_prev=learner.has_prev & ~jnp.asarray(slots, bool))


class TickMetrics(NamedTuple):
    n_updates: Array  # () updates done this tick
    loss: Array  # () mean loss over this tick's updates (0 if none)


def _train_tick(
    cfg: DQNConfig,
    key: Array,
    learner: LearnerState,
    obs_vec: Array,  # (W, O)
    rewards: Array,  # (W,) reward observed now for prev_action
    active: Array,  # (W,) bool, the simulation produced a decision tick now
    eps: Array,  # (W,) or () exploration rate
) -> tuple[LearnerState, Array, TickMetrics]:
    n_sims = learner.prev_obs.shape[0]
    if obs_vec.shape != (n_sims, OBS_DIM):
        raise ValueError(f"obs_vec must have shape ({n_sims}, {OBS_DIM}), got {obs_vec.shape}")
    if rewards.shape != (n_sims,) or active.shape != (n_sims,):
        raise ValueError(
            f"rewards and active must have shape ({n_sims},), got {rewards.shape}, {active.shape}"
        )
    k_update, k_act = jax.random.split(key)
    obs_vec = obs_vec.astype(jnp.float32)
    active = active.astype(bool)
    transitions = Transition(
        obs=learner.prev_obs,
        action=learner.prev_action,
        reward=rewards.astype(jnp.float32),
        next_obs=obs_vec,
        done=jnp.zeros((n_sims,), jnp.float32),
    )
    buf = buffer_add(learner.buffer, transitions, valid=active & learner.has_prev)

    # One update per decision of each active simulation (SPEC 7: one step per tick, per sim).
    def one_update(carry, xs):
        state, loss_sum, n_done = carry
        k, is_active = xs
        ready = is_active & (buf.size >= cfg.learning_starts)

        def do(state):
            batch = buffer_sample(k, buf, cfg.batch_size)
            new_state, metrics = _update(cfg, state, batch)
            return new_state, metrics.loss

        state, loss = jax.lax.cond(ready, do, lambda s: (s, jnp.zeros((), jnp.float32)), state)
        return (state, loss_sum + loss, n_done + ready.astype(jnp.int32)), None

    init = (learner.train, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32))
    (train, loss_sum, n_updates), _ = jax.lax.scan(
        one_update, init, (jax.random.split(k_update, n_sims), active)
    )
    eps = jnp.broadcast_to(jnp.asarray(eps, jnp.float32), (n_sims,))
    actions = jax.vmap(act, in_axes=(0, None, 0, 0))(
        jax.random.split(k_act, n_sims), train.params, obs_vec, eps
    )
    new = LearnerState(
        train=train,
        buffer=buf,
        prev_obs=jnp.where(active[:, None], obs_vec, learner.prev_obs),
        prev_action=jnp.where(active, actions, learner.prev_action),
        has_prev=learner.has_prev | active,
    )
    metrics = TickMetrics(n_updates, loss_sum / jnp.maximum(n_updates, 1))
    return new, actions, metrics


@functools.partial(jax.jit, static_argnums=0)
def train_tick(
    cfg: DQNConfig,
    key: Array,
    learner: LearnerState,
    obs_vec: Array,
    rewards: Array,
    active: Array,
    eps: Array,
) -> tuple[LearnerState, Array, TickMetrics]:
    """One decision tick of W simulations in lockstep (jitted, `cfg` static).

    For each active simulation with a previous tick, store (s_prev, a_prev, r_t, s_t, 0); then do
    one update per active simulation (sequentially, each on a fresh minibatch) once the buffer
    holds `learning_starts`; then pick epsilon-greedy actions with the updated network. Inactive
    slots (a finished simulation) store nothing, update nothing and keep their previous state.
    Returns (learner, actions (W,) int32, TickMetrics)."""
    return _train_tick(cfg, key, learner, obs_vec, rewards, active, eps)


# --------------------------------------------------------------------------------------------
# Controller adapter (the common controller interface: init, step)


class DQNControllerState(NamedTuple):
    last_action: Array  # () int32, the last greedy action (EW green before the first tick)


class DQNTrace(NamedTuple):
    q: Array  # (A,) Q-values of this observation
    action: Array  # () int32 greedy action


def controller_init(params: Any) -> DQNControllerState:
    del params
    return DQNControllerState(last_action=jnp.asarray(ACTION_EW_GREEN, jnp.int32))


def controller_step(
    params: Any, state: DQNControllerState, obs: Observation, key: Array
) -> tuple[DQNControllerState, Array, DQNTrace]:
    """Greedy argmax_a Q(s, a) for one simulation (SPEC 7: greedy at evaluation).

    ``params`` are the network variables (a policy checkpoint's params); ``key`` is unused.
    """
    del state, key
    vec = obs_vector(obs)
    if vec.shape != (OBS_DIM,):
        raise ValueError(
            f"dqn: obs fields must have shape (2,) (one simulation; vmap for more), got {vec.shape}"
        )
    q = q_values(params, vec)
    action = jnp.argmax(q).astype(jnp.int32)
    return DQNControllerState(action), action, DQNTrace(q, action)


def make_dqn() -> Controller:
    """The "dqn" controller of the registry: greedy policy, light re-asserted every tick."""
    return Controller(
        name="dqn", light_policy="every_tick", init=controller_init, step=controller_step
    )


# --------------------------------------------------------------------------------------------
# Checkpoint (de)serialisation: bytes only; the driver writes them to disk atomically


def checkpoint_to_bytes(cfg: DQNConfig, state: Any, meta: Mapping[str, Any] | None = None) -> bytes:
    """Serialise a pytree `state` with the config that produced it and JSON-able `meta`."""
    payload = {
        "format": CHECKPOINT_FORMAT,
        "config": json.dumps(config_to_dict(cfg), sort_keys=True),
        "config_hash": config_hash(cfg),
        "meta": json.dumps(dict(meta or {}), sort_keys=True),
        "state": flax.serialization.to_state_dict(jax.device_get(state)),
    }
    return flax.serialization.msgpack_serialize(payload)


def checkpoint_config(data: bytes) -> tuple[dict[str, Any], dict[str, Any]]:
    """(config dict, meta dict) stored in a checkpoint, without restoring its state."""
    payload = _checkpoint_payload(data)
    return json.loads(payload["config"]), json.loads(payload["meta"])


def _checkpoint_payload(data: bytes) -> dict[str, Any]:
    try:
        payload = flax.serialization.msgpack_restore(data)
    except Exception as err:
        raise ValueError(f"not a DQN checkpoint (msgpack decode failed: {err})") from err
    if not isinstance(payload, dict) or payload.get("format") != CHECKPOINT_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise ValueError(f"not a DQN checkpoint: format {found!r}, expected {CHECKPOINT_FORMAT!r}")
    return payload


def checkpoint_from_bytes(cfg: DQNConfig, template: Any, data: bytes) -> tuple[Any, dict]:
    """Restore (state, meta) into the structure of `template`.

    Raises ValueError naming every field where the checkpoint's config differs from `cfg`, and
    when the stored arrays do not fit the template.
    """
    payload = _checkpoint_payload(data)
    stored = json.loads(payload["config"])
    current = config_to_dict(cfg)
    missing = "<missing>"
    differing = [
        f"{name} (checkpoint {stored.get(name, missing)!r}, current {current.get(name, missing)!r})"
        for name in sorted(set(stored) | set(current))
        if stored.get(name, missing) != current.get(name, missing)
    ]
    if differing:
        raise ValueError(
            "checkpoint was trained with a different DQN config; differing fields: "
            + "; ".join(differing)
        )
    try:
        state = flax.serialization.from_state_dict(template, payload["state"])
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"checkpoint state does not match the template: {err}") from err
    bad = [
        f"{jax.tree_util.keystr(path)}: checkpoint {np.shape(a)}, template {np.shape(b)}"
        for (path, a), b in zip(
            jax.tree_util.tree_flatten_with_path(state)[0], jax.tree.leaves(template), strict=True
        )
        if np.shape(a) != np.shape(b)
    ]
    if bad:
        raise ValueError("checkpoint array shapes do not match the template: " + "; ".join(bad))
    state = jax.tree.map(lambda a, b: jnp.asarray(a, dtype=jnp.asarray(b).dtype), state, template)
    return state, json.loads(payload["meta"])


__all__ = [
    "CHECKPOINT_FORMAT",
    "FEATURES",
    "OBS_DIM",
    "DQNConfig",
    "DQNControllerState",
    "DQNTrace",
    "LearnerState",
    "QNetwork",
    "ReplayBuffer",
    "TickMetrics",
    "TrainState",
    "Transition",
    "UpdateMetrics",
    "act",
    "buffer_add",
    "buffer_init",
    "buffer_sample",
    "checkpoint_config",
    "checkpoint_from_bytes",
    "checkpoint_to_bytes",
    "config_from_dict",
    "config_hash",
    "config_to_dict",
    "controller_init",
    "controller_step",
    "decay_episodes",
    "episode_reset",
    "epsilon",
    "learner_init",
    "make_dqn",
    "network_init",
    "obs_vector",
    "optimizer",
    "q_values",
    "reward",
    "td_loss",
    "train_init",
    "train_tick",
    "update",
]
