"""The DQN learner (SPEC 7): TD update, epsilon schedule, one lockstep tick of W simulations.

Shapes: O = input features, A = actions, B = minibatch, W = simulations stepped in lockstep,
K agents per simulation (a network's lights; none at the junction).

The Q-learning itself (replay, TD loss, target sync, optax update, the lockstep tick) is written
once for any Q-function and policy: `td_loss_with`, `apply_update`, `q_learning_tick`;
traffic_control.idqn (RESCO.md 8) runs the same code with its network, masks and Huber loss.

- Adam (optax, lr 1e-3) on the mean squared TD error against r + gamma max_a' Q_target(s', a').
- The target network is copied every `target_sync` updates (`optax.periodic_update`). SPEC 7
  counts 360 "decisions"; there is one update per decision once the buffer holds 64 transitions,
  so counting updates shifts each sync by those first ~64 decisions only.
- Epsilon linear from 1.0 to 0.05 over the first round(0.1 x episodes) episodes, then 0.05.
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from traffic_control.dqn.config import DQNConfig
from traffic_control.dqn.network import OBS_DIM, act, network_init, q_values
from traffic_control.dqn.replay import (
    ReplayBuffer,
    Transition,
    buffer_add,
    buffer_init,
    buffer_sample,
)

Array = jax.Array


class TrainState(NamedTuple):
    params: Any  # online network variables
    target_params: Any  # target network variables
    opt_state: Any  # optax Adam state
    updates: Array  # () int32, gradient steps taken so far


def optimizer(cfg: DQNConfig) -> optax.GradientTransformation:
    """Adam with the SPEC 7 learning rate (optax defaults b1 0.9, b2 0.999, eps 1e-8)."""
    return optax.adam(cfg.learning_rate)


def train_state(params: Any, tx: optax.GradientTransformation) -> TrainState:
    """Online network `params`, target = online, a fresh optimiser state, no updates yet."""
    return TrainState(
        params=params,
        target_params=jax.tree.map(jnp.copy, params),
        opt_state=tx.init(params),
        updates=jnp.zeros((), jnp.int32),
    )


def train_init(key: Array, cfg: DQNConfig) -> TrainState:
    """Fresh online network, target = online, fresh Adam state."""
    return train_state(network_init(key, cfg), optimizer(cfg))


class UpdateMetrics(NamedTuple):
    loss: Array  # () mean squared TD error before the step
    q_mean: Array  # () mean Q(s, a) of the batch
    target_mean: Array  # () mean TD target of the batch


def td_loss(
    params: Any, target_params: Any, batch: Transition, gamma: float
) -> tuple[Array, UpdateMetrics]:
    """mean_b (Q(s_b, a_b) - (r_b + gamma (1 - done_b) max_a' Q_target(s'_b, a')))^2."""
    return td_loss_with(q_values, params, target_params, batch, gamma)


def td_loss_with(
    q_fn: Callable[[Any, Array], Array],
    params: Any,
    target_params: Any,
    batch: Transition,
    gamma: float,
    *,
    huber: bool = False,
    next_mask: Array | None = None,
) -> tuple[Array, UpdateMetrics]:
    """`td_loss` for any Q-function ``q_fn(params, obs (B, O)) -> (B, A)``: the batch mean of the
    squared TD error, or of its Huber loss (delta 1, pfrl's ``clip_delta``) with ``huber``;
    ``next_mask`` (B, A) bool restricts the max over a' to the next state's valid actions."""
    q = q_fn(params, batch.obs)  # (B, A)
    q_taken = jnp.take_along_axis(q, batch.action[:, None], axis=1)[:, 0]
    q_next_all = q_fn(target_params, batch.next_obs)
    if next_mask is not None:
        q_next_all = jnp.where(next_mask, q_next_all, -jnp.inf)
    q_next = q_next_all.max(axis=1)
    target = batch.reward + gamma * (1.0 - batch.done) * q_next
    target = jax.lax.stop_gradient(target.astype(jnp.float32))
    if huber:
        loss = optax.huber_loss(q_taken, target, delta=1.0).mean()
    else:
        loss = optax.squared_error(q_taken, target).mean()
    return loss, UpdateMetrics(loss, q_taken.mean(), target.mean())


def apply_update(
    loss_fn: Callable[[Any, Any, Transition], tuple[Array, UpdateMetrics]],
    tx: optax.GradientTransformation,
    target_sync: int,
    state: TrainState,
    batch: Transition,
) -> tuple[TrainState, UpdateMetrics]:
    """One optimiser step on ``loss_fn(params, target_params, batch)``; the target network is
    copied from the online one every ``target_sync`` updates (`optax.periodic_update`)."""
    (_, metrics), grads = jax.value_and_grad(loss_fn, has_aux=True)(
        state.params, state.target_params, batch
    )
    step, opt_state = tx.update(grads, state.opt_state, state.params)
    params = optax.apply_updates(state.params, step)
    updates = state.updates + 1
    target_params = optax.periodic_update(params, state.target_params, updates, target_sync)
    return TrainState(params, target_params, opt_state, updates), metrics


def _update(
    cfg: DQNConfig, state: TrainState, batch: Transition
) -> tuple[TrainState, UpdateMetrics]:
    def loss_fn(params, target_params, batch):
        return td_loss(params, target_params, batch, cfg.gamma)

    return apply_update(loss_fn, optimizer(cfg), cfg.target_sync, state, batch)


@functools.partial(jax.jit, static_argnums=0)
def update(
    cfg: DQNConfig, state: TrainState, batch: Transition
) -> tuple[TrainState, UpdateMetrics]:
    """One Adam step on the TD loss of `batch` (B transitions); copies online -> target every
    `cfg.target_sync` updates. Jitted; `cfg` is static. Returns (state, UpdateMetrics)."""
    return _update(cfg, state, batch)


def decay_episodes(cfg: DQNConfig, episodes: int) -> int:
    """round(eps_decay_fraction x episodes): 100 for 1,000 episodes, 50 for 500 (SPEC 7)."""
    if not isinstance(episodes, int | np.integer) or isinstance(episodes, bool) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    return round(cfg.eps_decay_fraction * episodes)


def epsilon(cfg: DQNConfig, episode: Array | int, episodes: int) -> Array:
    """Linear from eps_start at episode 0 to eps_end at episode round(0.1 episodes), then flat.

    Written out rather than `optax.linear_schedule`, which evaluates (start - end)(1 - t/T) + end
    and so rounds differently in float32 (its plateau is float32(0.05), this one's
    1 - float32(0.95), 3 ulps above): the shipped checkpoints were trained with these floats.
    """
    horizon = decay_episodes(cfg, episodes)
    if horizon == 0:
        return jnp.asarray(cfg.eps_end, jnp.float32)
    frac = jnp.clip(jnp.asarray(episode, jnp.float32) / horizon, 0.0, 1.0)
    return (cfg.eps_start + (cfg.eps_end - cfg.eps_start) * frac).astype(jnp.float32)


class LearnerState(NamedTuple):
    """Everything a trainer carries between decision ticks, apart from the simulations. K is
    absent for the junction's one agent per simulation, L lights for a network's shared one."""

    train: TrainState
    buffer: ReplayBuffer
    prev_obs: Array  # (W, [K,] O) input vectors seen at the previous tick
    prev_action: Array  # (W, [K]) int32 actions chosen at the previous tick
    has_prev: Array  # (W,) bool, a previous tick exists in this episode


def learner_state(train: TrainState, buffer: ReplayBuffer, agents: tuple[int, ...]) -> LearnerState:
    """A learner with no previous tick for ``agents`` = (W,) or (W, K) acting slots."""
    return LearnerState(
        train=train,
        buffer=buffer,
        prev_obs=jnp.zeros((*agents, buffer.data.obs.shape[1]), jnp.float32),
        prev_action=jnp.zeros(agents, jnp.int32),
        has_prev=jnp.zeros(agents[:1], bool),
    )


def learner_init(key: Array, cfg: DQNConfig, n_sims: int) -> LearnerState:
    """Fresh learner for W = n_sims simulations in lockstep."""
    if not isinstance(n_sims, int | np.integer) or isinstance(n_sims, bool) or n_sims < 1:
        raise ValueError(f"n_sims must be a positive int, got {n_sims!r}")
    return learner_state(train_init(key, cfg), buffer_init(cfg.buffer_capacity), (n_sims,))


def episode_reset(learner: LearnerState, slots: Array) -> LearnerState:
    """Forget the previous tick of the simulations in `slots` (W,) bool: a new episode starts."""
    return learner._replace(has_prev=learner.has_prev & ~jnp.asarray(slots, bool))


class TickMetrics(NamedTuple):
    n_updates: Array  # () updates done this tick
    loss: Array  # () mean loss over this tick's updates (0 if none)


def q_learning_tick(
    update: Callable[[TrainState, Transition], tuple[TrainState, UpdateMetrics]],
    policy: Callable[[Array, Any, Array, Array], Array],
    key: Array,
    learner: LearnerState,
    obs_vec: Array,  # (W, [K,] O)
    rewards: Array,  # (W, [K]) observed now for prev_action
    terminal: Array,  # (W,) bool, this is the episode's last decision
    active: Array,  # (W,) bool, the simulation produced a decision tick now
    eps: Array,  # (W,) or () exploration rate
    *,
    batch_size: int,
    learning_starts: int,
    per_decision: bool,
) -> tuple[LearnerState, Array, TickMetrics]:
    """One decision tick of W simulations in lockstep, the Q-learning both DQNs share.

    Store (s_prev, a_prev, r, s, terminal) of every agent of the active simulations that have a
    previous tick; then one `update` per simulation, in order, each on a fresh minibatch of
    ``batch_size`` once the buffer holds ``learning_starts``: per active simulation with
    ``per_decision`` (SPEC 7: one step per decision), else per stored transition (pfrl updates in
    `observe`, not at an episode's first observation); then ``policy(key, params, obs_vec, eps)
    -> actions (W, [K])`` with the updated network. Inactive slots store nothing, update nothing
    and keep their previous state; a terminal tick ends the slot's episode."""
    agents = learner.prev_action.shape
    n_sims, obs_dim = agents[0], learner.prev_obs.shape[-1]
    k_update, k_act = jax.random.split(key)
    obs_vec = obs_vec.astype(jnp.float32)
    active = active.astype(bool)
    stored = active & learner.has_prev
    per_agent = functools.partial(jnp.broadcast_to, shape=agents[::-1])
    transitions = Transition(
        obs=learner.prev_obs.reshape(-1, obs_dim),
        action=learner.prev_action.reshape(-1),
        reward=rewards.astype(jnp.float32).reshape(-1),
        next_obs=obs_vec.reshape(-1, obs_dim),
        done=per_agent(terminal.astype(jnp.float32)).T.reshape(-1),
    )
    buf = buffer_add(learner.buffer, transitions, valid=per_agent(stored).T.reshape(-1))

    def one_update(carry, xs):
        state, loss_sum, n_done = carry
        k, is_active = xs
        ready = is_active & (buf.size >= learning_starts)

        def do(state):
            new_state, metrics = update(state, buffer_sample(k, buf, batch_size))
            return new_state, metrics.loss

        state, loss = jax.lax.cond(ready, do, lambda s: (s, jnp.zeros((), jnp.float32)), state)
        return (state, loss_sum + loss, n_done + ready.astype(jnp.int32)), None

    init = (learner.train, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32))
    (train, loss_sum, n_updates), _ = jax.lax.scan(
        one_update, init, (jax.random.split(k_update, n_sims), active if per_decision else stored)
    )
    actions = policy(k_act, train.params, obs_vec, eps)
    slot = active.reshape(n_sims, *[1] * (obs_vec.ndim - 1))
    new = LearnerState(
        train=train,
        buffer=buf,
        prev_obs=jnp.where(slot, obs_vec, learner.prev_obs),
        prev_action=jnp.where(slot[..., 0], actions, learner.prev_action),
        has_prev=(learner.has_prev | active) & ~(active & terminal.astype(bool)),
    )
    return new, actions, TickMetrics(n_updates, loss_sum / jnp.maximum(n_updates, 1))


def _greedy_or_random(key: Array, params: Any, obs_vec: Array, eps: Array) -> Array:
    """(W,) epsilon-greedy actions of the junction's W simulations, one key each."""
    n_sims = obs_vec.shape[0]
    eps = jnp.broadcast_to(jnp.asarray(eps, jnp.float32), (n_sims,))
    return jax.vmap(act, in_axes=(0, None, 0, 0))(jax.random.split(key, n_sims), params, obs_vec,
                                                  eps)  # fmt: skip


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
    # Episodes end by time, not by failure: no transition is terminal (SPEC 7).
    return q_learning_tick(
        functools.partial(_update, cfg), _greedy_or_random, key, learner, obs_vec, rewards,
        jnp.zeros((n_sims,), bool), active, eps, batch_size=cfg.batch_size,
        learning_starts=cfg.learning_starts, per_decision=True,
    )  # fmt: skip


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
