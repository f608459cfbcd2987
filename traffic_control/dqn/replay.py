"""The replay buffer (SPEC 7: 50,000 transitions, uniform minibatches): a pytree ring buffer.

Shapes: C = capacity, O = input features, N = transitions in one add, B = minibatch.
Hand-written rather than a library's: it is a few array writes, and its exact sampling (uniform
with replacement over the filled slots, one `randint`) is what the shipped checkpoints were
trained with.
"""

from __future__ import annotations

from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from traffic_control.dqn.network import OBS_DIM

Array = jax.Array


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


def _positive_int(value: Any) -> bool:
    return isinstance(value, int | np.integer) and not isinstance(value, bool) and value >= 1


def buffer_init(capacity: int, obs_dim: int = OBS_DIM) -> ReplayBuffer:
    """An empty ring buffer of `capacity` slots."""
    if not _positive_int(capacity):
        raise ValueError(f"buffer capacity must be a positive int, got {capacity!r}")
    if not _positive_int(obs_dim):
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
    trainer uses it for simulations that have no previous state yet or have already finished.
    If more than C rows are valid, only the last C survive, as with N single adds.
    """
    capacity, obs_dim = buf.data.obs.shape
    single = jnp.ndim(transition.obs) == 1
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

    Sampling with replacement keeps the cost independent of C; duplicates in a batch are rare
    once the buffer holds more than a few minibatches. Sampling an empty buffer returns slot 0
    (zeros); callers gate on `size` (see `learner.train_tick`).
    """
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree.map(lambda x: x[idx], buf.data)
