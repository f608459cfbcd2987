"""aifjax.learning: Dirichlet and NIW updates, novelty, against numpy and pymdp."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pymdp import control
from pymdp import learning as pl

from aifjax import learning as L
from tests.aifjax.randmodels import rand_stochastic

PYMDP = jax.numpy_rank_promotion("allow")  # pymdp broadcasts implicitly


def _rand(seed, a=3, s=4, o=5):
    rng = np.random.default_rng(seed)
    return (
        rng.gamma(2.0, size=(a, s, s)),
        rng.gamma(2.0, size=(o, s)),
        rand_stochastic(rng, (s,)),
        rand_stochastic(rng, (s,)),
        rng,
    )


def test_learn_transitions__matches_numpy_counts_with_forgetting():
    p_b, _, q0, q1, _ = _rand(0)
    got = L.learn_transitions(
        jnp.asarray(p_b), jnp.asarray(q0), jnp.asarray(q1), 2, lr=0.5, forget=0.9
    )
    want = 0.9 * p_b
    want[2] += 0.5 * np.outer(q0, q1)
    np.testing.assert_allclose(got, want, rtol=1e-12)
    none = L.learn_transitions(jnp.asarray(p_b), jnp.asarray(q0), jnp.asarray(q1), -1)
    np.testing.assert_allclose(none, p_b)  # no action yet: nothing learned


def test_learn_transitions__matches_pymdp_update_state_transition_dirichlet():
    p_b, _, q0, q1, _ = _rand(1)
    got = L.learn_transitions(jnp.asarray(p_b), jnp.asarray(q0), jnp.asarray(q1), 1, lr=0.7)
    pb_pymdp = jnp.asarray(np.moveaxis(p_b, (0, -1), (-1, 0)))  # (S', S, U)
    with PYMDP:
        theirs, _ = pl.update_state_transition_dirichlet_f(
            pb_pymdp,
            jax.nn.one_hot(jnp.asarray([1]), 3),
            [jnp.asarray(q1)[None], jnp.asarray(q0)[None]],
            lr=0.7,
        )
    np.testing.assert_allclose(np.moveaxis(np.asarray(got), (0, -1), (-1, 0)), theirs, atol=1e-12)


def test_learn_likelihood__matches_pymdp_update_obs_likelihood_dirichlet_m():
    _, p_a, q, _, _ = _rand(2)
    got = L.learn_likelihood(jnp.asarray(p_a), 3, jnp.asarray(q), lr=2.0)
    with PYMDP:
        theirs, _ = pl.update_obs_likelihood_dirichlet_m(
            jnp.asarray(p_a),
            jax.nn.one_hot(jnp.asarray([3]), 5),
            [jnp.asarray(q)[None]],
            [0],
            lr=2.0,
        )
    np.testing.assert_allclose(got, theirs, atol=1e-12)


def test_learn_transitions_sequence__equals_the_loop_and_jits():
    p_b, _, _, _, rng = _rand(3)
    beliefs = jnp.asarray(rand_stochastic(rng, (6, 4)))
    acts = jnp.asarray([0, 2, 1, 1, 0])
    seq = L.learn_transitions_sequence(jnp.asarray(p_b), beliefs, acts, forget=0.95)
    loop = jnp.asarray(p_b)
    for t in range(5):
        loop = L.learn_transitions(loop, beliefs[t], beliefs[t + 1], acts[t], forget=0.95)
    np.testing.assert_allclose(seq, loop, rtol=1e-12)
    jitted = jax.jit(lambda p: L.learn_transitions_sequence(p, beliefs, acts, forget=0.95))
    np.testing.assert_allclose(jitted(jnp.asarray(p_b)), seq, rtol=1e-12)


def test_learn_model_transitions__vmap_equals_loop():
    rng = np.random.default_rng(4)
    p_b = jnp.asarray(rng.gamma(2.0, size=(3, 2, 2, 4, 4)))  # batch of 3 models (F=2, A=2)
    q0 = jnp.asarray(rand_stochastic(rng, (3, 2, 4)))
    q1 = jnp.asarray(rand_stochastic(rng, (3, 2, 4)))
    acts = jnp.asarray([0, 1, 1])
    batched = jax.vmap(lambda p, a, b, u: L.learn_model_transitions(p, a, b, u, lr=0.3))(
        p_b, q0, q1, acts
    )
    for i in range(3):
        one = L.learn_model_transitions(p_b[i], q0[i], q1[i], acts[i], lr=0.3)
        np.testing.assert_allclose(batched[i], one, rtol=1e-12)
    b = L.dirichlet_mean(batched[0], -1)
    np.testing.assert_allclose(b.sum(-1), 1.0, rtol=1e-12)  # rows are the new transitions


def test_novelty__matches_pymdp_parameter_info_gain():
    p_b, p_a, q0, q1, _ = _rand(5)
    ours_a = L.likelihood_novelty(jnp.asarray(p_a), jnp.asarray(q0))
    a_mean = p_a / p_a.sum(0)
    with PYMDP:
        neg = control.calc_negative_pA_info_gain(
            [jnp.asarray(p_a)], [jnp.asarray(a_mean @ q0)], [jnp.asarray(q0)], [[0]]
        )
    np.testing.assert_allclose(ours_a, -neg, atol=1e-10)
    ours_b = L.transition_novelty(jnp.asarray(p_b[1]), jnp.asarray(q0), jnp.asarray(q1))
    pb_pymdp = jnp.asarray(np.moveaxis(p_b, (0, -1), (-1, 0)))
    with PYMDP:
        neg_b = control.calc_negative_pB_info_gain(
            [pb_pymdp], [jnp.asarray(q1)], [jnp.asarray(q0)], [[0]], jnp.asarray([1])
        )
    np.testing.assert_allclose(ours_b, -neg_b, atol=1e-10)
    assert float(ours_a) > 0 and float(ours_b) > 0


def test_learn_gaussian__matches_numpy_conjugate_update():
    rng = np.random.default_rng(6)
    means, o = rng.normal(size=(3, 2)), rng.normal(size=2)
    covs = np.stack([np.eye(2) * (i + 1) for i in range(3)])
    q = rand_stochastic(rng, (3,))
    prior = L.niw_prior(jnp.asarray(means), jnp.asarray(covs), kappa=2.0, dof=5.0)
    got = L.learn_gaussian(prior, jnp.asarray(o), jnp.asarray(q), lr=1.0, forget=0.8)
    for j in range(3):
        k0, nu0, psi0 = 0.8 * 2.0, 0.8 * 5.0, 0.8 * covs[j] * (5.0 - 3.0)
        k1 = k0 + q[j]
        m1 = (2.0 * 0.8 * means[j] + q[j] * o) / k1
        d = o - means[j]
        np.testing.assert_allclose(got.kappa[j], k1, rtol=1e-12)
        np.testing.assert_allclose(got.mean[j], m1, rtol=1e-12)
        np.testing.assert_allclose(got.dof[j], nu0 + q[j], rtol=1e-12)
        np.testing.assert_allclose(
            got.scatter[j], psi0 + k0 * q[j] / k1 * np.outer(d, d), rtol=1e-12
        )
    np.testing.assert_allclose(L.niw_expected_obs(prior).covs, covs, rtol=1e-12)
    # a hard assignment repeated converges on the sample mean
    obs = rng.normal(loc=3.0, size=(400, 2))
    hard = jnp.asarray([1.0, 0.0, 0.0])
    post = jax.lax.scan(lambda n, x: (L.learn_gaussian(n, x, hard), None), prior, jnp.asarray(obs))[
        0
    ]
    np.testing.assert_allclose(post.mean[0], obs.mean(0), atol=0.02)
    np.testing.assert_allclose(post.mean[1], means[1])


def test_learn_gaussian__jit_equals_eager_and_vmap_equals_loop():
    rng = np.random.default_rng(7)
    prior = L.niw_prior(jnp.asarray(rng.normal(size=(3, 2))), jnp.stack([jnp.eye(2)] * 3))
    xs = jnp.asarray(rng.normal(size=(4, 2)))
    qs = jnp.asarray(rand_stochastic(rng, (4, 3)))
    batched = jax.vmap(lambda x, q: L.learn_gaussian(prior, x, q, forget=0.9))(xs, qs)
    for i in range(4):
        one = L.learn_gaussian(prior, xs[i], qs[i], forget=0.9)
        jit_one = jax.jit(lambda x, q: L.learn_gaussian(prior, x, q, forget=0.9))(xs[i], qs[i])
        for a, b, c in zip(
            jax.tree.leaves(one),
            jax.tree.leaves(jit_one),
            jax.tree.leaves(jax.tree.map(lambda z, i=i: z[i], batched)),
            strict=True,
        ):
            np.testing.assert_allclose(a, b, rtol=1e-12)
            np.testing.assert_allclose(a, c, rtol=1e-12)


def test_float32__stays_float32():
    p_b, _, q0, q1, _ = _rand(8)
    got = L.learn_transitions(
        jnp.asarray(p_b, jnp.float32),
        jnp.asarray(q0, jnp.float32),
        jnp.asarray(q1, jnp.float32),
        0,
        lr=0.5,
        forget=0.9,
    )
    assert got.dtype == jnp.float32


def test_bad_shapes__name_the_field():
    p_b, p_a, q0, q1, _ = _rand(9)
    with pytest.raises(ValueError, match="p_b"):
        L.learn_transitions(jnp.asarray(p_a), jnp.asarray(q0), jnp.asarray(q1), 0)
    with pytest.raises(ValueError, match="posterior"):
        L.learn_transitions(jnp.asarray(p_b), jnp.asarray(q0), jnp.ones(3) / 3, 0)
    with pytest.raises(ValueError, match="forget"):
        L.learn_likelihood(jnp.asarray(p_a), 0, jnp.asarray(q0), forget=1.5)
    with pytest.raises(ValueError, match="outcome"):
        L.learn_likelihood(jnp.asarray(p_a), jnp.ones(2), jnp.asarray(q0))
    with pytest.raises(ValueError, match="covs"):
        L.niw_prior(jnp.zeros((3, 2)), jnp.zeros((3, 2)))


def test_learn_preferences__counts_outcomes_with_forgetting_and_structural_zeros():
    p_c = jnp.asarray([2.0, 0.0, 1.0, 0.5])
    got = L.learn_preferences(p_c, 2, lr=0.5, forget=0.9)
    np.testing.assert_allclose(got, [1.8, 0.0, 1.4, 0.45], rtol=1e-12)
    # an outcome where the count is a structural zero adds nothing; a distribution adds its mass
    np.testing.assert_allclose(L.learn_preferences(p_c, 1), p_c)
    soft = L.learn_preferences(p_c, jnp.asarray([0.5, 0.2, 0.3, 0.0]))
    np.testing.assert_allclose(soft, [2.5, 0.0, 1.3, 0.5], rtol=1e-12)
    eps = np.finfo(np.float64).eps  # clipped before the mean and inside the log, as pymdp's
    clipped = np.clip(np.asarray(got), eps, None)
    want = np.log(np.clip(clipped / clipped.sum(), eps, None))
    np.testing.assert_allclose(L.log_dirichlet_mean(got), want)


def test_learn_initial__matches_pymdp_legacy_update_state_prior_dirichlet():
    from pymdp.legacy import learning as legacy
    from pymdp.legacy import utils as lu

    rng = np.random.default_rng(7)
    p_d = [rng.gamma(2.0, size=4), np.array([1.0, 0.0, 3.0])]
    qs = [rand_stochastic(rng, (4,)), np.array([0.2, 0.3, 0.5])]
    theirs = legacy.update_state_prior_dirichlet(
        lu.obj_array_from_list([p.copy() for p in p_d]), lu.obj_array_from_list(qs), lr=0.6
    )
    for p, q, t in zip(p_d, qs, theirs, strict=True):
        got = L.learn_initial(jnp.asarray(p), jnp.asarray(q), lr=0.6)
        np.testing.assert_allclose(got, t, rtol=1e-12)
    # a factorised model's (F, S) counts learn every factor at once, with forgetting
    stacked = rng.gamma(2.0, size=(2, 3))
    q2 = rand_stochastic(rng, (2, 3))
    got = L.learn_initial(jnp.asarray(stacked), jnp.asarray(q2), lr=2.0, forget=0.5)
    np.testing.assert_allclose(got, 0.5 * stacked + 2.0 * q2, rtol=1e-12)


def test_learn_habits__adds_the_policy_posterior():
    rng = np.random.default_rng(8)
    p_e = rng.gamma(2.0, size=6)
    q_pi = rand_stochastic(rng, (6,))
    got = jax.jit(lambda p, q: L.learn_habits(p, q, lr=0.3, forget=0.8))(
        jnp.asarray(p_e), jnp.asarray(q_pi)
    )
    np.testing.assert_allclose(got, 0.8 * p_e + 0.3 * q_pi, rtol=1e-12)
    with pytest.raises(ValueError, match="q_pi"):
        L.learn_habits(jnp.asarray(p_e), jnp.ones(5) / 5)
    with pytest.raises(ValueError, match="p_c"):
        L.learn_preferences(jnp.ones((2, 3)), 0)
    with pytest.raises(ValueError, match="forget"):
        L.learn_initial(jnp.ones(3), jnp.ones(3) / 3, forget=0.0)


def test_learn_prior_counts__first_step_only_for_initial_and_apply():
    from aifjax import mdp

    built = mdp.make_discrete_model(
        [np.eye(3), np.full((2, 3), 0.5)], [np.tile(np.eye(3), (2, 1, 1))], a_deps=[(0,), (0,)]
    )
    model = built[1] if isinstance(built[0], mdp.Structure) else built  # formerly (st, model)
    counts = L.PriorCounts(
        p_c=(jnp.ones(3), None), p_d=(jnp.asarray([1.0, 2.0, 1.0]),), p_e=jnp.ones(2)
    )
    qs = (jnp.asarray([0.1, 0.6, 0.3]),)
    q_pi = jnp.asarray([0.25, 0.75])
    first = L.learn_prior_counts(counts, jnp.asarray([2, 1]), qs, q_pi, jnp.asarray(True))
    later = L.learn_prior_counts(first, jnp.asarray([0, 1]), qs, q_pi, jnp.asarray(False))
    np.testing.assert_allclose(later.p_c[0], [2.0, 1.0, 2.0])
    assert later.p_c[1] is None
    np.testing.assert_allclose(first.p_d[0], [1.1, 2.6, 1.3])
    np.testing.assert_allclose(later.p_d[0], first.p_d[0])  # D learns at an episode's start
    np.testing.assert_allclose(later.p_e, [1.5, 2.5])
    applied = L.apply_prior_counts(model, later)
    np.testing.assert_allclose(applied.log_c[0], np.log([0.4, 0.2, 0.4]))
    np.testing.assert_allclose(applied.log_c[1], model.log_c[1])
    np.testing.assert_allclose(applied.initial[0], np.asarray(first.p_d[0]) / 5.0)
    assert L.apply_prior_counts(model, None) is model


def test_discrete_agent__learned_c_d_e_act_as_the_same_fixed_c_d_e():
    from aifjax import mdp
    from aifjax.mdp_agent import DiscreteAgentConfig, make_discrete_agent

    rng = np.random.default_rng(9)
    a = np.swapaxes(rand_stochastic(rng, (3, 4)), 0, 1)  # (O=4, S=3)
    b = rand_stochastic(rng, (2, 3, 3))
    built = mdp.make_discrete_model([a], [b])
    pair = isinstance(built[0], mdp.Structure)  # make_discrete_model's former (st, model)
    model, st = (built[1], built[0]) if pair else (built, built.structure)
    config = DiscreteAgentConfig(depth=2, lr_c=0.5, lr_e=2.0, lr_d=1.5)
    agent = make_discrete_agent(st, config)
    counts = L.PriorCounts(
        p_c=(jnp.asarray([1.0, 4.0, 0.5, 2.0]),),
        p_d=(jnp.asarray([3.0, 1.0, 1.0]),),
        p_e=jnp.asarray(rng.gamma(2.0, size=len(agent.policies))),
    )
    state = agent.init(model, None, counts)
    np.testing.assert_allclose(state.prior[0], [0.6, 0.2, 0.2])  # D is the mean of p_D
    step = jax.jit(agent.step)
    for t, o in enumerate([1, 3, 1]):
        c = state.counts
        fixed = make_discrete_agent(st, config, log_habit=L.log_dirichlet_mean(c.p_e))
        fixed_model = model._replace(log_c=(L.log_dirichlet_mean(c.p_c[0]),))
        want_state = fixed.init(fixed_model)._replace(prior=state.prior, posterior=state.posterior)
        want_state = want_state._replace(action=state.action, step=state.step)
        _, _, want = jax.jit(fixed.step)(jax.random.key(t), fixed_model, want_state, jnp.array([o]))
        state, _, trace = step(jax.random.key(t), model, state, jnp.array([o]))
        np.testing.assert_allclose(trace.q_pi, want.q_pi, atol=1e-12)
        np.testing.assert_allclose(
            state.counts.p_e, c.p_e + 2.0 * np.asarray(trace.q_pi), rtol=1e-12
        )
    np.testing.assert_allclose(state.counts.p_c[0], [1.0, 5.0, 0.5, 2.5])  # lr_c 0.5 per outcome
    first = counts.p_d[0] + 1.5 * np.asarray(
        jax.jit(agent.step)(
            jax.random.key(0), model, agent.init(model, None, counts), jnp.array([1])
        )[2].posterior[0]
    )
    np.testing.assert_allclose(state.counts.p_d[0], first, rtol=1e-12)  # learned at step 0 only
