"""SPEC 6.3: the paper-faithful AIF controller against a brute-force numpy implementation."""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from aifjax.epistemic import mi_tables
from traffic_control.aif import make_aif
from traffic_control.model import core_model
from traffic_control.model_file import load_model
from traffic_control.types import Observation

KEY = jax.random.key(0)


@pytest.fixture(scope="module")
def model():
    return load_model().model


def _np_model(m):
    means, sig = np.asarray(m.means), np.asarray(m.sigmas)
    red, green = np.asarray(m.t_red), np.asarray(m.t_green)
    trans = np.array([[green[0], red[1]], [red[0], green[1]]])  # [a, d]
    cov = np.asarray(m.pref_cov)
    inv = np.linalg.inv(cov)
    mu = np.asarray(m.pref_mean)
    log_pref = np.array(
        [
            -0.5
            * (
                3 * np.log(2 * np.pi)
                + np.log(np.linalg.det(cov))
                + np.trace(inv @ sig[j])
                + (mu - means[j]) @ inv @ (mu - means[j])
            )
            for j in range(6)
        ]
    )
    kl = np.zeros((6, 6))
    bh = np.zeros((6, 6))
    for i, j in itertools.product(range(6), range(6)):
        ij = np.linalg.inv(sig[j])
        d = means[j] - means[i]
        kl[i, j] = 0.5 * (
            np.trace(ij @ sig[i])
            + d @ ij @ d
            - 3
            + np.log(np.linalg.det(sig[j]) / np.linalg.det(sig[i]))
        )
        sa = 0.5 * (sig[i] + sig[j])
        bh[i, j] = d @ np.linalg.inv(sa) @ d / 8 + 0.5 * np.log(
            np.linalg.det(sa) / np.sqrt(np.linalg.det(sig[i]) * np.linalg.det(sig[j]))
        )
    return means, sig, trans, log_pref, kl, bh


def _mi(q, div):
    total = 0.0
    for i in range(6):
        if q[i] > 0:
            total -= q[i] * np.log(sum(q[j] * np.exp(-div[i, j]) for j in range(6)))
    return total


def _np_terms(nm, b, w, rescale, div):
    _, _, trans, log_pref, _, _ = nm
    share = w / w.sum() if w.sum() > 0 else np.full(2, 0.5)
    pv, ev, qs = np.zeros(2), np.zeros(2), []
    for a in range(2):
        q = np.array([b[d] @ trans[a, d] for d in range(2)])
        qs.append(q)
        pv[a] = sum(share[d] * (q[d] @ log_pref) for d in range(2))
        ev[a] = sum(_mi(q[d], div) for d in range(2))
    if rescale:
        pv, ev = pv / abs(pv.sum()), ev / abs(ev.sum())
    return pv, ev, qs


def _np_policy(nm, post, w, prefix, horizon, rescale, div, gamma=0.99, lam=0.5):
    means = nm[0]
    b, greedy, pv_sum, ev_sum = post, 0, 0.0, 0.0
    for t in range(horizon):
        pv, ev, qs = _np_terms(nm, b, w, rescale, div)
        a = prefix[t] if t < len(prefix) else greedy
        g = -(pv + lam * ev)
        greedy = 0 if g[0] <= g[1] else 1
        pv_sum += gamma**t * pv[a]
        ev_sum += gamma**t * ev[a]
        b = qs[a]
        w = np.array([b[0] @ means[:, 0], b[1] @ means[:, 0]])
    return pv_sum, ev_sum


def _np_decide(nm, log_prior, obs, horizon, depth, rescale, div):
    means, sig, trans = nm[0], nm[1], nm[2]
    o = [[obs[0][d], obs[1][d] / 1000, obs[2][d]] for d in range(2)]
    ll = np.array(
        [[multivariate_normal(means[j], sig[j]).logpdf(o[d]) for j in range(6)] for d in range(2)]
    )
    lp = log_prior + ll
    lp -= logsumexp(lp, axis=1, keepdims=True)
    post = np.exp(lp)
    w = np.asarray(obs[0], float)
    g = np.full(2, np.inf)
    for prefix in itertools.product([0, 1], repeat=depth):
        pv, ev = _np_policy(nm, post, w, prefix, horizon, rescale, div)
        g[prefix[0]] = min(g[prefix[0]], -(pv + 0.5 * ev))
    action = 0 if g[0] <= g[1] else 1
    with np.errstate(divide="ignore"):
        nxt = np.log(np.array([post[d] @ trans[action, d] for d in range(2)]))
    return action, g, post, nxt


@pytest.mark.parametrize(
    ("depth", "rescale", "estimator"),
    [(1, False, "kl"), (2, False, "bhattacharyya"), (1, True, "kl"), (3, True, "kl")],
)
def test_step__matches_numpy_brute_force(model, depth, rescale, estimator):
    horizon = 8
    nm = _np_model(model)
    div = nm[4] if estimator == "kl" else nm[5]
    controller = make_aif(horizon=horizon, depth=depth, rescale=rescale, mi_estimator=estimator,
        lagged=True,  # the numpy oracle's continuation
    )  # fmt: skip
    step = jax.jit(controller.step)
    state = controller.init(model)
    with np.errstate(divide="ignore"):
        log_prior = np.log(np.asarray(model.initial_belief))
    rng = np.random.default_rng(depth + 10 * rescale)
    for _ in range(4):
        obs = (rng.integers(0, 35, 2), rng.uniform(0, 70000, 2), rng.integers(0, 4, 2))
        state, action, trace = step(KEY, model, state, Observation(*map(jnp.asarray, obs)))
        ref_action, g, post, log_prior = _np_decide(
            nm, log_prior, obs, horizon, depth, rescale, div
        )
        assert int(action) == ref_action
        np.testing.assert_allclose(trace.G, g, rtol=1e-9)
        np.testing.assert_allclose(trace.posterior, post, rtol=1e-9, atol=1e-300)
        np.testing.assert_allclose(
            np.exp(state.log_prior), np.exp(log_prior), rtol=1e-9, atol=1e-300
        )
        np.testing.assert_allclose(trace.G, -(trace.pv + trace.lam * trace.ev), rtol=1e-12)


_SHALLOW = make_aif(horizon=6, depth=1)
_DEEP = make_aif(horizon=6, depth=3)
_SHALLOW_STEP = jax.jit(_SHALLOW.step)
_DEEP_STEP = jax.jit(_DEEP.step)


@settings(max_examples=8, deadline=None)
@given(st.integers(0, 40), st.integers(0, 40), st.integers(0, 3), st.integers(0, 3))
def test_step__deeper_search_never_worse(nns, new, bns, bew):
    """Depth-3 enumeration contains the greedy policy, so its G per first action is no larger."""
    m = load_model().model
    obs = Observation(
        jnp.asarray([nns, new]), jnp.asarray([20000.0, 30000.0]), jnp.asarray([bns, bew])
    )
    g1 = _SHALLOW_STEP(KEY, m, _SHALLOW.init(m), obs)[2].G
    g3 = _DEEP_STEP(KEY, m, _DEEP.init(m), obs)[2].G
    assert (np.asarray(g3) <= np.asarray(g1) + 1e-12).all()


def test_information_gain__bounds_bracket_monte_carlo(model):
    """The pairwise-distance estimates bound a Monte Carlo estimate of I(S; O)."""
    rng = np.random.default_rng(3)
    means, sig = np.asarray(model.means), np.asarray(model.sigmas)
    obs = core_model(model).obs
    upper_k = np.asarray(mi_tables(obs, "kl").kernel[0])
    lower_k = np.asarray(mi_tables(obs, "bhattacharyya").kernel[0])
    dists = [multivariate_normal(means[j], sig[j]) for j in range(6)]
    for _ in range(3):
        q = rng.dirichlet(np.ones(6))
        n = 20_000
        s = rng.choice(6, n, p=q)
        o = np.concatenate(
            [dists[j].rvs(np.sum(s == j), random_state=rng).reshape(-1, 3) for j in range(6)]
        )
        s = np.sort(s)
        ll = np.stack([d.logpdf(o) for d in dists], axis=1)  # (n, S)
        terms = ll[np.arange(n), s] - logsumexp(ll + np.log(q), axis=1)
        mc, se = terms.mean(), terms.std() / np.sqrt(n)
        upper = -q @ np.log(upper_k @ q)
        lower = -q @ np.log(lower_k @ q)
        assert lower - 4 * se <= mc <= upper + 4 * se


def test_step__vmap_equals_loop(model):
    # (jit equals no-jit: for aif_reference, and for the core pieces aif is built from; eager
    # aif is slow, op by op)
    controller = make_aif(horizon=4, depth=2)
    rng = np.random.default_rng(5)
    obs = Observation(
        jnp.asarray(rng.integers(0, 30, (3, 2))),
        jnp.asarray(rng.uniform(0, 50000, (3, 2))),
        jnp.asarray(rng.integers(0, 3, (3, 2))),
    )
    states = jax.vmap(lambda _: controller.init(model))(jnp.arange(3))
    keys = jax.random.split(KEY, 3)
    batched = jax.jit(jax.vmap(controller.step, in_axes=(0, None, 0, 0)))(keys, model, states, obs)
    jitted = jax.jit(controller.step)
    for i in range(3):
        obs_i = jax.tree.map(lambda x, i=i: x[i], obs)
        single = jitted(keys[i], model, controller.init(model), obs_i)
        assert int(single[1]) == int(batched[1][i])
        np.testing.assert_allclose(single[2].G, batched[2].G[i], rtol=1e-12)


def test_step__zero_load_uses_equal_shares(model):
    controller = make_aif(horizon=4)
    obs = Observation(jnp.asarray([0, 0]), jnp.asarray([0.0, 0.0]), jnp.asarray([0, 0]))
    _, action, trace = controller.step(KEY, model, controller.init(model), obs)
    assert np.isfinite(np.asarray(trace.G)).all() and int(action) in (0, 1)


def test_make_aif__bad_option_is_named():
    with pytest.raises(ValueError, match="mi_estimator"):
        make_aif(mi_estimator="guess")
    with pytest.raises(ValueError, match="depth"):
        make_aif(horizon=3, depth=5)


def test_step__runs_in_float32_close_to_float64(model):
    """The paper mode has no 1e-300 guards: it runs in float32 and agrees with float64."""
    controller = make_aif(horizon=20)
    model32 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), model)
    obs = Observation(jnp.asarray([12, 7]), jnp.asarray([30000.0, 15000.0]), jnp.asarray([1, 0]))
    s32, a32, t32 = jax.jit(controller.step)(KEY, model32, controller.init(model32), obs)
    _, a64, t64 = jax.jit(controller.step)(KEY, model, controller.init(model), obs)
    assert t32.G.dtype == jnp.float32 and s32.log_prior.dtype == jnp.float32
    np.testing.assert_allclose(t32.G, t64.G, rtol=1e-4)
    assert int(a32) == int(a64)


def test_step__every_step_option_gives_the_same_decisions(model):
    # cycle=False scores all H steps of every rollout: the same decisions, G to rounding
    cycled, every = (
        make_aif(horizon=300),
        make_aif(horizon=300, cycle=False),
    )
    rng = np.random.default_rng(8)
    for _ in range(3):
        obs = Observation(
            jnp.asarray(rng.integers(0, 30, 2)),
            jnp.asarray(rng.uniform(0, 50000, 2)),
            jnp.asarray(rng.integers(0, 3, 2)),
        )
        _, a0, t0 = jax.jit(cycled.step)(KEY, model, cycled.init(model), obs)
        _, a1, t1 = jax.jit(every.step)(KEY, model, every.init(model), obs)
        assert int(a0) == int(a1)
        np.testing.assert_allclose(t0.G, t1.G, rtol=1e-12)
    with pytest.raises(ValueError, match="cycle"):
        make_aif(cycle=1)
