"""pymdp 1.0's classic examples run by aifjax and by pymdp on the same models and outcomes.

T-maze (pymdp.envs.TMaze: location, cue and reward modalities; the reward and cue modalities
depend on the location and the reward condition) with Dirichlet learning of the reward
likelihood, and a grid world (pymdp.envs.GridWorld) with learning of the transitions and the
novelty term in G. The aifjax agent (``aifjax.mdp_agent``) acts in a sampled world; pymdp's
``Agent`` is then driven through the same outcomes and actions, in the order of pymdp's own
rollout (infer states, infer policies, infer parameters), and every posterior over states,
q(pi) and learned Dirichlet parameter is compared. ``CASES`` lists every comparison the
benchmark runs (these two and the planners of ``perf.planners``: sophisticated inference, MCTS,
inductive inference); append a ``Case`` to add one.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from aifjax import mdp
from aifjax.mdp_agent import DiscreteAgentConfig, make_discrete_agent


@dataclass(frozen=True)
class Example:
    name: str
    A: list
    B: list
    C: list
    D: list
    A_dependencies: list
    B_dependencies: list
    pA: list | None
    pB: list | None
    config: DiscreteAgentConfig
    steps: int


def _renorm(x) -> np.ndarray:
    # pymdp's envs build float32 arrays; float64 copies renormalised sum to 1 at float64 precision
    x = np.asarray(x, np.float64)
    return x / x.sum(axis=0, keepdims=True)


def tmaze(steps: int = 12) -> Example:
    """T-maze, reward +3 / punishment -3, depth-2 policies, learning the likelihoods."""
    from pymdp.envs import TMaze

    env = TMaze(cue_validity=0.95, reward_condition=1)
    A = [_renorm(a) for a in env.A]
    C = [np.zeros(A[0].shape[0]), np.array([0.0, 3.0, -3.0]), np.zeros(A[2].shape[0])]
    pA = [a * 4.0 + 0.25 for a in A]  # pymdp 1.0 learns every modality or none
    return Example(
        "tmaze",
        A,
        [_renorm(b) for b in env.B],
        C,
        [np.asarray(d) for d in env.D],
        env.A_dependencies,
        env.B_dependencies,
        pA,
        None,
        DiscreteAgentConfig(depth=2, lr_a=1.0),
        steps,
    )


def grid_world(steps: int = 16) -> Example:
    """3 x 3 grid, goal in the far corner, transitions learned from a flat prior, with novelty."""
    from pymdp.envs import GridWorld

    env = GridWorld(shape=(3, 3), initial_position=(0, 0))
    A = [_renorm(a) for a in env.A]
    c = np.zeros(A[0].shape[0])
    c[-1] = 2.0
    B = [_renorm(b) for b in env.B]
    pB = [np.ones_like(B[0]) * 0.5 + B[0] * 0.5]
    config = DiscreteAgentConfig(depth=1, novelty=True, lr_b=1.0)
    return Example(
        "grid_world",
        A,
        B,
        [c],
        [np.asarray(d) for d in env.D],
        env.A_dependencies,
        env.B_dependencies,
        None,
        pB,
        config,
        steps,
    )


def _moved(b):
    return np.moveaxis(np.asarray(b), (0, -1), (-1, 0))


def run_aifjax(ex: Example, seed: int = 0) -> dict:
    """The aifjax agent in a world sampled from the example's true A and B (pymdp layout)."""
    model = mdp.from_pymdp(ex.A, ex.B, ex.C, ex.D, ex.A_dependencies, ex.B_dependencies)
    st = model.structure
    # what is learned starts from the prior's Dirichlet mean, as pymdp's Agent does
    model = mdp.learned_model(model, _learned(ex))
    agent = make_discrete_agent(st, ex.config)
    step = jax.jit(agent.step)
    state = agent.init(model, _learned(ex))
    rng = np.random.default_rng(seed)
    true_s = [int(np.argmax(d)) for d in ex.D]
    if ex.name == "tmaze":
        true_s[1] = 1
    out = {"obs": [], "actions": [], "qs": [], "q_pi": [], "pA": [], "pB": []}
    key = jax.random.key(seed)
    for _ in range(ex.steps):
        obs = [
            rng.choice(a.shape[0], p=a[(slice(None), *[true_s[d] for d in deps])])
            for a, deps in zip(ex.A, ex.A_dependencies, strict=True)
        ]
        key, sub = jax.random.split(key)
        state, action, trace = step(sub, model, state, jnp.asarray(obs, jnp.int32))
        act = np.asarray(action)
        true_s = [
            rng.choice(b.shape[0], p=b[(slice(None), *[true_s[d] for d in deps], act[f])])
            for f, (b, deps) in enumerate(zip(ex.B, ex.B_dependencies, strict=True))
        ]
        out["obs"].append(obs)
        out["actions"].append(act)
        out["qs"].append([np.asarray(q) for q in trace.posterior])
        out["q_pi"].append(np.asarray(trace.q_pi))
        out["pA"].append([None if p is None else np.asarray(p) for p in state.learned.p_a])
        out["pB"].append([None if p is None else _moved(p) for p in state.learned.p_b])
    return out


def _learned(ex: Example) -> mdp.Learned:
    p_a = tuple(None if p is None else jnp.asarray(p) for p in (ex.pA or [None] * len(ex.A)))
    p_b = tuple(
        None if p is None else jnp.asarray(_moved(p)) for p in (ex.pB or [None] * len(ex.B))
    )
    return mdp.Learned(p_a, p_b)


def run_pymdp(ex: Example, ours: dict) -> dict:
    """pymdp's Agent through the same outcomes and actions (batch of one)."""
    from pymdp.agent import Agent

    def batch(xs):
        return None if xs is None else [None if x is None else jnp.asarray(x)[None] for x in xs]

    learn_a = ex.pA is not None
    learn_b = ex.pB is not None
    pA = None if not learn_a else [jnp.asarray(p)[None] if p is not None else None for p in ex.pA]
    agent = Agent(
        A=batch(
            [
                a if p is None else p / p.sum(0)
                for a, p in zip(ex.A, ex.pA or [None] * len(ex.A), strict=True)
            ]
        ),
        B=batch(
            [
                b if p is None else p / p.sum(0)
                for b, p in zip(ex.B, ex.pB or [None] * len(ex.B), strict=True)
            ]
        ),
        C=batch(ex.C),
        D=batch(ex.D),
        pA=pA,
        pB=batch(ex.pB),
        A_dependencies=ex.A_dependencies,
        B_dependencies=ex.B_dependencies,
        policy_len=ex.config.depth,
        gamma=ex.config.gamma,
        num_iter=ex.config.num_iter,
        learn_A=learn_a,
        learn_B=learn_b,
        use_param_info_gain=ex.config.novelty,
        action_selection="deterministic",
    )
    out = {"qs": [], "q_pi": [], "pA": [], "pB": []}
    qs_prev = None
    for t, (obs, act) in enumerate(zip(ours["obs"], ours["actions"], strict=True)):
        o = [jnp.asarray([[v]]) for v in obs]
        if t == 0:
            prior = agent.D
        else:
            prior = agent.update_empirical_prior(jnp.asarray(ours["actions"][t - 1])[None], qs_prev)
        qs = agent.infer_states(o, prior)
        q_pi, _ = agent.infer_policies(qs)
        if t == 0:
            agent = agent.infer_parameters(qs, o, None) if learn_a else agent
        else:
            beliefs = jax.tree.map(lambda x, y: jnp.concatenate([x, y], axis=1), qs_prev, qs)
            a_prev = jnp.asarray(ours["actions"][t - 1])[None, None]
            agent = agent.infer_parameters(qs, o, a_prev, beliefs_B=beliefs)
        qs_prev = qs
        del act
        out["qs"].append([np.asarray(q[0, -1]) for q in qs])
        out["q_pi"].append(np.asarray(q_pi[0]))
        out["pA"].append([None if p is None else np.asarray(p[0]) for p in (agent.pA or [])])
        out["pB"].append([None if p is None else np.asarray(p[0]) for p in (agent.pB or [])])
    return out


def max_differences(ours: dict, theirs: dict) -> dict[str, float]:
    """Largest absolute difference of each compared quantity over every step."""
    res = {}
    for name in ("qs", "q_pi", "pA", "pB"):
        worst = 0.0
        for a, b in zip(ours[name], theirs[name], strict=True):
            a_list = a if isinstance(a, list) else [a]
            b_list = b if isinstance(b, list) else [b]
            for x, y in zip(a_list, b_list, strict=False):
                if x is None or y is None:
                    continue
                worst = max(worst, float(np.max(np.abs(np.asarray(x) - np.asarray(y)))))
        res[name] = worst
    return res


def compare(example: Example, seed: int = 0) -> dict[str, float]:
    ours = run_aifjax(example, seed)
    with jax.numpy_rank_promotion("allow"):  # pymdp broadcasts implicitly
        theirs = run_pymdp(example, ours)
    return max_differences(ours, theirs)


class Case(NamedTuple):
    """One comparison against pymdp: run(seed, steps or None) -> {quantity: max |difference|}."""

    name: str
    run: Callable[[int, int | None], dict[str, float]]


def _agent_case(build: Callable[..., Example]) -> Case:
    def run(seed: int, steps: int | None) -> dict[str, float]:
        return compare(build() if steps is None else build(steps), seed)

    return Case(build.__name__, run)


def _planner_case(name: str, fn: Callable[[int, int], dict[str, float]], steps: int) -> Case:
    def run(seed: int, n: int | None) -> dict[str, float]:
        with jax.numpy_rank_promotion("allow"):  # pymdp broadcasts implicitly
            return fn(seed, steps if n is None else n)

    return Case(name, run)


def _si(world: str, **kw) -> Callable[[int, int], dict[str, float]]:
    from aifjax.sophisticated import SIConfig
    from perf import planners

    return lambda seed, n: planners.compare_si(getattr(planners, world)(), SIConfig(**kw), n, seed)


def _mcts(world: str) -> Callable[[int, int], dict[str, float]]:
    from perf import planners

    return lambda seed, n: planners.compare_mcts(getattr(planners, world)(), steps=n, seed=seed)


def _inductive(seed: int, n: int) -> dict[str, float]:
    from perf import planners

    return planners.compare_inductive(planners.grid_world(), [8], steps=n, seed=seed)


# Every comparison that benchmarks.pymdp_examples runs, in order; append a Case to add one.
CASES: list[Case] = [
    _agent_case(tmaze),
    _agent_case(grid_world),
    # pymdp's SI example (si_tmaze_SIvalidation: horizon 2, no pruning, gamma 3)
    _planner_case(
        "si_example",
        _si(
            "si_tmaze",
            horizon=2,
            policy_prune_threshold=0.0,
            observation_prune_threshold=0.0,
            entropy_stop_threshold=0.0,
            gamma=3.0,
        ),
        3,
    ),
    _planner_case("si_tmaze_depth3", _si("tmaze", horizon=3), 3),
    _planner_case("si_grid_world_depth3", _si("grid_world", horizon=3), 3),
    _planner_case("mcts_si_tmaze", _mcts("si_tmaze"), 3),
    _planner_case("mcts_grid_world", _mcts("grid_world"), 3),
    _planner_case("inductive_grid_world", _inductive, 4),
]


def _learning_cases() -> list[Case]:
    from perf import pymdp_learning  # the rollout loop, exact HMM inference, C, D, E learning

    return [Case(name, run) for name, run in pymdp_learning.cases()]


CASES += _learning_cases()
