"""Expected free energy: exhaustive enumeration and greedy rollout against numpy brute force."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import aifjax as ax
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
    got = jax.jit(lambda m, b, p, w: ax.exhaustive_efe(m, b, p, w, gamma=0.9, lam=0.5))(
        model, jnp.asarray(b, dtype), pols, jnp.asarray(w, dtype)
    )
    assert got.g.shape == (a**k,) and got.g.dtype == dtype
    want = np_exhaustive(raw, b, pols, w, 0.9, 0.5)
    tol = 2e-4 if dtype == np.float32 else 1e-10
    np.testing.assert_allclose(np.stack(got, axis=1), want, rtol=tol, atol=tol)


@pytest.mark.parametrize("lagged", [False, True])
@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_greedy_efe__matches_numpy_loop(kind, lagged):
    model, raw = _model(kind, 2, 5, 3, np.float64, seed=3)
    rng = np.random.default_rng(2)
    b = rand_stochastic(rng, (2, 5))
    w = np.array([0.3, 0.7])
    cfg = ax.RolloutConfig(horizon=25, gamma=0.95, lagged=lagged)
    fn = jax.jit(lambda m, b, w: ax.greedy_efe(ax.model_score_fn(0.5), cfg, (m, w), b, None, 3))
    got = fn(model, jnp.asarray(b), jnp.asarray(w))
    assert got.g.shape == (3,) and got.actions.shape == (3, 25)
    for first in range(3):
        total, comps, actions = np_greedy(raw, b, w, first, 25, 0.95, 0.5, lagged)
        np.testing.assert_array_equal(got.actions[first], actions)
        np.testing.assert_allclose(got.g[first], total, rtol=1e-10)
        np.testing.assert_allclose(got.components.pv[first], comps[0], rtol=1e-10)
        np.testing.assert_allclose(got.components.ev[first], comps[1], rtol=1e-10)
        np.testing.assert_allclose(got.components.g[first], total, rtol=1e-10)


def test_greedy_efe__horizon_one_equals_depth_one():
    model, _ = _model("categorical", 2, 5, 3, np.float64, seed=4)
    b = model.initial
    w = jnp.array([1.0, 2.0])
    r = ax.greedy_efe(ax.model_score_fn(0.5), ax.RolloutConfig(horizon=1), (model, w), b, None, 3)
    e = ax.exhaustive_efe(model, b, ax.enumerate_policies(3, 1), w, gamma=0.99, lam=0.5)
    np.testing.assert_allclose(r.g, e.g, rtol=1e-12)


def _scalar_score(params, pos, aux):
    # A generic ScoreFn: the belief is a scalar position, aux counts the steps taken with
    # action 1, and g penalises the distance from a target that moves with aux.
    target = params + 0.5 * aux
    nxt = jnp.stack([pos - 1.0, pos + 1.0])
    return ax.OneStep(
        g=(nxt - target) ** 2,
        components={"d": nxt - target},
        next_belief=nxt,
        next_aux=jnp.stack([aux, aux + 1.0]),
    )


@pytest.mark.parametrize("lagged", [False, True])
def test_greedy_rollout__threads_custom_aux_and_belief(lagged):
    cfg = ax.RolloutConfig(horizon=12, gamma=0.9, lagged=lagged)
    got = jax.jit(lambda p, b, x: ax.greedy_efe(_scalar_score, cfg, p, b, x, 2))(3.0, 0.0, 0.0)
    for first in range(2):
        pos, aux, g, d, acts, prev = 0.0, 0.0, 0.0, 0.0, [], first
        for t in range(12):
            target = 3.0 + 0.5 * aux
            nxt = np.array([pos - 1.0, pos + 1.0])
            gs = (nxt - target) ** 2
            choice = int(np.argmin(gs))
            a = first if t == 0 else (prev if lagged else choice)
            acts.append(a)
            g += 0.9**t * gs[a]
            d += 0.9**t * (nxt[a] - target)
            pos, aux, prev = nxt[a], aux + a, choice
        np.testing.assert_array_equal(got.actions[first], acts)
        np.testing.assert_allclose(got.g[first], g, rtol=1e-12)
        np.testing.assert_allclose(got.components["d"][first], d, rtol=1e-12)


def test_greedy_rollout__lagged_and_current_rules_differ():
    runs = [
        ax.greedy_rollout(_scalar_score, ax.RolloutConfig(horizon=12, lagged=lag), 3.0, 0.0, 0.0, 0)
        for lag in (False, True)
    ]
    assert not np.array_equal(runs[0].actions, runs[1].actions)


def _ring_score(params, pos, aux):
    # A finite-state ScoreFn: the belief is a position on a ring of `params` cells, so every
    # greedy rollout ends in an exact cycle (aux counts steps, bounded to stay finite).
    n = params
    nxt = jnp.stack([(pos + 1.0) % n, (pos + 3.0) % n])
    g = jnp.stack([jnp.cos(pos), jnp.sin(2.0 * pos) + 0.1])
    return ax.OneStep(
        g=g,
        components={"pos": nxt, "aux": jnp.stack([aux, aux])},
        next_belief=nxt,
        next_aux=jnp.minimum(jnp.stack([aux + 1.0, aux + 2.0]), 5.0),
    )


def _ring_period(cells, first, lagged, horizon):
    # numpy run of _ring_score: the eventual period of its carry (pos, aux, greedy choice)
    pos, aux, prev, seen = 0.0, 0.0, first, []
    for t in range(horizon):
        g = np.array([np.cos(pos), np.sin(2.0 * pos) + 0.1])
        choice = int(np.argmin(g))
        a = first if t == 0 else (prev if lagged else choice)
        pos = [(pos + 1.0) % cells, (pos + 3.0) % cells][a]
        aux = min([aux + 1.0, aux + 2.0][a], 5.0)
        prev = choice
        seen.append((pos, aux, prev))
    last = seen[-1]
    return next(p for p in range(1, horizon) if seen[-1 - p] == last)


@pytest.mark.parametrize("lagged", [False, True])
@pytest.mark.parametrize("cells", [1, 2, 3, 5, 7])
def test_greedy_rollout__cycle_equals_plain_scan_and_stops_early(cells, lagged):
    plain = ax.RolloutConfig(horizon=60, gamma=0.97, lagged=lagged)
    cycled = ax.RolloutConfig(horizon=60, gamma=0.97, lagged=lagged, cycle=8, cycle_from=16)
    run = jax.jit(ax.greedy_rollout, static_argnums=(0, 1))
    for first in range(2):
        want = run(_ring_score, plain, float(cells), 0.0, 0.0, first)
        got = run(_ring_score, cycled, float(cells), 0.0, 0.0, first)
        np.testing.assert_array_equal(got.actions, want.actions)
        np.testing.assert_allclose(got.g, want.g, rtol=1e-12, atol=1e-12)
        for key in ("pos", "aux"):
            np.testing.assert_allclose(got.components[key], want.components[key], rtol=1e-12)
        assert int(want.scored) == 60
        if 8 % _ring_period(cells, first, lagged, 60) == 0:  # the lag 8 sees periods 1, 2, 4, 8
            assert int(got.scored) in (16, 24, 32)
        else:
            assert int(got.scored) == 60


def test_greedy_rollout__cycle_never_found_scores_every_step():
    # _scalar_score drifts (aux grows without bound): no carry ever repeats
    cfg = ax.RolloutConfig(horizon=30, gamma=0.9, cycle=4, cycle_from=8)
    got = ax.greedy_efe(_scalar_score, cfg, 3.0, 0.0, 0.0, 2)
    want = ax.greedy_efe(_scalar_score, ax.RolloutConfig(horizon=30, gamma=0.9), 3.0, 0.0, 0.0, 2)
    np.testing.assert_array_equal(got.scored, [30, 30])
    np.testing.assert_array_equal(got.actions, want.actions)
    np.testing.assert_allclose(got.g, want.g, rtol=1e-12)


@pytest.mark.parametrize("horizon", [1, 3, 9])
def test_greedy_rollout__cycle_with_short_horizons(horizon):
    # horizons below the chunk length: the overshooting steps are not added
    for cycle, start in ((8, 0), (2, 4)):
        cfg = ax.RolloutConfig(horizon=horizon, cycle=cycle, cycle_from=start, unroll=3)
        got = ax.greedy_rollout(_ring_score, cfg, 5.0, 0.0, 0.0, 1)
        want = ax.greedy_rollout(_ring_score, ax.RolloutConfig(horizon=horizon), 5.0, 0.0, 0.0, 1)
        np.testing.assert_array_equal(got.actions, want.actions)
        np.testing.assert_allclose(got.g, want.g, rtol=1e-12)


@pytest.mark.parametrize("cycle", [0, 8])
def test_greedy_rollout__prefix_is_applied_then_greedy(cycle):
    prefix = jnp.asarray([1, 1, 0], jnp.int32)
    cfg = ax.RolloutConfig(horizon=12, gamma=0.9, lagged=True, cycle=cycle)
    got = ax.greedy_rollout(_scalar_score, cfg, 3.0, 0.0, 0.0, prefix)
    pos, aux, g, acts, prev = 0.0, 0.0, 0.0, [], 1
    for t in range(12):
        target = 3.0 + 0.5 * aux
        nxt = np.array([pos - 1.0, pos + 1.0])
        gs = (nxt - target) ** 2
        a = int(prefix[t]) if t < 3 else prev
        acts.append(a)
        g += 0.9**t * gs[a]
        pos, aux, prev = nxt[a], aux + a, int(np.argmin(gs))
    np.testing.assert_array_equal(got.actions, acts)
    np.testing.assert_allclose(got.g, g, rtol=1e-12)
    with pytest.raises(ValueError, match=r"prefix of 1\.\.12"):
        ax.greedy_rollout(_scalar_score, cfg, 3.0, 0.0, 0.0, jnp.zeros(13, jnp.int32))


def test_rollout_config__rejects_bad_values():
    with pytest.raises(ValueError, match="horizon"):
        ax.RolloutConfig(horizon=0)
    with pytest.raises(ValueError, match="gamma"):
        ax.RolloutConfig(gamma=1.5)
    with pytest.raises(ValueError, match="cycle must be >= 0"):
        ax.RolloutConfig(cycle=-1)
    with pytest.raises(ValueError, match="cycle_from must be >= 0"):
        ax.RolloutConfig(cycle=4, cycle_from=-2)
    with pytest.raises(ValueError, match="policies must have shape"):
        m, _ = _model("categorical", 1, 2, 2, np.float64, 0)
        ax.exhaustive_efe(m, m.initial, np.zeros(3, np.int32), jnp.ones(1), gamma=0.9, lam=0.5)


# ---------------------------------------------------------------- jit, batching, retracing

_MODEL, _RAW = _model("gaussian", 2, 5, 2, np.float64, seed=11)
_POLS = ax.enumerate_policies(2, 3)


def _efe(model, b):
    return ax.exhaustive_efe(model, b, _POLS, jnp.ones(2), gamma=0.99, lam=0.5)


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
    for e, j in zip(eager, jitted, strict=True):
        np.testing.assert_allclose(e, j, rtol=1e-12, atol=1e-12)


def test_efe__batched_call_equals_loop_and_shares_the_model():
    rng = np.random.default_rng(0)
    beliefs = jnp.asarray(rand_stochastic(rng, (7, 2, 5)))
    cfg = ax.RolloutConfig(horizon=30)
    score = ax.model_score_fn(0.5)

    def one(m, b):
        return ax.greedy_efe(score, cfg, (m, jnp.ones(2)), b, None, 2)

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
        return ax.greedy_efe(ax.model_score_fn(0.5), cfg, (m, w), b, None, 2)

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
        (m32, jnp.ones(2, jnp.float32)),
        m32.initial,
        None,
        2,
    )
    assert r.g.dtype == jnp.float32 and r.components.pv.dtype == jnp.float32


@pytest.mark.parametrize("case", CASES)
def test_enumerated_efe__equals_exhaustive_on_full_enumeration(case):
    kind, f, s, a, k = case
    model, _ = _model(kind, f, s, a, np.float64, seed=5)
    b = jnp.asarray(rand_stochastic(np.random.default_rng(6), (f, s), zeros=True))
    w = jnp.linspace(0.5, 1.5, f)
    fast = jax.jit(lambda m, b, w: ax.enumerated_efe(m, b, k, w, gamma=0.8, lam=0.7))(model, b, w)
    slow = ax.exhaustive_efe(model, b, ax.enumerate_policies(a, k), w, gamma=0.8, lam=0.7)
    for x, y in zip(fast, slow, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


@pytest.mark.parametrize("kind", ["gaussian", "categorical"])
def test_one_step_efe__fused_contraction_equals_dot(kind):
    model, _ = _model(kind, 2, 5, 3, np.float64, seed=8)
    b = jnp.asarray(rand_stochastic(np.random.default_rng(9), (2, 5)))
    w = jnp.array([0.4, 1.3])
    dot_c, dot_q = ax.one_step_efe(model, b, w, 0.5, "dot")
    fus_c, fus_q = jax.jit(lambda m, b, w: ax.one_step_efe(m, b, w, 0.5, "fused"))(model, b, w)
    np.testing.assert_allclose(fus_q, dot_q, rtol=1e-12)
    for x, y in zip(fus_c, dot_c, strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)


def test_contract__matches_einsum_and_rejects_unknown_lowering():
    rng = np.random.default_rng(0)
    for spec, xs, ys in [("fs,fast->aft", (2, 5), (2, 3, 5, 5)), ("adt,t->ad", (3, 2, 5), (5,))]:
        x, y = rng.normal(size=xs), rng.normal(size=ys)
        np.testing.assert_allclose(
            ax.contract(spec, x, y, "fused"), np.einsum(spec, x, y), rtol=1e-12, atol=1e-12
        )
    with pytest.raises(ValueError, match="contraction must be"):
        ax.contract("i,i->", np.ones(2), np.ones(2), "blas")


def test_cycle_check__compares_bit_patterns():
    from aifjax.efe import _bits

    x = (jnp.array([1.0, -0.0]), jnp.array([1 + 2j]), jnp.array([True]), jnp.int32(-3))
    same = (jnp.array([1.0, -0.0]), jnp.array([1 + 2j]), jnp.array([True]), jnp.int32(-3))
    signed_zero = (jnp.array([1.0, 0.0]), *x[1:])
    imag = (x[0], jnp.array([1 + 3j]), *x[2:])
    nan = (jnp.array([jnp.nan, 0.0]), *x[1:])
    assert bool(jnp.all(_bits(x) == _bits(same)))
    assert not bool(jnp.all(_bits(x) == _bits(signed_zero)))
    assert not bool(jnp.all(_bits(x) == _bits(imag)))
    assert bool(jnp.all(_bits(nan) == _bits(nan)))  # a NaN carry repeats like any other
