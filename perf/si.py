"""Sophisticated inference at depth 3: time per planning step of aifjax and pymdp 1.0.

``si_depth3_timing`` times ``aifjax.sophisticated.sophisticated_search`` (jitted, vmapped over a
batch of beliefs) and pymdp's ``si_policy_search`` (its own jitted search, which scans over the
agents of a batched ``Agent``) on the same world and settings, from the flat initial beliefs.
"""

from __future__ import annotations

from collections.abc import Sequence

import jax
import jax.numpy as jnp

from aifjax.sophisticated import SIConfig, sophisticated_search
from perf import planners
from perf.timing import time_jax

DEPTH3 = SIConfig(horizon=3)  # pymdp's defaults otherwise


def si_depth3_timing(
    batch_sizes: Sequence[int] = (1, 64),
    repeats: int = 5,
    world: str = "tmaze",
    config: SIConfig = DEPTH3,
) -> list[dict]:
    """Per batch size: compile s and median us of a planning step, aifjax's and pymdp's."""
    from pymdp.agent import Agent

    w = getattr(planners, world)()
    st, model = planners._model(w)
    ours = jax.jit(jax.vmap(lambda qs: sophisticated_search(st, model, qs, config).q_pi))
    search = planners.pymdp_si_search(config)
    rows = []
    for b in batch_sizes:
        qs = tuple(jnp.broadcast_to(jnp.asarray(d), (b, d.shape[0])) for d in w.D)

        def batch(xs, b=b):
            return [jnp.broadcast_to(jnp.asarray(x), (b, *x.shape)) for x in xs]

        agent = Agent(
            batch(w.A),
            batch(w.B),
            batch(w.C),
            batch(w.D),
            A_dependencies=w.A_dependencies,
            B_dependencies=w.B_dependencies,
            policy_len=1,
            batch_size=b,
        )
        theirs_qs = [q[:, None] for q in qs]
        first, (median, _) = time_jax(ours, (qs,), repeats)
        with jax.numpy_rank_promotion("allow"):  # pymdp broadcasts implicitly
            p_first, (p_median, _) = time_jax(
                lambda a, q: search(a, q)[0], (agent, theirs_qs), repeats
            )
        rows.append(
            {
                "world": world,
                "batch": b,
                "aifjax_compile_s": first,
                "aifjax_us": median,
                "pymdp_compile_s": p_first,
                "pymdp_us": p_median,
                "speedup": p_median / median,
            }
        )
    return rows
