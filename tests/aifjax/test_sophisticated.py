"""aifjax.sophisticated: recursive EFE against a numpy brute force; jit, vmap; errors."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aifjax import mdp
from aifjax.sophisticated import SIConfig, sophisticated_search

NO_PRUNING = dict(
    policy_prune_threshold=0.0,
    observation_prune_threshold=0.0,
    entropy_stop_threshold=0.0,
    gamma=2.0,
    prune_penalty=50.0,
)


def _pair(out):
    """(structure, model): make_discrete_model returns the pair, or a model carrying it."""
    return (out.structure, out) if hasattr(out, "structure") else tuple(out)


def _search(st, model, qs, cfg):
    return jax.jit(lambda m, q: sophisticated_search(st, m, q, cfg))(model, tuple(qs))


def _model(seed=0):
    rng = np.random.default_rng(seed)
    a = rng.dirichlet(np.ones(3), size=2).T  # (O=3, S=2)
    b = np.stack([np.eye(2), np.eye(2)[::-1] * 0.9 + 0.05])  # (U=2, S, S)
    b = b / b.sum(-1, keepdims=True)
    return _pair(mdp.make_discrete_model([a], [b], log_c=[np.array([0.0, 1.0, -1.0])]))


def _brute(a, b, c, q, h, gamma, pen, branching):
    """V(q) by the recursion of the module doc with no pruning, in numpy."""
    vals = []
    for u in range(b.shape[0]):
        nxt = q @ b[u]
        qo = a @ nxt
        h_a = -np.sum(a * np.log(np.clip(a, 1e-300, None)), axis=0)
        n = qo @ c - np.sum(qo * np.log(np.clip(qo, 1e-300, None))) - h_a @ nxt
        if h > 1:
            for o in range(a.shape[0]):
                if qo[o] > 0:
                    post = a[o] * nxt / (a[o] @ nxt)
                    n += qo[o] / qo.sum() * _brute(a, b, c, post, h - 1, gamma, pen, branching)[0]
        vals.append(n)
    slots = np.concatenate([vals, np.full(branching - len(vals), -pen)])
    pi = np.exp(gamma * (slots - slots.max()))
    pi /= pi.sum()
    return float(pi @ slots), pi[: len(vals)]


@pytest.mark.parametrize("horizon", [1, 3])
def test_search__equals_numpy_recursion_without_pruning(horizon):
    st, model = _model()
    cfg = SIConfig(horizon=horizon, max_branching=3, **NO_PRUNING)
    q0 = (jnp.array([0.7, 0.3]),)
    out = _search(st, model, q0, cfg)
    a, b, c = (np.asarray(x[0]) for x in (model.likelihoods, model.transitions, model.log_c))
    value, pi = _brute(a, b, c, np.asarray(q0[0]), horizon, 2.0, 50.0, 3)
    np.testing.assert_allclose(out.value, value, rtol=1e-9)
    np.testing.assert_allclose(out.q_pi, pi, rtol=1e-9)
    assert out.q_pi.shape == (2,) and out.values.shape == (2,) and int(out.depth) == horizon


def test_search__jit_and_vmap_equal_single_calls():
    st, model = _model(1)
    cfg = SIConfig(horizon=3, max_branching=3, gamma=2.0)
    qs = jnp.array([[0.9, 0.1], [0.5, 0.5], [0.2, 0.8]])
    batched = jax.jit(jax.vmap(lambda q: sophisticated_search(st, model, (q,), cfg)))(qs)
    for i, q in enumerate(qs):
        single = _search(st, model, (q,), cfg)
        np.testing.assert_allclose(batched.q_pi[i], single.q_pi, rtol=1e-12, atol=1e-15)
        np.testing.assert_allclose(batched.value[i], single.value, rtol=1e-12)


def test_search__pruning_cuts_unlikely_actions_and_entropy_stops():
    st, model = _model(2)
    q0 = (jnp.array([0.8, 0.2]),)
    sharp = dict(max_branching=3, gamma=50.0, entropy_stop_threshold=0.0)
    cut = sophisticated_search(
        st, model, q0, SIConfig(horizon=2, policy_prune_threshold=0.5, **sharp)
    )
    kept = int(np.argmax(cut.q_pi))
    assert float(cut.values[1 - kept]) == -512.0  # not expanded: worth -prune_penalty
    # entropy <= log 3 < 10: the search stops after one horizon, as a horizon-1 search
    stop = sophisticated_search(
        st, model, q0, SIConfig(horizon=3, max_branching=3, entropy_stop_threshold=10.0)
    )
    one = sophisticated_search(st, model, q0, SIConfig(horizon=1, max_branching=3))
    assert int(stop.depth) == 1
    np.testing.assert_allclose(stop.q_pi, one.q_pi, rtol=1e-12)


def test_search__rejects_gaussian_and_too_many_actions():
    st, model = _model()
    with pytest.raises(ValueError, match="max_branching"):
        sophisticated_search(st, model, model.initial, SIConfig(max_branching=1))
    with pytest.raises(ValueError, match="horizon"):
        SIConfig(horizon=0)
    from aifjax.types import GaussianObs

    g = GaussianObs(jnp.zeros((2, 1)), jnp.ones((2, 1, 1)))
    st_g, model_g = _pair(mdp.make_discrete_model([g], [np.stack([np.eye(2)] * 2)]))
    with pytest.raises(ValueError, match="Gaussian"):
        sophisticated_search(st_g, model_g, model_g.initial, SIConfig(max_branching=3))
