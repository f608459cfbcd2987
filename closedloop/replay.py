"""Published trace files replayed through a controller: every seed in one jitted, vmapped scan."""

from __future__ import annotations

import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from closedloop.traces import read_traces, stack_runs
from traffic_control.replay import replay
from traffic_control.types import Observation


def replay_file(path: str | Path, controller, params):
    """Returns (runs, batch, actions (R, T), traces, seconds of the timed call, compile seconds)."""
    runs = read_traces(path)
    batch = stack_runs(runs)
    obs = Observation(
        jnp.asarray(batch["count"]), jnp.asarray(batch["co2"]), jnp.asarray(batch["bus"])
    )
    valid = jnp.asarray(batch["valid"])
    keys = jax.vmap(jax.random.key)(jnp.asarray([r.seed for r in runs]))
    fn = jax.jit(jax.vmap(lambda o, v, k: replay(k, controller, params, o, v)))
    start = time.perf_counter()
    compiled = fn.lower(obs, valid, keys).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    actions, traces = jax.block_until_ready(compiled(obs, valid, keys))
    run_s = time.perf_counter() - start
    return runs, batch, np.asarray(actions), traces, run_s, compile_s
