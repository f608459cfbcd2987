"""The full agent step with learning, aifjax vs pymdp 1.0 (a case of ``perf.efe``).

One step = infer states + infer policies (every one-step policy of the two control factors) +
Dirichlet learning of the likelihoods and the transitions (from the posterior pair around the
previous action) + action selection + the next prior through the learned transitions, on a
categorical model of the paper's size (2 factors x 6 states, 6 outcomes each, 2 actions per
factor), each of the batch's agents learning its own parameters: aifjax's ``mdp_agent`` step
(vmapped, the model shared) and pymdp's ``infer_states`` + ``infer_policies`` +
``infer_parameters`` + ``sample_action`` + ``update_empirical_prior`` (batched agent).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from typing import Any

import numpy as np

NAME = "learning_step"


def _arrays(seed: int = 0):
    rng = np.random.default_rng(seed)
    a = [rng.dirichlet(np.ones(6), size=6).T for _ in range(2)]  # (O, S) per factor
    b = [rng.dirichlet(np.ones(6), size=(6, 2)).transpose(2, 0, 1) for _ in range(2)]  # (S', S, U)
    c = [np.log(rng.dirichlet(np.ones(6))) for _ in range(2)]
    d = [np.full(6, 1.0 / 6) for _ in range(2)]
    return a, b, c, d


def aifjax_learning(batch: int):
    """(jitted batched step, its arguments)."""
    import jax
    import jax.numpy as jnp

    from aifjax import mdp
    from aifjax.mdp_agent import DiscreteAgentConfig, make_discrete_agent

    a, b, c, d = _arrays()
    st, model = mdp.from_pymdp(a, b, c, d)
    # fewer kernels per step for one unbatched call; matmul kernels once batched
    st = dataclasses.replace(st, contract="fused" if batch == 1 else "dot")
    learned = mdp.Learned(
        tuple(jnp.asarray(x * 4.0) for x in model.likelihoods),
        tuple(jnp.asarray(x * 4.0) for x in model.transitions),
    )
    agent = make_discrete_agent(st, DiscreteAgentConfig(depth=1))
    state = jax.tree.map(
        lambda x: jnp.broadcast_to(x, (batch, *x.shape)), agent.init(model, learned)
    )
    step = jax.jit(jax.vmap(agent.step, in_axes=(0, None, 0, 0)))
    obs = jnp.asarray(np.random.default_rng(1).integers(0, 6, size=(batch, 2)), jnp.int32)
    keys = jax.random.split(jax.random.key(0), batch)
    # one step first so that every agent has a previous posterior and action to learn from
    state, _, _ = step(keys, model, state, obs)
    return step, (keys, model, state, obs)


def pymdp_learning(batch: int):
    """(jitted batched step, its arguments)."""
    import jax
    import jax.numpy as jnp
    from pymdp.agent import Agent

    a, b, c, d = _arrays()

    def rep(xs):
        return [jnp.broadcast_to(jnp.asarray(x), (batch, *np.shape(x))) for x in xs]

    agent = Agent(
        rep(a),
        rep(b),
        rep(c),
        rep(d),
        pA=rep([x * 4.0 for x in a]),
        pB=rep([x * 4.0 for x in b]),
        A_dependencies=[[0], [1]],
        B_dependencies=[[0], [1]],
        policy_len=1,
        batch_size=batch,
        learn_A=True,
        learn_B=True,
    )

    def step(agent, obs, prior, qs_prev, action_prev, key):
        qs = agent.infer_states(obs, prior)
        q_pi, _ = agent.infer_policies(qs)
        beliefs = jax.tree.map(lambda x, y: jnp.concatenate([x, y], axis=1), qs_prev, qs)
        agent = agent.infer_parameters(qs, obs, action_prev[:, None], beliefs_B=beliefs)
        action = agent.sample_action(q_pi, rng_key=jax.random.split(key, batch))
        return agent, action, agent.update_empirical_prior(action, qs), qs

    step = jax.jit(step)
    obs = [jnp.asarray(np.random.default_rng(1).integers(0, 6, size=(batch, 1))) for _ in "ab"]
    qs0 = [x[:, None] for x in agent.D]
    with jax.numpy_rank_promotion("allow"):
        agent1, action, prior, qs = step(
            agent, obs, agent.D, qs0, jnp.zeros((batch, 2), jnp.int32), jax.random.key(0)
        )
    return step, (agent1, obs, prior, qs, action, jax.random.key(1))


def learning_cases(batches, repeats: int, have_pymdp: bool, add: Callable[..., Any]) -> None:
    """Time both implementations at each batch size (``add`` as in ``perf.efe.run``)."""
    import jax

    from perf.timing import time_jax

    for batch in batches:
        step, args = aifjax_learning(batch)
        c, us = time_jax(step, args, repeats)
        add("aifjax", NAME, batch, us, c)
        if have_pymdp:
            pstep, pargs = pymdp_learning(batch)
            with jax.numpy_rank_promotion("allow"):  # pymdp broadcasts implicitly
                c, us = time_jax(pstep, pargs, repeats)
            add("pymdp", NAME, batch, us, c)
