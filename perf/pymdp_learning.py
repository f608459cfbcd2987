"""aifjax's learning of C, D and E, exact HMM inference and compiled rollout against pymdp 1.0.

Each case returns (name, max |aifjax - pymdp|) over everything it compares:
  rollout_tmaze, rollout_grid_world: ``aifjax.loop.rollout`` of the categorical agent in
    ``aifjax.envs.tmaze`` / ``grid_world`` against ``pymdp.envs.rollout`` of pymdp's ``Agent``
    in pymdp's ``TMaze`` / ``GridWorld`` with the same key (batch of one): the outcomes and
    actions drawn (a mismatch counts 1), the posteriors, q(pi) and learned Dirichlet parameters
    of every step (the T-maze learns A, the grid world B with novelty in G);
  exact_hmm: ``aifjax.hmm.hmm_filter``/``hmm_smooth`` against pymdp's exact single-factor HMM
    (``algos.run_exact_single_factor_hmm_scan``, ``hmm_filter_scan_colstoch``,
    ``inference.smoothing_exact``) on an action-driven HMM: log evidence, filtered, predicted
    and smoothed beliefs, pairwise posteriors;
  learn_initial: ``aifjax.learning.learn_initial`` over episodes against pymdp's
    ``legacy.learning.update_state_prior_dirichlet`` (pymdp 1.0.4's JAX ``Agent`` has
    ``learn_D`` but does not learn D; its legacy numpy agent does);
  learned_c_e: the categorical agent learning C and E (pymdp 1.0.4 declares ``learn_C`` and
    ``learn_E`` and implements neither) against pymdp's ``Agent`` driven through the same outcomes
    with the learned log C and E set each step: posteriors, q(pi) and the counts against a numpy
    recount.
"""

from __future__ import annotations

from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from aifjax import envs, hmm, learning, loop, mdp
from aifjax.mdp_agent import DiscreteAgentConfig, make_discrete_agent

PYMDP = jax.numpy_rank_promotion("allow")  # pymdp broadcasts implicitly


def _model(built) -> tuple[mdp.DiscreteModel, mdp.Structure]:
    # make_discrete_model gives a model carrying its structure (or, before that, the pair)
    if isinstance(built, tuple) and len(built) == 2 and isinstance(built[0], mdp.Structure):
        return built[1], built[0]
    return built, built.structure


def _pymdp_layout(b) -> np.ndarray:
    return np.moveaxis(np.asarray(b), (-1, 0), (0, -1))  # (U, S, S') -> (S', S, U)


def _worst(pairs) -> float:
    worst = 0.0
    for a, b in pairs:
        worst = max(worst, float(np.max(np.abs(np.asarray(a, float) - np.asarray(b, float)))))
    return worst


def _rollout_case(name, built, log_c, p_a, p_b, config, steps, seed):
    from pymdp.agent import Agent
    from pymdp.envs.rollout import rollout as pymdp_rollout

    model, st = _model(built)
    learned = mdp.Learned(
        tuple(None if p is None else jnp.asarray(p) for p in p_a),
        tuple(None if p is None else jnp.asarray(p) for p in p_b),
    )
    world = model
    agent_model = mdp.learned_model(model._replace(log_c=tuple(map(jnp.asarray, log_c))), learned)
    agent = make_discrete_agent(st, config)
    key = jax.random.key(seed)
    run = jax.jit(
        lambda k: loop.rollout(
            agent,
            agent_model,
            envs.discrete_env(st),
            world,
            steps,
            k,
            agent_state=agent.init(agent_model, learned),
        )
    )
    _, traj = run(key)

    def batch(xs):
        return [jnp.asarray(x)[None] for x in xs]

    learn_a = any(p is not None for p in p_a)
    learn_b = any(p is not None for p in p_b)
    with PYMDP:
        theirs_agent = Agent(
            A=batch(agent_model.likelihoods),
            B=batch([_pymdp_layout(b) for b in agent_model.transitions]),
            C=batch(log_c),
            D=batch(model.initial),
            pA=batch(p_a) if learn_a else None,
            pB=batch([_pymdp_layout(p) for p in p_b]) if learn_b else None,
            A_dependencies=[list(d) for d in st.a_deps],
            B_dependencies=[list(d) for d in st.b_deps],
            policy_len=config.depth,
            gamma=config.gamma,
            num_iter=config.num_iter,
            learn_A=learn_a,
            learn_B=learn_b,
            use_param_info_gain=config.novelty,
            action_selection="deterministic",
        )
        env = _pymdp_env(name)
        # pymdp's rollout starts its action carry as int32, but its actions are int64 under
        # float64 (a scan carry mismatch): start it as its actions' integer type
        int_ = jax.dtypes.canonicalize_dtype(jnp.int64)  # int32 unless float64 is on
        start = {"action": -jnp.ones((1, len(st.num_states)), int_)}
        _, info = jax.jit(
            lambda k: pymdp_rollout(theirs_agent, env, steps - 1, k, initial_carry=start)
        )(key)
    # an exact tie in q(pi) (two actions with the same G: a blocked move and staying put) is
    # broken by rounding, differently in the two libraries: compare up to the first such step
    ours_a, theirs_a = np.asarray(traj.action), np.asarray(info["action"][0])
    differ = np.flatnonzero(np.any(ours_a != theirs_a, axis=-1))
    n = steps
    if differ.size:
        t = int(differ[0])
        q = np.asarray(traj.trace.q_pi[t])
        top = np.sort(q)[-2:]
        if top[1] - top[0] < 100 * np.finfo(q.dtype).eps:
            n = t + 1
            name = f"{name} (to the tie at step {t})"
    traj = jax.tree.map(lambda x: x[:n], traj)
    info = jax.tree.map(lambda x: x[:, :n], info)
    pairs = [(traj.action[: n - 1], info["action"][0, : n - 1])]
    pairs += [(traj.obs[:, m], info["observation"][m][0, :, 0]) for m in range(len(st.num_obs))]
    pairs += [(traj.trace.posterior[f], info["qs"][f][0]) for f in range(len(st.num_states))]
    pairs.append((traj.trace.q_pi, info["qpi"][0]))
    if learn_a:
        pairs += [
            (traj.agent.learned.p_a[m], info["pA"][m][0])
            for m in range(len(p_a))
            if p_a[m] is not None
        ]
    if learn_b:
        pairs += [
            (jnp.moveaxis(traj.agent.learned.p_b[f], (1, -1), (-1, 1)), info["pB"][f][0])
            for f in range(len(p_b))
            if p_b[f] is not None
        ]
    return name, _worst(pairs)


def _pymdp_env(name):
    from pymdp.envs import GridWorld, TMaze

    if name == "rollout_tmaze":
        return TMaze(cue_validity=0.95, reward_condition=1)
    return GridWorld(shape=(3, 3), initial_position=(0, 0))


def rollout_tmaze(steps: int = 12, seed: int = 0) -> tuple[str, float]:
    """T-maze, reward +3 / punishment -3, depth-2 policies, learning every likelihood."""
    built = envs.tmaze(cue_validity=0.95, reward_condition=1)
    model, _ = _model(built)
    log_c = [np.zeros(5), np.array([0.0, 3.0, -3.0]), np.zeros(3)]
    p_a = [np.asarray(a) * 4.0 + 0.25 for a in model.likelihoods]  # pymdp learns all or none
    config = DiscreteAgentConfig(depth=2)
    return _rollout_case("rollout_tmaze", built, log_c, p_a, [None, None], config, steps, seed)


def rollout_grid_world(steps: int = 16, seed: int = 0) -> tuple[str, float]:
    """3 x 3 grid, goal in the far corner, transitions learned from a flat prior, novelty in G."""
    built = envs.grid_world((3, 3), initial_position=(0, 0))
    model, _ = _model(built)
    c = np.zeros(9)
    c[-1] = 2.0
    p_b = [np.ones_like(model.transitions[0]) * 0.5 + np.asarray(model.transitions[0]) * 0.5]
    config = DiscreteAgentConfig(depth=1, novelty=True)
    return _rollout_case("rollout_grid_world", built, [c], [None], p_b, config, steps, seed)


def exact_hmm(seed: int = 0, s: int = 6, o: int = 4, u: int = 3, t_len: int = 20):
    """A random action-driven HMM (zeros in B), exact filtering and smoothing."""
    from pymdp import algos, inference

    rng = np.random.default_rng(seed)
    b = rng.gamma(1.0, size=(u, s, s)) * (rng.random((u, s, s)) > 0.3)
    b[:, :, 0] += 0.1  # every row reaches some state
    b /= b.sum(-1, keepdims=True)  # (U, S, S') row = from
    a = rng.gamma(1.0, size=(o, s))
    a /= a.sum(0, keepdims=True)
    pi = rng.gamma(1.0, size=s)
    pi /= pi.sum()
    acts = rng.integers(0, u, size=t_len - 1)
    obs = rng.integers(0, o, size=t_len)
    ll = hmm.categorical_log_lik(jnp.asarray(a), jnp.asarray(obs))
    trans = jnp.asarray(b)[acts]  # (T-1, S, S')
    ours = jax.jit(hmm.hmm_smooth)(jnp.asarray(pi), trans, ll)
    ours_f = jax.jit(hmm.hmm_filter)(jnp.asarray(pi), trans, ll)
    b_pymdp = jnp.asarray(_pymdp_layout(b))  # (S', S, U)
    with PYMDP:
        mll, (qs,), (ps,), _ = algos.run_exact_single_factor_hmm_scan(
            [jax.nn.one_hot(obs, o)], [jnp.asarray(a)], [b_pymdp], [jnp.asarray(pi)], acts
        )
        f_ll, f_q, f_p = algos.hmm_filter_scan_colstoch(
            jnp.asarray(pi), jnp.swapaxes(trans, 1, 2), ll
        )
        (sm,), (joint,) = inference.smoothing_exact([f_q], [b_pymdp], jnp.asarray(acts)[:, None])
    pairs = [
        (ours.log_evidence, mll),
        (ours.smoothed, qs),
        (ours.predicted, ps),
        (ours_f.log_evidence, f_ll),
        (ours_f.filtered, f_q),
        (ours_f.predicted, f_p),
        (ours.smoothed, sm),
        (ours.pairs, jnp.swapaxes(joint, 1, 2)),
    ]
    return "exact_hmm", _worst(pairs)


def learn_initial(seed: int = 0, episodes: int = 5) -> tuple[str, float]:
    """D learned from each episode's first posterior (two factors, a structural zero)."""
    from pymdp.legacy import learning as legacy
    from pymdp.legacy import utils as lu

    rng = np.random.default_rng(seed)
    p_d = [rng.gamma(2.0, size=4), np.array([1.0, 0.0, 3.0])]
    ours = [jnp.asarray(p) for p in p_d]
    theirs = lu.obj_array_from_list([p.copy() for p in p_d])
    worst = 0.0
    for _ in range(episodes):
        qs = [rng.dirichlet(np.ones(4)), rng.dirichlet(np.ones(3))]
        ours = [
            learning.learn_initial(p, jnp.asarray(q), lr=0.7) for p, q in zip(ours, qs, strict=True)
        ]
        theirs = legacy.update_state_prior_dirichlet(theirs, lu.obj_array_from_list(qs), lr=0.7)
        worst = max(worst, _worst(zip(ours, theirs, strict=True)))
    return "learn_initial", worst


def learned_c_e(steps: int = 10, seed: int = 0) -> tuple[str, float]:
    """T-maze, the agent learning C (every modality), D and E as it acts (``loop.rollout``);
    pymdp's ``Agent`` then infers through the same outcomes and actions with C = the learned log
    C and E = the learned habit of each step."""
    import equinox as eqx
    from pymdp.agent import Agent

    built = envs.tmaze(cue_validity=0.95, reward_condition=1)
    model, st = _model(built)
    p_c0 = (np.ones(5), np.array([1.0, 8.0, 0.5]), np.ones(3))
    config = DiscreteAgentConfig(depth=2, lr_c=0.5, lr_e=2.0)
    agent = make_discrete_agent(st, config)
    p_e0 = np.ones(len(agent.policies))
    p_d0 = (np.eye(5)[0] * 4.0 + 0.0, np.array([1.0, 1.0]))
    counts = learning.PriorCounts(
        p_c=tuple(map(jnp.asarray, p_c0)), p_d=tuple(map(jnp.asarray, p_d0)), p_e=jnp.asarray(p_e0)
    )
    state0 = agent.init(model, None, counts)
    env = envs.discrete_env(st)
    run = jax.jit(lambda k: loop.rollout(agent, model, env, model, steps, k, agent_state=state0))
    _, traj = run(jax.random.key(seed))

    def batch(xs):
        return [jnp.asarray(x)[None] for x in xs]

    pairs = []
    with PYMDP:
        theirs = Agent(
            A=batch(model.likelihoods),
            B=batch([_pymdp_layout(b) for b in model.transitions]),
            C=batch([learning.log_dirichlet_mean(jnp.asarray(p)) for p in p_c0]),
            D=batch([p / p.sum() for p in p_d0]),
            E=jnp.asarray(p_e0 / p_e0.sum())[None],
            A_dependencies=[list(d) for d in st.a_deps],
            B_dependencies=[list(d) for d in st.b_deps],
            policy_len=config.depth,
            gamma=config.gamma,
            num_iter=config.num_iter,
            action_selection="deterministic",
        )
        qs_prev = None
        for t in range(steps):
            c = traj.agent.counts if t else None
            if t:
                p_c = [np.asarray(p[t - 1]) for p in c.p_c]
                p_e = np.asarray(c.p_e[t - 1])
                new_c = batch([learning.log_dirichlet_mean(jnp.asarray(p)) for p in p_c])
                theirs = eqx.tree_at(
                    lambda a: (a.C, a.E), theirs, (new_c, jnp.asarray(p_e / p_e.sum())[None])
                )
                prior = theirs.update_empirical_prior(traj.action[t - 1][None], qs_prev)
            else:
                prior = theirs.D
            o = [jnp.asarray([[v]]) for v in np.asarray(traj.obs[t])]
            qs = theirs.infer_states(o, prior)
            q_pi, _ = theirs.infer_policies(qs)
            qs_prev = qs
            pairs += [(traj.trace.posterior[f][t], qs[f][0, -1]) for f in range(2)]
            pairs.append((traj.trace.q_pi[t], q_pi[0]))
    # the counts against a numpy recount of what was met
    obs = np.asarray(traj.obs)
    for m, p in enumerate(p_c0):
        want = p + 0.5 * np.eye(len(p))[obs[:, m]].sum(0) * (p > 0)
        pairs.append((traj.agent.counts.p_c[m][-1], want))
    pairs.append((traj.agent.counts.p_e[-1], p_e0 + 2.0 * np.asarray(traj.trace.q_pi).sum(0)))
    for f, p in enumerate(p_d0):
        pairs.append(
            (traj.agent.counts.p_d[f][-1], p + np.asarray(traj.trace.posterior[f][0]) * (p > 0))
        )
    return "learned_c_e", _worst(pairs)


CASES = (rollout_tmaze, rollout_grid_world, exact_hmm, learn_initial, learned_c_e)


def cases() -> list[tuple[str, Callable[[int, int | None], dict[str, float]]]]:
    """These comparisons as ``perf.pymdp_examples`` cases: (name, run(seed, steps or None) ->
    {what was compared: max |aifjax - pymdp|})."""

    def wrap(fn, takes_steps):
        def run(seed: int, steps: int | None) -> dict[str, float]:
            kw = (
                {"seed": seed}
                if steps is None or not takes_steps
                else {"seed": seed, "steps": steps}
            )
            name, diff = fn(**kw)
            return {name[len(fn.__name__) :].strip(" ()") or "everything compared": diff}

        return fn.__name__, run

    steps = {rollout_tmaze: True, rollout_grid_world: True, learned_c_e: True}
    return [wrap(fn, steps.get(fn, False)) for fn in CASES]
