"""aifjax.mdp and aifjax.mdp_agent: several modalities, factor dependencies, against pymdp."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pymdp import algos, control
from pymdp.envs import TMaze

import aifjax as ax
from aifjax import mdp
from aifjax.mdp_agent import DiscreteAgentConfig, make_discrete_agent

PYMDP = jax.numpy_rank_promotion("allow")  # pymdp broadcasts implicitly
C = [np.zeros(5), np.array([0.0, 3.0, -3.0]), np.zeros(3)]


def _tmaze():
    env = TMaze(cue_validity=0.9)
    a = [np.asarray(x, np.float64) for x in env.A]
    b = [np.asarray(x, np.float64) for x in env.B]
    d = [np.asarray(x, np.float64) for x in env.D]
    model = mdp.from_pymdp(a, b, C, d, env.A_dependencies, env.B_dependencies)
    st = model.structure
    return env, a, b, d, st, model


@pytest.mark.parametrize("obs", [(0, 0, 0), (3, 0, 1), (2, 1, 0)])
def test_infer_states__matches_pymdp_fpi(obs):
    env, a, _, _, st, model = _tmaze()
    prior = (jnp.asarray([0.1, 0.2, 0.3, 0.3, 0.1]), jnp.asarray([0.6, 0.4]))
    ours = mdp.infer_states(model, prior, jnp.asarray(obs))
    with PYMDP:
        onehots = [jax.nn.one_hot(o, n) for o, n in zip(obs, st.num_obs, strict=True)]
        theirs = algos.run_factorized_fpi(
            [jnp.asarray(x) for x in a], onehots, list(prior), env.A_dependencies, num_iter=16
        )
    for x, y in zip(ours, theirs, strict=True):
        np.testing.assert_allclose(x, y, atol=1e-10)


@pytest.mark.parametrize("novelty", [False, True])
def test_all_policies_efe__matches_pymdp_neg_efe(novelty):
    env, a, b, _, st, model = _tmaze()
    qs = (jnp.asarray([0.1, 0.2, 0.3, 0.3, 0.1]), jnp.asarray([0.6, 0.4]))
    pols = ax.enumerate_policies(st.num_controls, 2)
    p_a = [x * 3.0 + 0.5 for x in a]
    p_b = [x * 2.0 + 1.0 for x in b]
    learned = mdp.Learned(
        tuple(jnp.asarray(p) for p in p_a),
        tuple(jnp.asarray(np.moveaxis(p, (0, -1), (-1, 0))) for p in p_b),
    )
    current = mdp.learned_model(model, learned) if novelty else model
    terms = mdp.all_policies_efe(current, qs, pols, learned if novelty else None)
    a_use = [p / p.sum(0) for p in p_a] if novelty else a
    b_use = [p / p.sum(0) for p in p_b] if novelty else b
    with PYMDP:
        neg = jax.vmap(
            lambda p: control.compute_neg_efe_policy(
                list(qs),
                [jnp.asarray(x) for x in a_use],
                [jnp.asarray(x) for x in b_use],
                [jnp.asarray(c) for c in C],
                [jnp.asarray(p) for p in p_a],
                [jnp.asarray(p) for p in p_b],
                env.A_dependencies,
                env.B_dependencies,
                p,
                use_param_info_gain=novelty,
            )
        )(jnp.asarray(pols))
    np.testing.assert_allclose(-terms.g, neg, atol=1e-9)
    assert (np.asarray(terms.novelty) > 0).all() == novelty


def test_enumerate_policies__pymdp_order():
    ours = ax.enumerate_policies((5, 1), 2)
    theirs = control.construct_policies([5, 2], [5, 1], policy_len=2)
    np.testing.assert_array_equal(ours, np.asarray(getattr(theirs, "policy_arr", theirs)))


def test_predict__several_state_and_control_factors_match_numpy():
    rng = np.random.default_rng(0)
    # factor 1 moves with factors 0 and 1 under control factors 0 and 1
    b0 = rng.dirichlet(np.ones(2), size=(3, 2))  # (U0, S0, S0)
    b1 = rng.dirichlet(np.ones(3), size=(3, 2, 2, 3))  # (U0, U1, S0, S1, S1)
    a0 = rng.dirichlet(np.ones(4), size=(2, 3)).transpose(2, 0, 1)  # (O, S0, S1)
    model = mdp.make_discrete_model(
        [a0], [b0, b1], a_deps=[[0, 1]], b_deps=[[0], [0, 1]], b_controls=[[0], [0, 1]]
    )
    st = model.structure
    assert st.num_controls == (3, 2)
    q = (jnp.asarray([0.3, 0.7]), jnp.asarray([0.2, 0.5, 0.3]))
    got = mdp.predict(model, q, jnp.asarray([2, 1]))
    want1 = np.einsum("i,j,ijk->k", q[0], q[1], b1[2, 1])
    np.testing.assert_allclose(got[0], np.asarray(q[0]) @ b0[2], rtol=1e-12)
    np.testing.assert_allclose(got[1], want1, rtol=1e-12)
    np.testing.assert_allclose(
        mdp.expected_obs(model, q)[0], np.einsum("oij,i,j->o", a0, q[0], q[1]), rtol=1e-12
    )


def test_learn__matches_numpy_outer_products():
    _, a, _, _, _, model = _tmaze()
    learned = mdp.Learned(
        tuple(jnp.asarray(x + 1.0) for x in a),
        tuple(jnp.asarray(x + 1.0) for x in model.transitions),
    )
    qs = (jnp.asarray([0.1, 0.2, 0.3, 0.3, 0.1]), jnp.asarray([0.6, 0.4]))
    prev = (jnp.asarray([0.5, 0.0, 0.0, 0.5, 0.0]), jnp.asarray([0.5, 0.5]))
    new = mdp.learn(
        model,
        learned,
        jnp.asarray([3, 0, 1]),
        qs,
        prev,
        jnp.asarray([3, 0]),
        lr_a=0.5,
        lr_b=2.0,
        forget=0.9,
    )
    want_a1 = 0.9 * (a[1] + 1.0)
    want_a1[0] += 0.5 * np.outer(qs[0], qs[1])
    np.testing.assert_allclose(new.p_a[1], want_a1, rtol=1e-12)
    want_b0 = 0.9 * (np.asarray(model.transitions[0]) + 1.0)
    want_b0[3] += 2.0 * np.outer(prev[0], qs[0])
    np.testing.assert_allclose(new.p_b[0], want_b0, rtol=1e-12)


def test_agent_step__jit_equals_eager_and_vmap_equals_loop():
    _, a, _, _, st, model = _tmaze()
    learned = mdp.Learned(tuple(jnp.asarray(x * 2.0 + 0.5) for x in a), (None, None))
    agent = make_discrete_agent(st, DiscreteAgentConfig(depth=1, selection="stochastic"))
    state = agent.init(model, learned)
    obs = jnp.asarray([[0, 0, 0], [3, 0, 1]])
    keys = jax.random.split(jax.random.key(0), 2)
    batched = jax.vmap(agent.step, in_axes=(0, None, None, 0))(keys, model, state, obs)
    jitted = jax.jit(agent.step)
    for i in range(2):
        eager = agent.step(keys[i], model, state, obs[i])
        for x, y, z in zip(
            jax.tree.leaves(eager),
            jax.tree.leaves(jitted(keys[i], model, state, obs[i])),
            jax.tree.leaves(jax.tree.map(lambda v, i=i: v[i], batched)),
            strict=True,
        ):
            np.testing.assert_allclose(x, y, rtol=1e-9, atol=1e-12)
            np.testing.assert_allclose(x, z, rtol=1e-9, atol=1e-12)
    _, action, trace = jitted(keys[0], model, state, obs[0])
    assert action.shape == (2,) and trace.q_pi.shape == (5,)
    np.testing.assert_allclose(trace.q_pi.sum(), 1.0)


def test_agent__visits_the_cue_then_the_rewarded_arm():
    _, _, _, _, st, model = _tmaze()
    agent = make_discrete_agent(st, DiscreteAgentConfig(depth=2))
    state = agent.init(model)
    _, action, _ = agent.step(jax.random.key(0), model, state, jnp.asarray([0, 0, 0]))
    assert int(action[0]) in (3, 4)  # towards the cue (epistemic), not an arm


def test_bad_shapes__name_the_field():
    _, a, b, d, st, model = _tmaze()
    trans = [np.moveaxis(x, (0, -1), (-1, 0)) for x in b]
    with pytest.raises(ValueError, match=r"likelihoods\[1\]"):
        mdp.make_discrete_model([a[0], a[1][:, :4]], trans, a_deps=[[0], [0, 1]])
    with pytest.raises(ValueError, match=r"transitions\[0\]"):
        mdp.make_discrete_model(a, [trans[0][0], trans[1]], a_deps=[[0], [0, 1], [0, 1]])
    with pytest.raises(ValueError, match=r"initial\[1\]"):
        mdp.make_discrete_model(a, trans, None, [d[0], np.ones(2)], a_deps=[[0], [0, 1], [0, 1]])
    with pytest.raises(ValueError, match="a_deps"):
        mdp.make_discrete_model(a, trans, a_deps=[[0], [0, 2], [0, 1]])
    with pytest.raises(ValueError, match="obs"):
        mdp.infer_states(model, model.initial, jnp.asarray([0, 0]))
    with pytest.raises(ValueError, match="policies"):
        make_discrete_agent(st, policies=np.zeros((3, 1, 1), np.int32))
