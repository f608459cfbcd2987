"""Feeding a recorded sequence of observations through a controller: one `lax.scan` over ticks.

Written for one simulation, key first; batch over seeds with
``jax.vmap(lambda k, o, v: replay(k, controller, params, o, v))``. Ticks where ``valid`` is False
(padding for runs with fewer ticks) leave the controller state unchanged; their actions and traces
are still returned and should be ignored by the caller.

Shapes: T ticks, D = 2 directions.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp

from traffic_control.controller import Controller
from traffic_control.types import Observation

Array = jax.Array


def replay(
    key: Array, controller: Controller, params: Any, observations: Observation, valid: Array
) -> tuple[Array, Any]:
    """Returns (actions (T,) int32, traces stacked over T) for one run.

    ``observations`` has leaves of shape (T, D); ``valid`` is (T,) bool; ``key`` is this run's
    key, from which each tick's key is `traffic_control.sensor.tick_key`-style ``fold_in(key, t)``.
    """
    num_ticks = jnp.shape(valid)[0]
    for field in ("count", "co2", "bus"):
        shape = jnp.shape(getattr(observations, field))
        if shape != (num_ticks, 2):
            raise ValueError(
                f"replay: observations.{field} must have shape (T, 2) = "
                f"({num_ticks}, 2), got {shape}"
            )

    def body(state: Any, xs: tuple[Observation, Array, Array]) -> tuple[Any, tuple[Array, Any]]:
        obs, ok, t = xs
        new_state, action, trace = controller.step(jax.random.fold_in(key, t), params, state, obs)
        state = jax.tree.map(lambda new, old: jnp.where(ok, new, old), new_state, state)
        return state, (action, trace)

    ticks = jnp.arange(num_ticks, dtype=jnp.uint32)
    _, (actions, traces) = jax.lax.scan(body, controller.init(params), (observations, valid, ticks))
    return actions, traces
