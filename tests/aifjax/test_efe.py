"""Expected free energy: exhaustive enumeration and greedy rollout against numpy brute force."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import aifjax as ax
from aifjax.efe import contract, enumerated_efe
from tests.aifjax.randmodels import (
    np_categorical_mi,
    np_gauss_kl,
    np_pairwise,
    np_pairwise_mi,
    rand_stochastic,
    random_categorical_model,
    random_gaussian_model,
)

# ---------------------------------------------------------------- numpy brute force


def np_one_step(raw, b, w, lam):
    """PV, EV, G (A,) and predicted beliefs (A, F, S) by explicit loops."""
    trans = raw["transitions"].astype(np.float64)
    f_n, a_n = trans.shape[:2]
    pv, ev, qs = np.zeros(a_n), np.zeros(a_n), []
    for a in range(a_n):
        q = np.stack([b[f] @ trans[f, a] for f in range(f_n)])
        qs.append(q)
        for f in range(f_n):
            pv[a] += w[f] * np.sum(q[f] * raw["log_preference"][f])
            if "matrix" in raw:
                ev[a] += np_categorical_mi(q[f], raw["matrix"][f])
            else:
                dmat = np_pairwise(raw["means"][f], raw["covs"][f], np_gauss_kl)
                ev[a] += np_pairwise_mi(q[f], dmat)
    return pv, ev, -(pv + lam * ev), np.stack(qs)


def np_exhaustive(raw, b, policies, w, gamma, lam):
    out = np.zeros((len(policies), 3))
    for p, pol in enumerate(policies):
        bb = b.copy()
        for t, a in enumerate(pol):
            pv, ev, g, q = np_one_step(raw, bb, w, lam)
            out[p] += gamma**t * np.array([pv[a], ev[a], g[a]])
            bb = q[a]
    return out


def np_greedy(raw, b, w, first, horizon, gamma, lam, lagged):
    total, comps, actions = 0.0, np.zeros(2), []
    a, prev = first, first
    for t in range(horizon):
        pv, ev, g, q = np_one_step(raw, b, w, lam)
        choice = int(np.argmin(g))
        if t > 0:
            a = prev if lagged else choice
        actions.append(a)
        total += gamma**t * g[a]
        comps += gamma**t * np.array([pv[a], ev[a]])
        b = q[a]
        prev = choice
    return total, comps, np.array(actions)


CASES = [  # kind, F, S, A, K
    ("gaussian", 1, 1, 1, 1),
    ("gaussian", 2, 5, 3, 2),
    ("gaussian", 1, 5, 2, 3),
    ("categorical", 2, 1, 3, 2),
    ("categorical", 2, 5, 2, 3),
    ("categorical", 1, 2, 5, 1),
]


def _model(kind, f, s, a, dtype, seed):
    rng = np.random.default_rng(seed)
    if kind == "gaussian":
        return random_gaussian_model(rng, f=f, s=s, o=2, a=a, dtype=dtype, zeros=True)
    return random_categorical_model(rng, f=f, s=s, o=3, a=a, dtype=dtype, zeros=True)


@pytest.mark.parametrize("dtype", [np.float32, np.float64])
@pytest.mark.parametrize("case", CASES)
def test_exhaustive_efe__matches_brute_force(case, dtype):
    kind, f, s, a, k = case
    model, raw = _model(kind, f, s, a, dtype, seed=s * 31 + a)
    rng = np.random.default_rng(1)
    b = rand_stochastic(rng, (f, s), zeros=True)
    w = rng.random(f)
    pols = ax.enumerate_policies(a, k)
    assert pols.shape == (a**k, k)
    assert {tuple(p) for p in pols} == set(itertools.product(range(a), repeat=k))
    got = jax.jit(lambda m, b, p, w: ax.exhaustive_efe(m, b, p, w, discount=0.9, lam=0.5))(
        model, jnp.asarray(b, dtype), pols, jnp.asarray(w, dtype)
    )
    assert got.g.shape == (a**k,) and got.g.dtype == dtype
    want = np_exhaustive(raw, b, pols, w, 0.9, 0.5)
    tol = 2e-4 if dtype == np.float32 else 1e-10
    np.testing.assert_allclose(np.stack(got[:3], axis=1), want, rtol=tol, atol=tol)


def _previous_choice(scores, memory):
    # a ChoiceFn with memory: apply the previous step's argmin
    return memory, jnp.argmin(scores).astype(jnp.int32)


@pytest.mark.parametrize("lagged", [False, True])
@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_greedy_efe__matches_numpy_loop(kind, lagged):
    model, raw = _model(kind, 2, 5, 3, np.float64, seed=3)
    rng = np.random.default_rng(2)
    b = rand_stochastic(rng, (2, 5))
    w = np.array([0.3, 0.7])
    cfg = ax.RolloutConfig(horizon=25, discount=0.95)
    rule = _previous_choice if lagged else ax.argmin_choice
    score = ax.model_score_fn(0.5)
    fn = jax.jit(lambda m, b, w: ax.greedy_efe(score, cfg, (m, w, None), b, None, 3, choose=rule))
    got = fn(model, jnp.asarray(b), jnp.asarray(w))
    assert got.g.shape == (3,) and got.actions.shape == (3, 25)
    for first in range(3):
        total, comps, actions = np_greedy(raw, b, w, first, 25, 0.95, 0.5, lagged)
        np.testing.assert_array_equal(got.actions[first], actions)
        np.testing.assert_allclose(got.g[first], total, rtol=1e-10)
        np.testing.assert_allclose(got.components.utility[first], comps[0], rtol=1e-10)
        np.testing.assert_allclose(got.components.info_gain[first], comps[1], rtol=1e-10)
        np.testing.assert_allclose(got.components.g[first], total, rtol=1e-10)


def test_greedy_efe__horizon_one_equals_depth_one():
    model, _ = _model("categorical", 2, 5, 3, np.float64, seed=4)
    b = model.initial
    w = jnp.array([1.0, 2.0])
    r = ax.greedy_efe(
        ax.model_score_fn(0.5), ax.RolloutConfig(horizon=1), (model, w, None), b, None, 3
    )
    e = ax.exhaustive_efe(model, b, ax.enumerate_policies(3, 1), w, discount=0.99, lam=0.5)
    np.testing.assert_allclose(r.g, e.g, rtol=1e-12)


def test_exhaustive_efe__rejects_policies_not_2d():
    with pytest.raises(ValueError, match="policies must have shape"):
        m, _ = _model("categorical", 1, 2, 2, np.float64, 0)
        ax.exhaustive_efe(m, m.initial, np.zeros(3, np.int32), jnp.ones(1), discount=0.9, lam=0.5)


# ---------------------------------------------------------------- jit, batching, retracing

_MODEL, _RAW = _model("gaussian", 2, 5, 2, np.float64, seed=11)
_POLS = ax.enumerate_policies(2, 3)


def _efe(model, b):
    return ax.exhaustive_efe(model, b, _POLS, jnp.ones(2), discount=0.99, lam=0.5)


_efe_jit = jax.jit(_efe)
_belief = st.lists(st.floats(0.0, 1.0), min_size=10, max_size=10).filter(
    lambda x: sum(x[:5]) > 1e-3 and sum(x[5:]) > 1e-3
)


@settings(max_examples=10, deadline=None)
@given(_belief)
def test_exhaustive_efe__unchanged_by_jit(x):
    b = np.asarray(x).reshape(2, 5)
    b = jnp.asarray(b / b.sum(axis=1, keepdims=True))
    eager = _efe(_MODEL, b)
    jitted = _efe_jit(_MODEL, b)
    for e, j in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(e, j, rtol=1e-12, atol=1e-12)


def test_efe__batched_call_equals_loop_and_shares_the_model():
    rng = np.random.default_rng(0)
    beliefs = jnp.asarray(rand_stochastic(rng, (7, 2, 5)))
    cfg = ax.RolloutConfig(horizon=30)
    score = ax.model_score_fn(0.5)

    def one(m, b):
        return ax.greedy_efe(score, cfg, (m, jnp.ones(2), None), b, None, 2)

    batched = jax.jit(jax.vmap(one, in_axes=(None, 0)))(_MODEL, beliefs)
    assert batched.g.shape == (7, 2)
    one_jit = jax.jit(one)
    for i in range(7):
        single = one_jit(_MODEL, beliefs[i])
        np.testing.assert_allclose(batched.g[i], single.g, rtol=1e-12)
        np.testing.assert_array_equal(batched.actions[i], single.actions)
    # in_axes=None: the model's leaves enter the computation unbatched (no per-slot copy)
    jaxpr = jax.make_jaxpr(jax.vmap(one, in_axes=(None, 0)))(_MODEL, beliefs)
    model_vars = jaxpr.jaxpr.invars[: len(jax.tree.leaves(_MODEL))]
    assert [v.aval.shape for v in model_vars] == [x.shape for x in jax.tree.leaves(_MODEL)]


def test_efe__one_compilation_for_repeated_calls():
    traces = []
    cfg = ax.RolloutConfig(horizon=10)

    def fn(m, b, w):
        traces.append(1)
        return ax.greedy_efe(ax.model_score_fn(0.5), cfg, (m, w, None), b, None, 2)

    jf = jax.jit(fn)
    rng = np.random.default_rng(0)
    for _ in range(4):
        b = jnp.asarray(rand_stochastic(rng, (2, 5)))
        jax.block_until_ready(jf(_MODEL, b, jnp.asarray(rng.random(2))))
    assert len(traces) == 1
    assert jf._cache_size() == 1


def test_greedy_efe__float32_stays_float32():
    m32, _ = _model("gaussian", 2, 5, 2, np.float32, seed=11)
    r = ax.greedy_efe(
        ax.model_score_fn(0.5),
        ax.RolloutConfig(horizon=5),
        (m32, jnp.ones(2, jnp.float32), None),
        m32.initial,
        None,
        2,
    )
    assert r.g.dtype == jnp.float32 and r.components.utility.dtype == jnp.float32


@pytest.mark.parametrize("case", CASES)
def test_enumerated_efe__equals_exhaustive_on_full_enumeration(case):
    kind, f, s, a, k = case
    model, _ = _model(kind, f, s, a, np.float64, seed=5)
    b = jnp.asarray(rand_stochastic(np.random.default_rng(6), (f, s), zeros=True))
    w = jnp.linspace(0.5, 1.5, f)
    fast = jax.jit(lambda m, b, w: enumerated_efe(m, b, k, w, discount=0.8, lam=0.7))(model, b, w)
    slow = ax.exhaustive_efe(model, b, ax.enumerate_policies(a, k), w, discount=0.8, lam=0.7)
    for x, y in zip(jax.tree.leaves(fast), jax.tree.leaves(slow), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_one_step_efe__fused_contraction_equals_dot(kind):
    model, _ = _model(kind, 2, 5, 3, np.float64, seed=8)
    b = jnp.asarray(rand_stochastic(np.random.default_rng(9), (2, 5)))
    w = jnp.array([0.4, 1.3])
    dot_c, dot_q = ax.one_step_efe(model, b, w, 0.5, "dot")
    fus_c, fus_q = jax.jit(lambda m, b, w: ax.one_step_efe(m, b, w, 0.5, "fused"))(model, b, w)
    np.testing.assert_allclose(fus_q, dot_q, rtol=1e-12)
    for x, y in zip(jax.tree.leaves(fus_c), jax.tree.leaves(dot_c), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


def test_contract__matches_einsum_and_rejects_unknown_lowering():
    rng = np.random.default_rng(0)
    for spec, xs, ys in [("fs,fast->aft", (2, 5), (2, 3, 5, 5)), ("adt,t->ad", (3, 2, 5), (5,))]:
        x, y = rng.normal(size=xs), rng.normal(size=ys)
        np.testing.assert_allclose(
            contract(spec, x, y, "fused"), np.einsum(spec, x, y), rtol=1e-12, atol=1e-12
        )
    with pytest.raises(ValueError, match="contraction must be"):
        contract("i,i->", np.ones(2), np.ones(2), "blas")
