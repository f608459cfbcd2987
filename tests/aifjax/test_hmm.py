"""aifjax.hmm: parallel-in-time exact HMM inference against numpy forward-backward, brute-force
path enumeration, the sequential smoother and pymdp 1.0's exact HMM functions."""

import itertools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st_
from pymdp import algos as palgos
from pymdp import inference as pinf
from scipy.special import logsumexp as np_lse

import aifjax as ax
from aifjax import hmm, mdp
from aifjax.smoothing import smooth
from tests.aifjax.randmodels import rand_stochastic

PYMDP = jax.numpy_rank_promotion("allow")  # pymdp broadcasts implicitly
SMOOTH = jax.jit(hmm.hmm_smooth)  # compiled once per shape: the eager scan is slow


def _numpy_forward_backward(pi, trans, ll):
    """Plain sequential scaled forward-backward: (log evidence, filtered, smoothed, pairs)."""
    t_len, s = ll.shape
    trans = np.broadcast_to(trans, (t_len - 1, s, s)) if trans.ndim == 2 else trans
    lik = np.exp(ll)
    alpha = np.zeros((t_len, s))
    log_ev = 0.0
    a = pi * lik[0]
    for t in range(t_len):
        if t > 0:
            a = (alpha[t - 1] @ trans[t - 1]) * lik[t]
        c = a.sum()
        log_ev += np.log(c)
        alpha[t] = a / c
    beta = np.ones((t_len, s))
    for t in range(t_len - 2, -1, -1):
        b = trans[t] @ (lik[t + 1] * beta[t + 1])
        beta[t] = b / b.sum()
    gamma = alpha * beta
    gamma /= gamma.sum(-1, keepdims=True)
    pairs = (
        np.stack(
            [
                (x := alpha[t][:, None] * trans[t] * (lik[t + 1] * beta[t + 1])[None]) / x.sum()
                for t in range(t_len - 1)
            ]
        )
        if t_len > 1
        else np.zeros((0, s, s))
    )
    return log_ev, alpha, gamma, pairs


def _model(built):
    """make_discrete_model's model with its structure (attached where it returned a pair)."""
    if isinstance(built, tuple) and len(built) == 2 and isinstance(built[0], mdp.Structure):
        st, model = built
        return _WithStructure(*model, structure=st)
    return built


class _WithStructure(NamedTuple):
    likelihoods: tuple
    transitions: tuple
    log_c: tuple
    initial: tuple
    structure: mdp.Structure


def _random_hmm(seed, s=4, t_len=7, o=3, zeros=True, varying=False):
    rng = np.random.default_rng(seed)
    pi = rand_stochastic(rng, (s,))
    shape = (t_len - 1, s, s) if varying else (s, s)
    trans = rand_stochastic(rng, shape, zeros=zeros)
    a = np.swapaxes(rand_stochastic(rng, (s, o)), 0, 1)  # (O, S) column-stochastic
    obs = rng.integers(0, o, size=t_len)
    return pi, trans, a, obs


@pytest.mark.parametrize(("s", "t_len", "varying"), [(4, 7, False), (3, 9, True), (1, 5, False)])
def test_hmm_smooth__matches_numpy_forward_backward(s, t_len, varying):
    pi, trans, a, obs = _random_hmm(s * 10 + t_len, s, t_len, varying=varying)
    ll = np.log(a[obs])
    got = SMOOTH(jnp.asarray(pi), jnp.asarray(trans), jnp.asarray(ll))
    log_ev, alpha, gamma, pairs = _numpy_forward_backward(pi, trans, ll)
    np.testing.assert_allclose(got.log_evidence, log_ev, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(got.filtered, alpha, atol=1e-12)
    np.testing.assert_allclose(got.smoothed, gamma, atol=1e-12)
    np.testing.assert_allclose(got.pairs, pairs, atol=1e-12)
    assert got.filtered.shape == got.smoothed.shape == got.predicted.shape == (t_len, s)
    assert got.pairs.shape == (t_len - 1, s, s) and got.log_evidence.shape == ()
    filt = hmm.hmm_filter(jnp.asarray(pi), jnp.asarray(trans), jnp.asarray(ll))
    np.testing.assert_allclose(filt.filtered, alpha, atol=1e-12)
    np.testing.assert_allclose(filt.log_evidence, log_ev, rtol=1e-12)


def test_hmm_smooth__matches_brute_force_path_enumeration():
    pi, trans, a, obs = _random_hmm(3, s=3, t_len=5, zeros=True, varying=True)
    paths = np.asarray(list(itertools.product(range(3), repeat=5)))
    logp = np.log(pi[paths[:, 0]]) + np.log(a[obs[0], paths[:, 0]])
    for t in range(1, 5):
        with np.errstate(divide="ignore"):
            logp = logp + np.log(trans[t - 1, paths[:, t - 1], paths[:, t]])
        logp = logp + np.log(a[obs[t], paths[:, t]])
    w = np.exp(logp - np_lse(logp))
    got = SMOOTH(jnp.asarray(pi), jnp.asarray(trans), jnp.asarray(np.log(a[obs])))
    np.testing.assert_allclose(got.log_evidence, np_lse(logp), rtol=1e-12)
    for t in range(5):
        want = np.bincount(paths[:, t], weights=w, minlength=3)
        np.testing.assert_allclose(got.smoothed[t], want, atol=1e-12)
    want_pair = np.zeros((3, 3))
    np.add.at(want_pair, (paths[:, 1], paths[:, 2]), w)
    np.testing.assert_allclose(got.pairs[1], want_pair, atol=1e-12)


@settings(max_examples=15, deadline=None)
@given(seed=st_.integers(0, 10_000), t_len=st_.sampled_from([1, 2, 7]))
def test_hmm_smooth__evidence_consistent_and_pairs_marginalise(seed, t_len):
    pi, trans, a, obs = _random_hmm(seed, s=3, t_len=t_len)
    got = SMOOTH(jnp.asarray(pi), jnp.asarray(trans), jnp.asarray(np.log(a[obs])))
    np.testing.assert_allclose(got.smoothed.sum(-1), 1.0, atol=1e-12)
    if t_len > 1:
        np.testing.assert_allclose(got.pairs.sum(-1), got.smoothed[:-1], atol=1e-10)
        np.testing.assert_allclose(got.pairs.sum(-2), got.smoothed[1:], atol=1e-10)
    np.testing.assert_allclose(got.smoothed[-1], got.filtered[-1], atol=1e-12)


def test_hmm_smooth__stable_for_far_outliers_in_log_space():
    # an outlier 80 sigma from the nearest mean: its likelihoods underflow in probability space
    means = np.array([[0.0], [1.0], [2.0]])
    obs_model = ax.gaussian_obs(means, np.tile(np.eye(1) * 1e-2, (3, 1, 1)))
    rng = np.random.default_rng(0)
    o = np.concatenate([rng.normal(size=(5, 1)) * 0.1, [[8.0]], rng.normal(size=(3, 1))])
    ll = hmm.gaussian_log_lik(obs_model, o)
    assert float(jnp.max(ll[5])) < -745.0  # exp underflows to 0 in float64
    trans = np.array([[0.8, 0.2, 0.0], [0.1, 0.8, 0.1], [0.0, 0.2, 0.8]])
    got = SMOOTH(jnp.full(3, 1 / 3), jnp.asarray(trans), ll)
    assert np.all(np.isfinite(got.smoothed)) and np.isfinite(got.log_evidence)
    np.testing.assert_allclose(got.smoothed.sum(-1), 1.0, atol=1e-12)


def test_hmm__matches_pymdp_exact_hmm_scan_and_smoothing_exact():
    pi, trans, a, obs = _random_hmm(11, s=5, t_len=8, zeros=False)
    ll = np.log(a[obs])
    got = SMOOTH(jnp.asarray(pi), jnp.asarray(trans), jnp.asarray(ll))
    with PYMDP:
        mll, filt, pred, sm, pairs, _ = jax.jit(palgos.hmm_smoother_scan_rowstoch)(
            jnp.asarray(pi), jnp.asarray(trans), jnp.asarray(ll)
        )
        (sm_exact,), (joint,) = jax.jit(pinf.smoothing_exact)(
            [filt], [jnp.asarray(trans.T)[:, :, None]], jnp.zeros((7, 1), jnp.int32)
        )
    for ours, theirs in (
        (got.log_evidence, mll),
        (got.filtered, filt),
        (got.predicted, pred),
        (got.smoothed, sm),
        (got.pairs, pairs),
        (got.smoothed, sm_exact),
        (got.pairs, np.swapaxes(joint, 1, 2)),
    ):
        np.testing.assert_allclose(ours, theirs, atol=1e-10)


def test_smooth_model__matches_sequential_smoother_gaussian_and_categorical():
    rng = np.random.default_rng(5)
    means = rng.normal(scale=2.0, size=(2, 3, 2))
    obs = [ax.gaussian_obs(means[f], np.tile(np.eye(2), (3, 1, 1))) for f in range(2)]
    trans = rand_stochastic(rng, (2, 2, 3, 3), zeros=True)
    model = ax.make_model(obs, trans, np.zeros((2, 3)), np.full((2, 3), 1 / 3))
    o = jnp.asarray(rng.normal(size=(6, 2, 2)) * 2.0)
    acts = jnp.asarray(rng.integers(0, 2, size=5))
    got = jax.jit(hmm.smooth_model)(model, model.initial, o, acts)
    want = jax.jit(smooth)(model, model.initial, o, acts)
    np.testing.assert_allclose(got.filtered, want.filtered, atol=1e-12)
    np.testing.assert_allclose(got.smoothed, want.marginals, atol=1e-12)
    np.testing.assert_allclose(got.pairs, want.pairs, atol=1e-12)
    assert got.log_evidence.shape == (2,)

    cats = [ax.categorical_obs(np.swapaxes(rand_stochastic(rng, (3, 4)), 0, 1)) for _ in range(2)]
    cmodel = ax.make_model(cats, trans, np.zeros((2, 3)), np.full((2, 3), 1 / 3))
    co = jnp.asarray(rng.integers(0, 4, size=(6, 2)))
    got = jax.jit(hmm.smooth_model)(cmodel, cmodel.initial, co, acts)
    want = jax.jit(smooth)(cmodel, cmodel.initial, co, acts)
    np.testing.assert_allclose(got.smoothed, want.marginals, atol=1e-12)


def test_smooth_discrete__joint_of_dependent_factors_matches_brute_force():
    rng = np.random.default_rng(2)
    # two factors, one modality seeing both, the second factor's transition depending on both
    a0 = np.moveaxis(rand_stochastic(rng, (2, 3, 4)), -1, 0)  # (O=4, S0=2, S1=3)
    b0 = rand_stochastic(rng, (2, 2, 2), zeros=True)  # (U0, S0, S0')
    b1 = rand_stochastic(rng, (2, 2, 3, 3))  # (U1, S0, S1, S1')
    model = _model(
        mdp.make_discrete_model(
            [a0], [b0, b1], a_deps=[(0, 1)], b_deps=[(0,), (0, 1)], b_controls=[(0,), (1,)]
        )
    )
    t_len = 4
    obs = rng.integers(0, 4, size=(t_len, 1))
    acts = rng.integers(0, 2, size=(t_len - 1, 2))
    got = jax.jit(lambda o, a: hmm.smooth_discrete(model, o, a))(
        jnp.asarray(obs), jnp.asarray(acts)
    )
    states = list(itertools.product(range(2), range(3)))
    logw, paths = [], []
    for path in itertools.product(range(6), repeat=t_len):
        s = [states[i] for i in path]
        lp = np.log(1 / 6) + np.log(a0[obs[0, 0], s[0][0], s[0][1]])
        for t in range(1, t_len):
            u = acts[t - 1]
            p = b0[u[0], s[t - 1][0], s[t][0]] * b1[u[1], s[t - 1][0], s[t - 1][1], s[t][1]]
            lp += np.log(p) if p > 0 else -np.inf
            lp += np.log(a0[obs[t, 0], s[t][0], s[t][1]])
        logw.append(lp)
        paths.append(path)
    logw, paths = np.asarray(logw), np.asarray(paths)
    w = np.exp(logw - np_lse(logw))
    np.testing.assert_allclose(got.joint.log_evidence, np_lse(logw), rtol=1e-10)
    for t in range(t_len):
        joint = np.bincount(paths[:, t], weights=w, minlength=6)
        np.testing.assert_allclose(got.joint.smoothed[t], joint, atol=1e-10)
        np.testing.assert_allclose(got.marginals[0][t], joint.reshape(2, 3).sum(1), atol=1e-10)
        np.testing.assert_allclose(got.marginals[1][t], joint.reshape(2, 3).sum(0), atol=1e-10)


def test_smooth_discrete__refuses_a_joint_too_large():
    b = np.tile(np.eye(8), (1, 1, 1))
    model = _model(mdp.make_discrete_model([np.eye(8)] * 5, [b] * 5))
    with pytest.raises(ValueError, match="max_states"):
        hmm.smooth_discrete(model, jnp.zeros((2, 5), jnp.int32), jnp.zeros((1, 5), jnp.int32))
    with pytest.raises(ValueError, match="structure"):
        hmm.smooth_discrete(model[:4], jnp.zeros((2, 5), jnp.int32), jnp.zeros((1, 5), jnp.int32))


def test_hmm__bad_shapes_named():
    with pytest.raises(ValueError, match="transitions"):
        hmm.hmm_smooth(jnp.ones(3) / 3, jnp.eye(2), jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="initial"):
        hmm.hmm_filter(jnp.ones(2) / 2, jnp.eye(3), jnp.zeros((4, 3)))
    with pytest.raises(ValueError, match="log_lik"):
        hmm.hmm_filter(jnp.ones(3) / 3, jnp.eye(3), jnp.zeros((3,)))


def test_hmm_smooth__jit_equals_eager_and_vmaps():
    pi, trans, a, _ = _random_hmm(4, s=3, t_len=3)
    rng = np.random.default_rng(0)
    lls = jnp.asarray(np.log(a[rng.integers(0, 3, size=(5, 3))]))  # (B, T, S)
    batched = jax.vmap(hmm.hmm_smooth, in_axes=(None, None, 0))(
        jnp.asarray(pi), jnp.asarray(trans), lls
    )
    jitted = jax.jit(hmm.hmm_smooth)(jnp.asarray(pi), jnp.asarray(trans), lls[2])
    eager = hmm.hmm_smooth(jnp.asarray(pi), jnp.asarray(trans), lls[2])
    np.testing.assert_allclose(batched.smoothed[2], eager.smoothed, atol=1e-13)
    np.testing.assert_allclose(jitted.smoothed, eager.smoothed, atol=1e-13)
