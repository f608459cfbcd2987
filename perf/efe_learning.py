"""The full agent step on pymdp's examples, aifjax vs pymdp 1.0 (cases of ``perf.efe``).

One step = the prior through the previous action + infer states + infer policies + Dirichlet
learning + action selection, on pymdp's T-maze (3 modalities over 2 factors: mean-field FPI,
16 sweeps; depth-2 policies; learning the likelihoods) and grid world (3 x 3, one factor: exact
inference; depth 1; learning the transitions, with the novelty term in G), the models of
``perf.pymdp_examples`` in float32, every agent of the batch learning its own parameters:

- aifjax: ``aifjax.mdp_agent``'s step, ``jit(vmap(step))`` with the model shared;
- pymdp: ``pymdp.envs.rollout.infer_and_plan`` (its own one-step loop body: empirical prior,
  ``infer_states``, ``infer_policies``, ``infer_parameters``, ``sample_action``) under ``jit``
  on a batched ``Agent`` (pymdp vmaps its methods over the batch itself).

Both run with x64 off (pymdp builds float32 models; the same number of FPI sweeps and policies).
Peak memory is XLA's own estimate for the compiled step (``memory_analysis()``: arguments +
outputs + temporaries - aliased), not a process measurement; the kernel counts come from its
optimised HLO. ``stage_cases`` times each stage
alone (infer, plan, learn) to show where a step's time goes.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

EXAMPLES = ("tmaze", "grid_world")


def _example(name: str):
    from perf import pymdp_examples as px

    ex = {"tmaze": px.tmaze, "grid_world": px.grid_world}[name]()
    f32 = lambda xs: None if xs is None else [np.asarray(x, np.float32) for x in xs]  # noqa: E731
    return ex, {k: f32(getattr(ex, k)) for k in ("A", "B", "C", "D", "pA", "pB")}


def _obs(ex, batch: int, seed: int = 1) -> np.ndarray:
    rng = np.random.default_rng(seed)
    return np.stack([rng.integers(0, np.shape(a)[0], size=batch) for a in ex.A], axis=1)


def aifjax_step(name: str, batch: int):
    """(jitted batched step, its arguments after one step, the aifjax pieces)."""
    import jax
    import jax.numpy as jnp

    from aifjax import mdp
    from aifjax.mdp_agent import make_discrete_agent

    ex, arr = _example(name)
    model = mdp.from_pymdp(
        arr["A"], arr["B"], arr["C"], arr["D"], ex.A_dependencies, ex.B_dependencies
    )
    learned = mdp.Learned(
        tuple(None if p is None else jnp.asarray(p) for p in arr["pA"] or [None] * len(ex.A)),
        tuple(
            None if p is None else jnp.asarray(np.moveaxis(p, (0, -1), (-1, 0)))
            for p in arr["pB"] or [None] * len(ex.B)
        ),
    )
    model = mdp.learned_model(model, learned)
    agent = make_discrete_agent(model, ex.config)
    state = jax.tree.map(
        lambda x: jnp.broadcast_to(x, (batch, *x.shape)), agent.init(model, learned)
    )
    step = jax.jit(jax.vmap(agent.step, in_axes=(0, None, 0, 0)))
    obs = jnp.asarray(_obs(ex, batch), jnp.int32)
    keys = jax.random.split(jax.random.key(0), batch)
    # one step first, so that every agent has a previous posterior and action to learn from
    state, _, _ = step(keys, model, state, obs)
    return step, (keys, model, state, obs), (ex, agent)


def pymdp_step(name: str, batch: int):
    """(jitted batched ``infer_and_plan``, its arguments after one step, the agent)."""
    import jax
    import jax.numpy as jnp
    from pymdp.agent import Agent
    from pymdp.envs.rollout import infer_and_plan

    ex, arr = _example(name)

    def rep(xs):
        return None if xs is None else [jnp.broadcast_to(x, (batch, *x.shape)) for x in xs]

    def mean(xs, ps):
        ps = ps or [None] * len(xs)
        return [x if p is None else p / p.sum(0) for x, p in zip(xs, ps, strict=True)]

    agent = Agent(
        rep(mean(arr["A"], arr["pA"])),
        rep(mean(arr["B"], arr["pB"])),
        rep(arr["C"]),
        rep(arr["D"]),
        pA=rep(arr["pA"]),
        pB=rep(arr["pB"]),
        A_dependencies=ex.A_dependencies,
        B_dependencies=ex.B_dependencies,
        policy_len=ex.config.depth,
        gamma=ex.config.gamma,
        num_iter=ex.config.num_iter,
        learn_A=arr["pA"] is not None,
        learn_B=arr["pB"] is not None,
        use_param_info_gain=ex.config.novelty,
        action_selection="deterministic",
        batch_size=batch,
    )
    step = jax.jit(infer_and_plan)
    obs = [jnp.asarray(o[:, None]) for o in _obs(ex, batch).T]
    qs0 = [x[:, None] for x in agent.D]
    no_action = -jnp.ones((batch, len(ex.B)), jnp.int32)
    with jax.numpy_rank_promotion("allow"):  # pymdp broadcasts implicitly
        agent1, action, qs, _ = step(agent, qs0, obs, no_action, jax.random.key(0))
    return step, (agent1, qs, obs, action, jax.random.key(1)), agent


def compiled_facts(fn, args) -> tuple[int, dict[str, int]]:
    """(peak bytes, kernel counts) of the compiled call. Peak: XLA's estimate of its live memory,
    arguments + outputs + temporaries less the outputs aliased onto arguments (-1 where the
    backend has no analysis). Kernels: the fusions the optimised HLO launches (in the entry and
    in loop bodies), of which library (YNNPACK) fusions, and its while loops."""
    import re

    import jax

    with jax.numpy_rank_promotion("allow"):
        compiled = fn.lower(*args).compile()
    m = compiled.memory_analysis()
    peak = -1
    if m is not None:
        peak = int(
            m.argument_size_in_bytes
            + m.output_size_in_bytes
            + m.temp_size_in_bytes
            - m.alias_size_in_bytes
        )
    text = compiled.as_text()
    launches = re.findall(r"= \S+ fusion\(.*", text)
    counts = {
        "fusions": len(launches),
        "library_fusions": sum("__ynn_fusion" in line for line in launches),
        "while_loops": len(re.findall(r"= \S+ while\(", text)),
    }
    return peak, counts


def step_cases(batches, repeats: int, have_pymdp: bool, add: Callable[..., Any]) -> None:
    """Time both implementations on each example at each batch size (``add`` as in
    ``perf.efe.run``, with ``compiled_facts``)."""
    import time

    import jax

    from perf.timing import time_jax

    builders = {"aifjax": aifjax_step, "pymdp": pymdp_step}
    with jax.enable_x64(False), jax.numpy_rank_promotion("allow"):  # pymdp broadcasts implicitly
        for name in EXAMPLES:
            for batch in batches:
                for impl in ("aifjax", "pymdp") if have_pymdp else ("aifjax",):
                    t0 = time.perf_counter()
                    step, args, _ = builders[impl](name, batch)  # compiles and runs one step
                    first = time.perf_counter() - t0
                    _, us = time_jax(step, args, repeats)
                    peak, kernels = compiled_facts(step, args)
                    add(impl, f"{name}_step", batch, us, first, peak=peak, kernels=kernels)


def stage_fns(name: str, batch: int):
    """{stage: (jitted aifjax fn, args), ...} and the same for pymdp, each stage of one step
    alone on the state after one step: infer (states), plan (every policy's G and q(pi)),
    learn (the Dirichlet update)."""
    import jax

    from aifjax import mdp
    from aifjax.policy import policy_posterior

    step, (keys, model, state, obs), (ex, agent) = aifjax_step(name, batch)
    cfg = ex.config
    pols = agent.policies
    current = jax.vmap(mdp.learned_model, in_axes=(None, 0))(model, state.learned)
    qs = jax.vmap(lambda m, p, o: mdp.infer_states(m, p, o, cfg.num_iter))(
        current, state.prior, obs
    )

    def plan(m, q, learned):
        terms = mdp.all_policies_efe(m, q, pols, learned if cfg.novelty else None)
        return policy_posterior(terms.g, cfg.gamma)

    def learn(s, o, q):
        return mdp.learn(
            model, s.learned, o, q, s.posterior, s.action, lr_a=cfg.lr_a, lr_b=cfg.lr_b
        )

    ours = {
        "infer": (
            jax.jit(jax.vmap(lambda m, s, o: mdp.infer_states(m, s.prior, o, cfg.num_iter))),
            (current, state, obs),
        ),
        "plan": (jax.jit(jax.vmap(plan)), (current, qs, state.learned)),
        "learn": (jax.jit(jax.vmap(learn)), (state, obs, qs)),
        "step": (step, (keys, model, state, obs)),
    }
    pstep, (pagent, pqs, pobs, paction, pkey), _ = pymdp_step(name, batch)
    prior = pagent.update_empirical_prior(paction, pqs)
    with jax.numpy_rank_promotion("allow"):
        pq = pagent.infer_states(pobs, prior)
    beliefs = jax.tree.map(lambda x, y: np.concatenate([x, y], axis=1), pqs, pq)
    theirs = {
        "infer": (jax.jit(lambda a, o, p: a.infer_states(o, p)), (pagent, pobs, prior)),
        "plan": (jax.jit(lambda a, q: a.infer_policies(q)), (pagent, pq)),
        "learn": (
            jax.jit(lambda a, q, o, u, b: a.infer_parameters(q, o, u, beliefs_B=b)),
            # as infer_and_plan passes them: the action pairs for B, the last action for A only
            (pagent, pq, pobs, paction[:, None] if pagent.learn_B else paction, beliefs),
        ),
        "step": (pstep, (pagent, pqs, pobs, paction, pkey)),
    }
    return ours, theirs


def stage_cases(name: str, batch: int, repeats: int, add: Callable[..., Any]) -> None:
    """Each stage alone, aifjax and pymdp, as cases ``{name}_{stage}``."""
    import jax

    from perf.timing import time_jax

    with jax.enable_x64(False), jax.numpy_rank_promotion("allow"):
        ours, theirs = stage_fns(name, batch)
        for impl, fns in (("aifjax", ours), ("pymdp", theirs)):
            for stage, (fn, args) in fns.items():
                if stage == "step":
                    continue
                c, us = time_jax(fn, args, repeats)
                add(impl, f"{name}_{stage}", batch, us, c, variant="stage")
