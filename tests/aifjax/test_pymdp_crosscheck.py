"""Cross-check with pymdp 1.0: per-policy utility and state information gain (categorical)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from pymdp import control  # the bench extra, installed by `make install`

import aifjax as ax
from tests.aifjax.randmodels import rand_stochastic


@pytest.mark.parametrize(
    ("f", "s", "o", "a", "k"), [(2, 6, 6, 2, 3), (1, 5, 3, 3, 2), (3, 1, 2, 2, 1)]
)
def test_exhaustive_efe__matches_pymdp_utility_and_info_gain(f, s, o, a, k):
    rng = np.random.default_rng(f * 100 + s)
    mats = np.swapaxes(rand_stochastic(rng, (f, s, o), zeros=True), -1, -2)  # (F, O, S)
    trans = rand_stochastic(rng, (f, a, s, s), zeros=True)  # (F, A, S, S) row = from
    log_c = rng.normal(size=(f, o))
    qs = rand_stochastic(rng, (f, s))

    obs = [ax.categorical_obs(mats[i]) for i in range(f)]
    lp = np.stack([ax.categorical_log_preference(obs[i], log_c[i]) for i in range(f)])
    model = ax.make_model(obs, trans, lp, qs)
    policies = ax.enumerate_policies(a, k)
    ours = ax.exhaustive_efe(model, jnp.asarray(qs), policies, jnp.ones(f), discount=1.0, lam=1.0)

    # pymdp: B[f][s', s, u] (column convention), one control factor per state factor; the joint
    # action a drives every factor with its own control a, so a policy row is (a,) * F.
    A = [jnp.asarray(mats[i]) for i in range(f)]
    B = [jnp.asarray(np.moveaxis(np.swapaxes(trans[i], -1, -2), 0, -1)) for i in range(f)]
    C = [jnp.asarray(log_c[i]) for i in range(f)]
    q0 = [jnp.asarray(qs[i]) for i in range(f)]
    deps_a = [[i] for i in range(f)]
    deps_b = [[i] for i in range(f)]

    def pymdp_terms(pol, utility, info):
        return control.compute_neg_efe_policy(
            q0,
            A,
            B,
            C,
            None,
            None,
            deps_a,
            deps_b,
            pol,
            use_utility=utility,
            use_states_info_gain=info,
        )

    util_fn = jax.jit(lambda p: pymdp_terms(p, True, False))
    info_fn = jax.jit(lambda p: pymdp_terms(p, False, True))
    for p, pol in enumerate(policies):
        pol_arr = jnp.asarray(np.repeat(pol[:, None], f, axis=1))  # (K, F)
        np.testing.assert_allclose(ours.utility[p], util_fn(pol_arr), atol=1e-5, rtol=0)
        np.testing.assert_allclose(ours.info_gain[p], info_fn(pol_arr), atol=1e-5, rtol=0)
        np.testing.assert_allclose(-ours.g[p], util_fn(pol_arr) + info_fn(pol_arr), atol=1e-5)
