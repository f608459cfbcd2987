"""jit equals eager and vmap equals the loop for the policy, learning and POMDP functions."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aifjax import learning as L
from aifjax import mdp, policy
from tests.aifjax.randmodels import rand_stochastic

_RNG = np.random.default_rng(0)
_N = 2  # batch size
_A = np.stack([rand_stochastic(_RNG, (4, 3)).T for _ in range(2)])  # modality A (O=3, S=4) x 2
_MODEL = mdp.make_discrete_model(
    [_A[0], rand_stochastic(_RNG, (4, 2, 3)).transpose(2, 0, 1)],
    [rand_stochastic(_RNG, (2, 4, 4)), rand_stochastic(_RNG, (3, 2, 2))],
    [jnp.asarray(_RNG.normal(size=3)), jnp.zeros(3)],
    a_deps=[[0], [0, 1]],
)
_ST = _MODEL.structure
_POLS = policy.enumerate_policies(_ST.num_controls, 1)


def _b(*shape):
    return jnp.asarray(rand_stochastic(_RNG, (_N, *shape)))


def _g(*shape):
    return jnp.asarray(_RNG.gamma(2.0, size=(_N, *shape)))


CASES = {
    "policy_posterior": (
        lambda g, e: policy.policy_posterior(g, 3.0, e),
        (jnp.asarray(_RNG.normal(size=(_N, 5))), jnp.log(_b(5))),
    ),
    "action_marginals": (
        lambda q: policy.action_marginals(q, _POLS, _ST.num_controls),
        (_b(len(_POLS)),),
    ),
    "dirichlet_mean": (lambda p: L.dirichlet_mean(p, -1), (_g(2, 3, 3),)),
    "learn_likelihood": (
        lambda p, q: L.learn_likelihood(p, 1, q, lr=0.5, forget=0.9),
        (_g(3, 4), _b(4)),
    ),
    "learn_transitions": (
        lambda p, a, b: L.learn_transitions(p, a, b, 1, forget=0.9),
        (_g(2, 4, 4), _b(4), _b(4)),
    ),
    "likelihood_novelty": (L.likelihood_novelty, (_g(3, 4), _b(4))),
    "transition_novelty": (L.transition_novelty, (_g(4, 4), _b(4), _b(4))),
    "mdp.infer_states": (
        lambda p0, p1: mdp.infer_states(_MODEL, (p0, p1), jnp.asarray([1, 2])),
        (_b(4), _b(2)),
    ),
    "mdp.predict": (
        lambda p0, p1: mdp.predict(_MODEL, (p0, p1), jnp.asarray([1, 2])),
        (_b(4), _b(2)),
    ),
    "mdp.all_policies_efe": (
        lambda p0, p1: mdp.all_policies_efe(_MODEL, (p0, p1), _POLS),
        (_b(4), _b(2)),
    ),
    "mdp.learn": (
        lambda p0, p1: mdp.learn(
            _MODEL,
            mdp.Learned(
                (jnp.asarray(_A[0]) + 1.0, None), (jnp.asarray(_MODEL.transitions[0]) + 1.0, None)
            ),
            jnp.asarray([0, 1]),
            (p0, p1),
            (p1[::-1][:2].sum() * p0, p1),
            jnp.asarray([1, 0]),
        ),
        (_b(4), _b(2)),
    ),
}


@pytest.mark.parametrize("name", sorted(CASES))
def test_jit_equals_eager_and_vmap_equals_loop(name):
    fn, args = CASES[name]
    batched = jax.vmap(fn)(*args)
    jitted = jax.jit(fn)
    for i in range(_N):
        one = [a[i] for a in args]
        eager = fn(*one)
        for x, y, z in zip(
            jax.tree.leaves(eager),
            jax.tree.leaves(jitted(*one)),
            jax.tree.leaves(jax.tree.map(lambda v, i=i: v[i], batched)),
            strict=True,
        ):
            np.testing.assert_allclose(x, y, rtol=1e-10, atol=1e-13)
            np.testing.assert_allclose(x, z, rtol=1e-10, atol=1e-13)


@pytest.mark.parametrize("dtype", [jnp.float32, jnp.float64])
def test_dtypes__are_kept(dtype):
    p = jnp.ones((2, 3, 3), dtype)
    q = jnp.full((3,), 1 / 3, dtype)
    assert L.learn_transitions(p, q, q, 0, lr=0.5, forget=0.9).dtype == dtype
    assert L.transition_novelty(p[0], q, q).dtype == dtype
    assert policy.policy_posterior(jnp.zeros(4, dtype), 2.0).dtype == dtype


def test_contract__dot_and_fused_agree():
    import dataclasses

    dot = _MODEL._replace(structure=dataclasses.replace(_ST, contract="dot"))
    qs = (jnp.full((4,), 0.25), jnp.asarray([0.3, 0.7]))
    a = mdp.all_policies_efe(_MODEL, qs, _POLS)
    b = mdp.all_policies_efe(dot, qs, _POLS)
    for x, y in zip(a, b, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-14)
    post = mdp.infer_states(dot, qs, jnp.asarray([1, 2]))
    for x, y in zip(post, mdp.infer_states(_MODEL, qs, jnp.asarray([1, 2])), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12)
