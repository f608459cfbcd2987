"""aifjax.policy: policy posterior, first-action marginals and action selection."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pymdp import control

from aifjax.policy import (
    action_marginals,
    enumerate_policies,
    policy_posterior,
    select_action,
    select_actions,
)


def test_policy_posterior__matches_numpy_softmax_with_habit():
    rng = np.random.default_rng(0)
    g, log_e = rng.normal(size=7), np.log(rng.dirichlet(np.ones(7)))
    want = np.exp(-4.0 * g + log_e)
    want /= want.sum()
    np.testing.assert_allclose(
        policy_posterior(jnp.asarray(g), 4.0, jnp.asarray(log_e)), want, rtol=1e-12
    )
    np.testing.assert_allclose(policy_posterior(jnp.asarray(g), 4.0).sum(), 1.0)


def test_policy_posterior__matches_pymdp_update_posterior_policies():
    rng = np.random.default_rng(1)
    neg_efe = jnp.asarray(rng.normal(size=5))
    e = jnp.asarray(rng.dirichlet(np.ones(5)))
    want = jax.nn.softmax(16.0 * neg_efe + jnp.log(e))
    np.testing.assert_allclose(policy_posterior(-neg_efe, 16.0, jnp.log(e)), want, atol=1e-12)


def test_action_marginals__match_pymdp_get_marginals():
    pols = enumerate_policies((3, 2), 2)
    q_pi = jnp.asarray(np.random.default_rng(2).dirichlet(np.ones(len(pols))))
    ours = action_marginals(q_pi, pols, (3, 2))
    with jax.numpy_rank_promotion("allow"):  # pymdp broadcasts implicitly
        theirs = control.get_marginals(q_pi, jnp.asarray(pols), [3, 2])
    for a, b in zip(ours, theirs, strict=True):
        np.testing.assert_allclose(a, b, atol=1e-12)
    joint = action_marginals(q_pi, pols[:, :, 0], 3)  # (P, K) joint actions
    np.testing.assert_allclose(joint[0], ours[0], atol=1e-12)


def test_select_action__deterministic_argmax_and_stochastic_frequencies():
    m = jnp.asarray([0.2, 0.5, 0.3])
    assert int(select_action(jax.random.key(0), m)) == 1
    keys = jax.random.split(jax.random.key(1), 4000)
    draws = jax.vmap(lambda k: select_action(k, m, "stochastic", 1.0))(keys)
    freq = np.bincount(np.asarray(draws), minlength=3) / 4000
    np.testing.assert_allclose(freq, m, atol=0.03)  # alpha = 1 samples the marginal itself
    sharp = jax.vmap(lambda k: select_action(k, m, "stochastic", 64.0))(keys)
    assert np.mean(np.asarray(sharp) == 1) > 0.99


def test_select_actions__jit_equals_eager_and_vmap_equals_loop():
    pols = enumerate_policies((3, 2), 1)
    rng = np.random.default_rng(3)
    q = jnp.asarray(rng.dirichlet(np.ones(len(pols)), size=4))
    keys = jax.random.split(jax.random.key(2), 4)

    def f(k, qp):
        return select_actions(k, qp, pols, (3, 2), "stochastic", 2.0)[0]

    batched = jax.vmap(f)(keys, q)
    for i in range(4):
        np.testing.assert_array_equal(batched[i], f(keys[i], q[i]))
        np.testing.assert_array_equal(jax.jit(f)(keys[i], q[i]), f(keys[i], q[i]))


def test_bad_shapes__name_the_field():
    with pytest.raises(ValueError, match="log_habit"):
        policy_posterior(jnp.zeros(3), 1.0, jnp.zeros(4))
    with pytest.raises(ValueError, match="policies"):
        action_marginals(jnp.ones(3) / 3, np.zeros((4, 1), np.int32), 2)
    with pytest.raises(ValueError, match="selection"):
        select_action(jax.random.key(0), jnp.ones(2) / 2, "greedy")
