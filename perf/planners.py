"""aifjax's planners beyond pymdp's vanilla EFE against pymdp 1.0 on the same worlds.

Each comparison runs an episode in a world sampled from the model: aifjax infers states, plans
(sophisticated inference, MCTS or inductive EFE) and picks the argmax joint action; pymdp's
``Agent`` is driven through the same outcomes and actions, plans with its own planner, and every
posterior over states and q(pi) is compared (MCTS: the same key at every step, so both draw the
same outcomes; q(pi) is the search's action weights). pymdp's planners run in float32 (its SI
tree does not trace in float64), so these run with jax's default precision.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import numpy as np

from aifjax import mdp
from aifjax.inductive import all_policies_inductive_value, reachability
from aifjax.policy import policy_posterior
from aifjax.sophisticated import SIConfig, sophisticated_search


@dataclass(frozen=True)
class World:
    name: str
    A: list
    B: list
    C: list
    D: list
    A_dependencies: list
    B_dependencies: list
    true_initial: list  # true initial state per factor


def _model(w: World) -> tuple[mdp.Structure, mdp.DiscreteModel]:
    """(structure, model) of a world; ``from_pymdp`` returns either the pair or, in the
    model-first API, a model that carries its structure."""
    out = mdp.from_pymdp(w.A, w.B, w.C, w.D, w.A_dependencies, w.B_dependencies)
    return (out.structure, out) if hasattr(out, "structure") else tuple(out)


def _renorm(x) -> np.ndarray:
    x = np.asarray(x, np.float32)
    return x / x.sum(axis=0, keepdims=True)


def si_tmaze() -> World:
    """pymdp's SI example (si_tmaze_SIvalidation): the simplified T-maze, reward +2, shock -6,
    flat beliefs, reward in the left arm."""
    from pymdp.envs import SimplifiedTMaze

    env = SimplifiedTMaze(reward_condition=0, cue_validity=0.95)
    A = [_renorm(a) for a in env.A]
    C = [np.zeros(a.shape[0], np.float32) for a in A]
    C[1][1], C[1][2] = 2.0, -6.0
    B = [_renorm(b) for b in env.B]
    D = [np.full(b.shape[0], 1.0 / b.shape[0], np.float32) for b in B]
    return World("si_tmaze", A, B, C, D, env.A_dependencies, env.B_dependencies, [0, 0])


def tmaze() -> World:
    """The classic T-maze (pymdp.envs.TMaze), reward +3 / punishment -3, reward on the right."""
    from pymdp.envs import TMaze

    env = TMaze(cue_validity=0.95, reward_condition=1)
    A = [_renorm(a) for a in env.A]
    C = [np.zeros(a.shape[0], np.float32) for a in A]
    C[1] = np.array([0.0, 3.0, -3.0], np.float32)
    B = [_renorm(b) for b in env.B]
    D = [np.asarray(d, np.float32) for d in env.D]
    true = [int(np.argmax(d)) for d in D]
    true[1] = 1
    return World("tmaze", A, B, C, D, env.A_dependencies, env.B_dependencies, true)


def grid_world() -> World:
    """3 x 3 grid world (pymdp.envs.GridWorld) from a corner, the far corner preferred."""
    from pymdp.envs import GridWorld

    env = GridWorld(shape=(3, 3), initial_position=(0, 0))
    A = [_renorm(a) for a in env.A]
    c = np.zeros(A[0].shape[0], np.float32)
    c[-1] = 2.0
    B = [_renorm(b) for b in env.B]
    D = [np.asarray(d, np.float32) for d in env.D]
    return World("grid_world", A, B, [c], D, env.A_dependencies, env.B_dependencies, [0])


def _agent(w: World, **kwargs):
    from pymdp.agent import Agent

    def batch(xs):
        return [jnp.asarray(x)[None] for x in xs]

    return Agent(
        batch(w.A),
        batch(w.B),
        batch(w.C),
        batch(w.D),
        A_dependencies=w.A_dependencies,
        B_dependencies=w.B_dependencies,
        action_selection="deterministic",
        **kwargs,
    )


def episode(
    w: World,
    plan_ours: Callable,
    plan_theirs: Callable,
    agent,
    steps: int,
    seed: int = 0,
) -> dict[str, float]:
    """Largest |aifjax - pymdp| of q(s) and q(pi) over an episode of ``steps`` decisions.

    plan_ours(key, qs) -> q_pi (P,) over ``policies``; plan_theirs(key, agent, qs (1, 1, S_f)
    list) -> q_pi (1, P). The joint action taken is the first step of aifjax's argmax policy.
    """
    st, model = _model(w)
    policies = np.asarray(agent.policies.policy_arr)
    infer = jax.jit(lambda prior, o: mdp.infer_states(st, model, prior, o))
    predict = jax.jit(lambda q, a: mdp.predict(st, model, q, a))
    rng = np.random.default_rng(seed)
    true_s = list(w.true_initial)
    prior, prior_theirs, worst = tuple(model.initial), None, {"qs": 0.0, "q_pi": 0.0}
    key = jax.random.key(seed)
    for t in range(steps):
        obs = [
            int(rng.choice(a.shape[0], p=a[(slice(None), *[true_s[d] for d in deps])]))
            for a, deps in zip(w.A, w.A_dependencies, strict=True)
        ]
        key, sub = jax.random.split(key)
        qs = infer(prior, jnp.asarray(obs, jnp.int32))
        q_pi = np.asarray(plan_ours(sub, qs))
        o = [jnp.asarray([[v]]) for v in obs]
        theirs_qs = agent.infer_states(o, agent.D if t == 0 else prior_theirs)
        theirs_q = np.asarray(plan_theirs(sub, agent, [q[:, -1:] for q in theirs_qs])[0])
        for a, b in zip(qs, theirs_qs, strict=True):
            worst["qs"] = max(worst["qs"], float(np.max(np.abs(np.asarray(a) - b[0, -1]))))
        worst["q_pi"] = max(worst["q_pi"], float(np.max(np.abs(q_pi - theirs_q))))
        action = policies[int(np.argmax(q_pi)), 0]
        true_s = [
            int(rng.choice(b.shape[0], p=b[(slice(None), *[true_s[d] for d in deps], action[f])]))
            for f, (b, deps) in enumerate(zip(w.B, w.B_dependencies, strict=True))
        ]
        prior = predict(qs, jnp.asarray(action))
        prior_theirs = agent.update_empirical_prior(jnp.asarray(action)[None], theirs_qs)
    return worst


def pymdp_si_search(config: SIConfig):
    """pymdp's ``si_policy_search`` with the settings of ``config``."""
    from pymdp.planning.si import si_policy_search

    return si_policy_search(
        horizon=config.horizon,
        max_branching=config.max_branching,
        policy_prune_threshold=config.policy_prune_threshold,
        observation_prune_threshold=config.observation_prune_threshold,
        entropy_stop_threshold=config.entropy_stop_threshold,
        neg_efe_stop_threshold=config.neg_efe_stop_threshold,
        prune_penalty=config.prune_penalty,
        gamma=config.gamma,
        topk_obsspace=config.topk_obs,
    )


def compare_si(w: World, config: SIConfig, steps: int = 3, seed: int = 0) -> dict[str, float]:
    """aifjax's ``sophisticated_search`` against pymdp's ``si_policy_search``."""
    st, model = _model(w)
    ours = jax.jit(lambda qs: sophisticated_search(st, model, qs, config).q_pi)
    search = pymdp_si_search(config)
    agent = _agent(w, policy_len=1)
    return episode(w, lambda k, q: ours(q), lambda k, a, q: search(a, q)[0], agent, steps, seed)


def compare_mcts(
    w: World, num_simulations: int = 32, max_depth: int = 3, steps: int = 3, seed: int = 0
) -> dict[str, float]:
    """aifjax's ``mcts_search`` against pymdp's ``mcts_policy_search`` (Gumbel MuZero), the same
    key at each step."""
    from pymdp.planning.mcts import mcts_policy_search

    from aifjax.mcts import MCTSConfig, mcts_search

    st, model = _model(w)
    config = MCTSConfig(num_simulations=num_simulations, max_depth=max_depth)
    ours = jax.jit(lambda k, qs: mcts_search(k, st, model, qs, config).q_pi)
    search = jax.jit(mcts_policy_search(max_depth=max_depth, num_simulations=num_simulations))
    agent = _agent(w, policy_len=1)

    def theirs(k, a, qs):
        return search(a, qs, k)[0]

    return episode(w, ours, theirs, agent, steps, seed)


def compare_inductive(
    w: World,
    goal: list[int],
    policy_len: int = 2,
    depth: int = 4,
    threshold: float = 0.1,
    epsilon: float = 1e-3,
    gamma: float = 16.0,
    steps: int = 4,
    seed: int = 0,
) -> dict[str, float]:
    """EFE plus aifjax's inductive value against pymdp's ``use_inductive`` agent; goal: one
    goal state per factor. Also compares the reachability matrices I."""
    st, model = _model(w)
    goals = [np.eye(n, dtype=np.float32)[g] for n, g in zip(st.num_states, goal, strict=True)]
    reach = reachability(st, model, goals, threshold, depth)
    agent = _agent(
        w,
        policy_len=policy_len,
        gamma=gamma,
        use_inductive=True,
        H=[jnp.asarray(h)[None] for h in goals],
        inductive_depth=depth,
        inductive_threshold=threshold,
        inductive_epsilon=epsilon,
    )
    pols = np.asarray(agent.policies.policy_arr)

    def plan(qs):
        terms = mdp.all_policies_efe(st, model, qs, pols)
        iv = all_policies_inductive_value(st, model, qs, pols, reach, epsilon)
        return policy_posterior(terms.g - iv, gamma)

    ours = jax.jit(plan)
    out = episode(
        w, lambda k, q: ours(q), lambda k, a, q: a.infer_policies(q)[0], agent, steps, seed
    )
    out["I"] = max(
        float(np.max(np.abs(np.asarray(r) - np.asarray(i[0]))))
        for r, i in zip(reach, agent.I, strict=True)
    )
    return out
