"""SPEC 8's differences as settings of both AIF controllers, against one numpy oracle.

The oracle transcribes SPEC 6.2 steps 2-5 with every difference switchable (scipy log-pdfs,
Python loops over the rollout); each controller setting must give its G and decision. Each
setting must also change some decisions, and none where its term cannot matter.
"""

import itertools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.special import logsumexp
from scipy.stats import multivariate_normal

from traffic_control.aif import make_aif
from traffic_control.aif_reference import make_aif_reference
from traffic_control.model_file import load_model
from traffic_control.types import Observation

KEY = jax.random.key(0)
H = 6
PUBLISHED = dict(
    weights="crossed", ev="kl_prior", rescale=True, lagged=True, guards=True,
    carried_prior=True, loads="expected",
)  # fmt: skip
PAPER = dict(
    weights="own", ev="info_gain", rescale=False, lagged=False, guards=False,
    carried_prior=False, loads="expected",
)  # fmt: skip
# one change each, from the published code toward the paper and back
TO_PAPER = [("weights", "own"), ("ev", "info_gain"), ("rescale", False), ("lagged", False),
            ("guards", False), ("carried_prior", False), ("loads", "observed")]  # fmt: skip
TO_CODE = [("weights", "crossed"), ("ev", "kl_prior"), ("rescale", True), ("lagged", True),
           ("guards", True), ("loads", "observed"), ("switch_cost", 0.5)]  # fmt: skip


@pytest.fixture(scope="module")
def model():
    return load_model().model


def _np(m):
    means, sig = np.asarray(m.means), np.asarray(m.sigmas)
    red, green = np.asarray(m.t_red), np.asarray(m.t_green)
    trans = np.array([[green[0], red[1]], [red[0], green[1]]])  # [a, d]
    cov, mu = np.asarray(m.pref_cov), np.asarray(m.pref_mean)
    inv = np.linalg.inv(cov)
    l = np.array([
        -0.5 * (3 * np.log(2 * np.pi) + np.log(np.linalg.det(cov)) + np.trace(inv @ sig[j])
                + (mu - means[j]) @ inv @ (mu - means[j]))
        for j in range(6)
    ])  # fmt: skip
    kl = np.zeros((6, 6))
    for i, j in itertools.product(range(6), range(6)):
        ij, d = np.linalg.inv(sig[j]), means[j] - means[i]
        kl[i, j] = 0.5 * (np.trace(ij @ sig[i]) + d @ ij @ d - 3
                          + np.log(np.linalg.det(sig[j]) / np.linalg.det(sig[i])))  # fmt: skip
    return means, sig, trans, l, kl


def _np_decide(m, obs, prior, s, *, reference, last=1, switch_cost=0.0, horizon=H):
    """SPEC 6.2 steps 2-5 with the settings ``s``; ``reference``: l scaled as in step 1."""
    means, sig, trans, l, div = _np(m)
    if reference:
        l = (l - l.max()) / abs((l - l.max()).min())
    o = [[obs[0][d], obs[1][d] / 1000, obs[2][d]] for d in range(2)]
    ll = np.array([[multivariate_normal(means[j], sig[j]).logpdf(o[d]) for j in range(6)]
                   for d in range(2)])  # fmt: skip
    with np.errstate(divide="ignore"):
        lp = ll + np.log(prior + 1e-300) if s["guards"] else ll + np.log(prior)
    post = np.exp(lp - logsumexp(lp, axis=1, keepdims=True))
    clip = lambda x: np.clip(x, 1e-6, 1.0)  # noqa: E731

    def t_of(prev, a):
        t = trans[a].copy()
        if prev != a:
            t[a] = (1 - switch_cost) * trans[a][a] + switch_cost * trans[1 - a][a]
        return t

    def terms(b, q, w, prev):
        g = np.array([[b[d] @ t_of(prev, a)[d] for d in range(2)] for a in range(2)])
        sc = g @ l
        if s["guards"]:
            sh = w / (w.sum() + 1e-300)
        else:
            sh = w / w.sum() if w.sum() > 0 else np.full(2, 0.5)
        pv = np.array([sh[0] * sc[0, 0] + sh[1] * sc[0, 1],
                       (sh[1] * sc[1, 0] + sh[0] * sc[1, 1]) if s["weights"] == "crossed"
                       else (sh[0] * sc[1, 0] + sh[1] * sc[1, 1])])  # fmt: skip
        if s["ev"] == "kl_prior":
            ev = np.array([np.sum(clip(g[a]) * (np.log(clip(g[a])) - np.log(clip(q))))
                           for a in range(2)])  # fmt: skip
        else:
            ev = np.array([sum(-sum(g[a, d, i] * np.log(np.exp(-div[i]) @ g[a, d])
                                    for i in range(6) if g[a, d, i] > 0) for d in range(2))
                           for a in range(2)])  # fmt: skip
        if s["rescale"]:
            eps = 1e-300 if s["guards"] else 0.0
            pv, ev = pv / abs(pv.sum() + eps), ev / abs(ev.sum() + eps)
        return -pv - 0.5 * ev, g

    def rollout(a0):
        b, q, w, prev, choice, total = post, prior if s["carried_prior"] else post, None, last, 0, 0
        w = np.asarray(obs[0], float)
        for t in range(horizon):
            e, g = terms(b, q, w, prev)
            a = a0 if t == 0 else (choice if s["lagged"] else int(e[1] < e[0]))
            choice = int(e[1] < e[0])
            total += 0.99**t * e[a]
            b = q = g[a] / g[a].sum(axis=1, keepdims=True)
            if s["loads"] == "expected":
                w = b @ means[:, 0]
            prev = a
        return total

    g = np.array([rollout(0), rollout(1)])
    return int(g[1] < g[0]), g, post


def _inputs(n, seed):
    rng = np.random.default_rng(seed)
    for _ in range(n):
        obs = (rng.integers(0, 35, 2), rng.uniform(0, 70000, 2), rng.integers(0, 4, 2))
        prior = rng.dirichlet(np.ones(6) * 0.7, 2)
        yield obs, prior


def _ref_step(settings):
    c = make_aif_reference(horizon=H, **settings)
    return jax.jit(lambda m, p, o: c.step(KEY, m, c.init(m)._replace(prior=p), o))


def _aif_step(settings):
    c = make_aif(horizon=H, **settings)

    def one(m, p, o):
        st = c.init(m)._replace(log_prior=jnp.log(p))
        return c.step(KEY, m, st, o)

    return jax.jit(one)


def _obs(obs):
    return Observation(*map(jnp.asarray, obs))


@pytest.mark.parametrize(("field", "value"), [(None, None), *TO_PAPER])
def test_reference_setting__matches_numpy_oracle(model, field, value):
    s = dict(PUBLISHED) if field is None else {**PUBLISHED, field: value}
    step = _ref_step({} if field is None else {field: value})
    for obs, prior in _inputs(3, 1):
        _, action, trace = step(model, jnp.asarray(prior), _obs(obs))
        want, g, post = _np_decide(model, obs, prior, s, reference=True)
        np.testing.assert_allclose(trace.posterior, post, rtol=1e-9, atol=1e-300)
        np.testing.assert_allclose(trace.G, g, rtol=1e-8)
        assert int(action) == want


@pytest.mark.parametrize(("field", "value"), TO_CODE)
def test_aif_setting__matches_numpy_oracle(model, field, value):
    s = {**PAPER, field: value}
    if field == "ev":
        s["carried_prior"] = True
    opts = {k: v for k, v in s.items() if k != "switch_cost"} | {field: value}
    step = _aif_step(opts)
    for obs, prior in _inputs(3, 2):
        _, action, trace = step(model, jnp.asarray(prior), _obs(obs))
        cost = value if field == "switch_cost" else 0.0
        want, g, post = _np_decide(model, obs, prior, s, reference=False, switch_cost=cost)
        np.testing.assert_allclose(trace.posterior, post, rtol=1e-9, atol=1e-300)
        np.testing.assert_allclose(trace.G, g, rtol=1e-8)
        assert int(action) == want


def _decisions(step, model, inputs):
    return np.array([int(step(model, jnp.asarray(p), _obs(o))[1]) for o, p in inputs])


@pytest.mark.parametrize(("field", "value"), [f for f in TO_PAPER if f[0] != "guards"])
def test_reference_setting__changes_some_decisions(model, field, value):
    inputs = list(_inputs(60, 3))
    base = _decisions(_ref_step({}), model, inputs)
    changed = _decisions(_ref_step({field: value}), model, inputs)
    assert np.any(base != changed), f"{field}={value!r} changed no decision"


def test_guards__only_matter_where_the_prior_rules_a_state_out(model):
    # Prior certain of very-low; a count far beyond it: the published 1e-300 guard lets the
    # likelihood revive the jam state, exact filtering cannot (the prior rules it out).
    prior = np.array([[1.0, 0, 0, 0, 0, 0], [0.5, 0.4, 0.08, 0.01, 0.01, 0.0]])
    obs = (np.array([90, 5]), np.array([80000.0, 9000.0]), np.array([0, 0]))
    guarded = _ref_step({})(model, jnp.asarray(prior), _obs(obs))[2]
    exact = _ref_step({"guards": False})(model, jnp.asarray(prior), _obs(obs))[2]
    assert float(guarded.posterior[0, 0]) < 0.5 < float(exact.posterior[0, 0]) == 1.0
    # with every prior entry positive the guard changes nothing but rounding
    p2 = np.full((2, 6), 1 / 6)
    a = _ref_step({})(model, jnp.asarray(p2), _obs(obs))[2]
    b = _ref_step({"guards": False})(model, jnp.asarray(p2), _obs(obs))[2]
    np.testing.assert_allclose(a.posterior, b.posterior, rtol=1e-12)


def test_weights__crossing_is_void_at_equal_loads(model):
    obs = (np.array([7, 7]), np.array([21000.0, 35000.0]), np.array([1, 2]))
    prior = np.asarray(model.initial_belief)
    a = _ref_step({})(model, jnp.asarray(prior), _obs(obs))[2]
    b = _ref_step({"weights": "own", "loads": "observed"})(model, jnp.asarray(prior), _obs(obs))[2]
    c = _ref_step({"loads": "observed"})(model, jnp.asarray(prior), _obs(obs))[2]
    np.testing.assert_array_equal(b.G, c.G)  # shares held at 1/2: crossing has no effect
    assert np.all(np.isfinite(a.G))


def test_carried_prior__void_without_the_kl(model):
    obs = (np.array([3, 12]), np.array([9000.0, 30000.0]), np.array([0, 1]))
    prior = np.asarray(model.initial_belief)
    a = _ref_step({"ev": "info_gain"})(model, jnp.asarray(prior), _obs(obs))[2]
    b = _ref_step({"ev": "info_gain", "carried_prior": False})(model, jnp.asarray(prior), _obs(obs))
    np.testing.assert_array_equal(a.G, b[2].G)


@pytest.mark.parametrize(("field", "value"), [f for f in TO_CODE if f[0] != "guards"])
def test_aif_setting__changes_some_decisions(model, field, value):
    inputs = list(_inputs(60, 4))
    extra = {"carried_prior": True} if field == "ev" else {}
    base = _decisions(_aif_step({}), model, inputs)
    changed = _decisions(_aif_step({field: value, **extra}), model, inputs)
    assert np.any(base != changed), f"{field}={value!r} changed no decision"


def test_settings__bad_values_are_named():
    with pytest.raises(ValueError, match="weights"):
        make_aif_reference(weights="sideways")
    with pytest.raises(ValueError, match="loads"):
        make_aif(loads="guessed")
    with pytest.raises(ValueError, match="switch_cost"):
        make_aif(switch_cost=2.0)
    with pytest.raises(ValueError, match="gamma"):
        make_aif(gamma=0.0)
