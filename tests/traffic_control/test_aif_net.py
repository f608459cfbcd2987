"""The network AIF: its fit recovers known Gaussians and kernels, padded or unobserved phases are
never chosen, online learning moves the counts toward the observed transitions (and not at lr 0),
and its settings file's errors name the file and field."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from aifjax.epistemic import mi_tables
from sumo_bridge.signals import LightPlan
from traffic_control.aif_net import (
    AifNetState,
    light_params,
    make_aif_net,
    phase_features,
    score_fn,
    score_fn_gathered,
)
from traffic_control.aif_net_config import AifNetConfigError, AifNetSettings, load_settings
from traffic_control.aif_net_fit import ENTER, GREEN, LEAVE, RED, fit_network_model
from traffic_control.aif_net_fit import transition_condition as cond_of
from traffic_control.network import LaneObs, plan_arrays

K = 3
EDGES = (0.0, 4.0, 8.0, 1e9)
TRUE_X = np.array([1.0, 5.0, 9.0])  # the second feature's mean per level


def _kernels(rng):
    t = rng.dirichlet(np.ones(K) * 2.0, size=(4, K))  # (C, K, K)
    return t


def _synthetic(rng, runs=4, steps=3000):
    """One light, two phases; levels follow known kernels per condition under a random policy."""
    true = _kernels(rng)
    yellow = np.array([[[False, True], [True, False]]])
    feats, counts, phases = [], [], []
    for _ in range(runs):
        ph = rng.integers(0, 2, steps)
        lv = np.zeros((steps, 2), int)
        for t in range(steps - 1):
            for p in range(2):
                c = cond_of(np, ph[t], ph[t + 1], p, yellow[0, ph[t], ph[t + 1]])
                lv[t + 1, p] = rng.choice(K, p=true[c, lv[t, p]])
        cnt = np.asarray(EDGES)[lv] + rng.integers(0, 4, lv.shape)
        x = TRUE_X[lv] + rng.normal(0, 0.5, lv.shape)
        feats.append(np.stack([cnt, x], -1)[:, None].astype(float))  # (T, 1, 2, 2)
        counts.append(cnt[:, None].astype(float))
        phases.append(ph[:, None])
    return true, yellow, feats, counts, phases


def test_transition_condition__green_entering_leaving_red_and_direct_switches():
    got = [int(cond_of(np, c, a, 0, y)) for c, a, y in
           [(0, 0, False), (1, 0, True), (0, 1, True), (1, 2, True), (1, 0, False),
            (0, 1, False), (-1, 0, False)]]  # fmt: skip
    assert got == [GREEN, ENTER, LEAVE, RED, GREEN, RED, ENTER]


def test_fit__recovers_the_gaussians_and_kernels_of_labelled_ticks():
    rng = np.random.default_rng(0)
    true, yellow, feats, counts, phases = _synthetic(rng)
    fit = AifNetSettings().fit
    fit = type(fit)(levels=K, bins=EDGES, prior=1e-3, pooled_prior=0.0, ridge=0.0)
    out = fit_network_model(feats, counts, phases, np.ones((1, 2), bool), yellow, fit)
    np.testing.assert_allclose(out["means"][:, 1], TRUE_X, atol=0.05)
    np.testing.assert_allclose(out["means"][:, 0], np.asarray(EDGES[:-1]) + 1.5, atol=0.1)
    np.testing.assert_allclose(out["covs"][:, 1, 1], 0.25, rtol=0.1)
    np.testing.assert_allclose(out["transitions"][0, 0], true, atol=0.05)
    np.testing.assert_allclose(out["transitions"][0, 1], true, atol=0.05)
    # the counts are the level changes: every pair of consecutive ticks, per phase
    assert out["counts"].sum() == pytest.approx(2 * sum(len(p) - 1 for p in phases))


def test_fit__quantile_bins_are_increasing_and_sparse_levels_borrow_a_neighbour():
    rng = np.random.default_rng(1)
    _, yellow, feats, counts, phases = _synthetic(rng, runs=1, steps=400)
    fit = AifNetSettings().fit
    fit = type(fit)(levels=6, min_samples=30)
    out = fit_network_model(feats, counts, phases, np.ones((1, 2), bool), yellow, fit)
    assert np.all(np.diff(out["edges"]) > 0) and out["means"].shape == (6, 2)
    assert np.all(np.isfinite(out["covs"])) and np.all(np.linalg.eigvalsh(out["covs"]) > 0)
    np.testing.assert_allclose(out["transitions"].sum(-1), 1.0)


def _light(tls, greens, inbound):
    inbound = np.asarray(inbound)
    p = len(greens)
    yellows = tuple(tuple(-1 if i == j else 9 for j in range(p)) for i in range(p))
    return LightPlan(tls, greens, yellows, (), tuple("abcd")[: inbound.shape[1]], inbound, (),
                     (), np.zeros((p, 0), int), np.ones(p, bool))  # fmt: skip


def _params(settings, rng):
    # light 0: 3 phases; light 1: 2 real phases (one padded) of which phase 1 serves no lane
    plans = (
        _light("x", ("Gr", "rG", "GG"), [[1, 0, 0], [0, 1, 0], [0, 0, 1]]),
        _light("y", ("Gr", "rG"), [[1, 1, 0], [0, 0, 0]]),
    )
    arrays = plan_arrays(plans)
    k, o = settings.fit.levels, len(settings.fit.features)
    trans = rng.dirichlet(np.ones(k), size=(2, 3, 4, k))
    means = np.stack([np.arange(k) * 4.0] * o, -1)
    fitted = {
        "transitions": trans, "means": means, "covs": np.broadcast_to(np.eye(o), (k, o, o)),
        "initial": np.full(k, 1 / k), "state_load": np.arange(k) * 4.0,
        "yellow": np.ones((2, 3, 3), bool),
    }  # fmt: skip
    return plans, light_params(arrays, fitted, settings)


def _obs(rng, lights, n, phase):
    q = rng.integers(0, 12, (lights, n))
    return LaneObs(phase=jnp.asarray(phase, jnp.int32), count=q, queue=q, approach=q * 0,
                   wait=q * 3.0, speed=q * 0.0, bus=q * 0, out_queue=q[:, :1] * 0)  # fmt: skip


@pytest.mark.parametrize("online", [False, True])
def test_step__padded_and_unobserved_phases_are_never_chosen(online):
    rng = np.random.default_rng(2)
    settings = load_settings().replace(model={"horizon": 4, "depth": 2})
    _, params = _params(settings, rng)
    ctrl = make_aif_net(online=online, settings=settings)
    state = jax.vmap(ctrl.init)(params)
    step = jax.jit(jax.vmap(ctrl.step))
    keys = jax.random.split(jax.random.key(0), 2)
    seen = set()
    for t in range(25):
        obs = _obs(rng, 2, 3, [t % 3, 0])
        state, action, trace = step(keys, params, state, obs)
        a0, a1 = (int(x) for x in action)
        assert a0 in (0, 1, 2) and a1 == 0  # light 1: phase 1 serves nothing, phase 2 is padding
        assert np.isinf(trace.G[1, 1:]).all() and np.isfinite(trace.G[0]).all()
        seen.add(a0)
    assert len(seen) > 1
    np.testing.assert_allclose(trace.posterior.sum(-1), 1.0)


def test_phase_features__sums_each_phases_served_lanes():
    served = jnp.asarray([[1.0, 1.0, 0.0], [0.0, 0.0, 1.0]])
    obs = LaneObs(phase=0, count=jnp.array([1, 2, 3]), queue=jnp.array([0, 2, 1]),
                  approach=jnp.array([1, 0, 2]), wait=jnp.array([0.0, 9.0, 4.0]),
                  speed=jnp.zeros(3), bus=jnp.zeros(3), out_queue=jnp.zeros(1))  # fmt: skip
    got = phase_features(served, obs, ("count", "queue", "wait"))
    np.testing.assert_allclose(got, [[3, 2, 9], [3, 1, 4]])


def _one_online_step(settings, rng):
    _, params = _params(settings, rng)
    p0 = jax.tree.map(lambda x: jnp.asarray(x)[0], params)  # light 0
    ctrl = make_aif_net(online=True, settings=settings)
    state = ctrl.init(p0)
    # the last decision kept phase 0 green (condition GREEN) from level 2; now its lane reads 0
    prev = jnp.zeros_like(state.prev).at[:, 2].set(1.0)
    state = AifNetState(state.log_prior, prev, jnp.array([GREEN, RED, RED], jnp.int32),
                        state.counts)  # fmt: skip
    z = jnp.zeros(3, int)
    obs = LaneObs(phase=jnp.int32(0), count=jnp.array([0, 8, 8]), queue=jnp.array([0, 8, 8]),
                  approach=z, wait=jnp.array([0.0, 8.0, 8.0]), speed=z * 0.0, bus=z,
                  out_queue=z[:1])  # fmt: skip
    new, _, trace = ctrl.step(jax.random.key(0), p0, state, obs)
    return state, new, trace


def test_online__counts_move_toward_the_observed_transition():
    rng = np.random.default_rng(3)
    settings = load_settings().replace(online={"lr": 1.0, "forget": 1.0}, fit={"levels": K})
    before, after, trace = _one_online_step(settings, rng)
    diff = np.asarray(after.counts - before.counts)
    q = np.asarray(trace.posterior)
    # phase 0 under GREEN, from level 2: + the posterior (level 0 mostly); nothing else moves
    np.testing.assert_allclose(diff[0, GREEN, 2], q[0], atol=1e-12)
    assert q[0, 0] > 0.9
    np.testing.assert_allclose(diff[1, RED, 2], q[1], atol=1e-12)
    mask = np.ones_like(diff, bool)
    mask[0, GREEN, 2] = mask[1, RED, 2] = mask[2, RED, 2] = False
    assert np.all(diff[mask] == 0)


def test_online__lr_zero_and_no_forgetting_leave_the_counts():
    rng = np.random.default_rng(3)
    settings = load_settings().replace(online={"lr": 0.0, "forget": 1.0}, fit={"levels": K})
    before, after, _ = _one_online_step(settings, rng)
    np.testing.assert_array_equal(np.asarray(after.counts), np.asarray(before.counts))


def test_settings__errors_name_the_file_and_field(tmp_path):
    bad = tmp_path / "m.toml"
    bad.write_text("[model]\nhorizon = 0\n")
    with pytest.raises(AifNetConfigError, match=r"m\.toml: model\.horizon"):
        load_settings(bad)
    bad.write_text("[fit]\nlevels = 3\nbins = [0, 1, 2]\n")
    with pytest.raises(AifNetConfigError, match=r"fit\.bins"):
        load_settings(bad)
    bad.write_text("[online]\nspeed = 1\n")
    with pytest.raises(AifNetConfigError, match="speed"):
        load_settings(bad)
    assert load_settings().fit.levels == 6


def test_score_fn__condition_basis_equals_gathering_every_actions_kernels():
    rng = np.random.default_rng(4)
    settings = load_settings()
    _, params = _params(settings, rng)
    p0 = jax.tree.map(lambda x: jnp.asarray(x)[0], params)
    tables = mi_tables(p0.model.obs, settings.model.mi_estimator)
    sp = (p0.model, p0.transitions, p0.yellow, p0.choice, p0.state_load, tables)
    belief = jnp.asarray(rng.dirichlet(np.ones(6), size=3))
    for current in (0.0, 2.0, -1.0):
        aux = (jnp.asarray(current), jnp.asarray([3.0, 0.0, 5.0]))
        for weights in ("load", "equal"):
            a = score_fn(0.5, weights)(sp, belief, aux)
            b = score_fn_gathered(0.5, weights)(sp, belief, aux)
            for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True):
                np.testing.assert_allclose(x, y, rtol=1e-12, atol=1e-12)
