"""SPEC 6.2: the reference-compatible AIF controller.

The oracle: replaying every seed of the published S1 and S2 traces reproduces every logged phase.
A numpy transcription of SPEC 6.2 (scipy log-pdf, Python loops) checks the trace values.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.stats import multivariate_normal

import aifjax as ax
from closedloop.traces import read_traces, stack_runs
from traffic_control import aif_reference as R
from traffic_control.aif_scoring import lagged_choice
from traffic_control.model import transitions
from traffic_control.model_file import load_model
from traffic_control.replay import replay
from traffic_control.types import Observation


@pytest.fixture(scope="module")
def spec():
    return load_model()


def _numpy_decide(m, obs, prior, horizon):
    """SPEC 6.2 steps 1-6 in plain numpy; returns (decision, G, posterior, new prior)."""
    means, sigmas = np.asarray(m.means), np.asarray(m.sigmas)
    red, green = np.asarray(m.t_red), np.asarray(m.t_green)
    cov = sigmas[0]
    inv = np.linalg.inv(cov)
    l = np.array(
        [
            -0.5
            * (
                3 * np.log(2 * np.pi)
                + np.log(np.linalg.det(cov))
                + np.trace(inv @ sigmas[j])
                + (np.array([5.0, 14, 0]) - means[j]) @ inv @ (np.array([5.0, 14, 0]) - means[j])
            )
            for j in range(6)
        ]
    )
    l -= l.max()
    l /= abs(l.min())
    o = [[obs[0][d], obs[1][d] / 1000, obs[2][d]] for d in range(2)]
    post = np.array(
        [
            [
                multivariate_normal(means[j], sigmas[j]).logpdf(o[d]) + np.log(prior[d, j] + 1e-300)
                for j in range(6)
            ]
            for d in range(2)
        ]
    )
    post = np.exp(post - post.max(1, keepdims=True))
    post /= post.sum(1, keepdims=True)

    def efe(b, q, wn, we):
        gn = np.array([b[0] @ green[0], b[1] @ red[1]])
        ge = np.array([b[0] @ red[0], b[1] @ green[1]])
        sn, se = gn @ l, ge @ l
        den = wn + we + 1e-300
        pn = wn / den * sn[0] + we / den * sn[1]
        pe = we / den * se[0] + wn / den * se[1]
        z = abs(pn + pe + 1e-300)
        pn, pe = pn / z, pe / z
        c = lambda x: np.clip(x, 1e-6, 1)  # noqa: E731
        kn = np.sum(c(gn) * (np.log(c(gn)) - np.log(c(q))))
        ke = np.sum(c(ge) * (np.log(c(ge)) - np.log(c(q))))
        z = abs(kn + ke + 1e-300)
        return -pn - 0.5 * kn / z, -pe - 0.5 * ke / z, gn, ge

    def roll(a):
        b, q, wn, we, total = post.copy(), prior.copy(), float(obs[0][0]), float(obs[0][1]), 0.0
        for t in range(horizon):
            en, ee, gn, ge = efe(b, q, wn, we)
            total += 0.99**t * (en if a == 0 else ee)
            b = (gn if a == 0 else ge) / (gn if a == 0 else ge).sum(1, keepdims=True)
            a = 0 if en <= ee else 1
            q = b
            wn, we = b[0] @ means[:, 0], b[1] @ means[:, 0]
        return total

    g = np.array([roll(0), roll(1)])
    decision = 0 if g[0] <= g[1] else 1
    t = (green[0], red[1]) if decision == 0 else (red[0], green[1])
    new = np.array([post[0] @ t[0], post[1] @ t[1]])
    return decision, g, post, new / new.sum(1, keepdims=True)


def test_step__matches_numpy_transcription(spec):
    horizon = 30
    controller = R.make_aif_reference(horizon=horizon)
    step = jax.jit(controller.step)
    state = controller.init(spec.model)
    prior = np.asarray(spec.model.initial_belief)
    rng = np.random.default_rng(0)
    for _ in range(6):
        obs = (rng.integers(0, 35, 2), rng.uniform(0, 60000, 2), rng.integers(0, 4, 2))
        jobs = Observation(*(jnp.asarray(x) for x in obs))
        state, action, trace = step(jax.random.key(0), spec.model, state, jobs)
        decision, g, post, prior = _numpy_decide(spec.model, obs, prior, horizon)
        assert int(action) == decision
        np.testing.assert_allclose(trace.G, g, rtol=1e-10)
        np.testing.assert_allclose(trace.posterior, post, rtol=1e-10, atol=1e-300)
        np.testing.assert_allclose(state.prior, prior, rtol=1e-10, atol=1e-300)
        # G decomposes exactly into the reported components.
        np.testing.assert_allclose(trace.G, -(trace.pv + trace.lam * trace.ev), rtol=1e-10)
        assert trace.predicted.shape == (2, 2, 6)
        np.testing.assert_allclose(trace.predicted.sum(-1), 1.0, rtol=1e-12)


def test_step__jit_equals_no_jit_and_vmap_equals_loop(spec):
    controller = R.make_aif_reference(horizon=5)
    rng = np.random.default_rng(1)
    obs = Observation(
        jnp.asarray(rng.integers(0, 30, (3, 2))),
        jnp.asarray(rng.uniform(0, 50000, (3, 2))),
        jnp.asarray(rng.integers(0, 3, (3, 2))),
    )
    states = jax.vmap(lambda _: controller.init(spec.model))(jnp.arange(3))
    keys = jax.random.split(jax.random.key(0), 3)
    batched = jax.jit(jax.vmap(controller.step, in_axes=(0, None, 0, 0)))(
        keys, spec.model, states, obs
    )
    jitted = jax.jit(controller.step)
    for i in range(3):
        obs_i = jax.tree.map(lambda x, i=i: x[i], obs)
        single = jitted(keys[i], spec.model, controller.init(spec.model), obs_i)
        assert int(single[1]) == int(batched[1][i])
        np.testing.assert_allclose(single[2].G, batched[2].G[i], rtol=1e-12)
    eager = controller.step(keys[2], spec.model, controller.init(spec.model), obs_i)
    assert int(eager[1]) == int(single[1])
    np.testing.assert_allclose(eager[2].G, single[2].G, rtol=1e-12)


def test_rollout__stops_scoring_at_its_cycle_and_matches_the_plain_scan(spec):
    # The paper model's rollouts repeat exactly (period 4) after ~160 steps; the controller's
    # rollout then stops scoring: same actions, sums equal to rounding, far fewer steps scored.
    model = spec.model
    rng = np.random.default_rng(5)
    post = jnp.asarray(rng.dirichlet(np.ones(6), (16, 2)))
    prior = jnp.asarray(rng.dirichlet(np.ones(6), (16, 2)))
    weights = jnp.asarray(rng.integers(0, 30, (16, 2)).astype(np.float64))
    got = jax.jit(jax.vmap(lambda b, q, w: R.rollout(model, b, q, w, 500)))(post, prior, weights)
    params = (R.reference_preference(model), transitions(model), model.means[:, 0], model.lam, None)
    plain = ax.RolloutConfig(horizon=500)
    discounts = model.gamma ** jnp.arange(500)

    def full(b, q, w):
        aux = (R.log_clip(q), w)
        return ax.greedy_efe(R.score_fn, plain, params, b, aux, 2, discounts, lagged_choice)

    want = jax.jit(jax.vmap(full))(post, prior, weights)
    every = jax.jit(jax.vmap(lambda b, q, w: R.rollout(model, b, q, w, 500, cycle=False)))
    every_step = every(post, prior, weights)  # the controller's option: the plain scan
    np.testing.assert_array_equal(every_step.actions, want.actions)
    np.testing.assert_allclose(every_step.g, want.g, rtol=1e-13)
    assert int(np.min(every_step.scored)) == 500
    np.testing.assert_array_equal(got.actions, want.actions)
    np.testing.assert_allclose(got.g, want.g, rtol=1e-13)
    np.testing.assert_allclose(got.components.info_gain, want.components.info_gain, rtol=1e-13)
    assert int(np.max(got.scored)) <= 200 and int(np.min(want.scored)) == 500


def _replay_file(path, spec, horizon):
    runs = read_traces(path)
    batch = stack_runs(runs)
    controller = R.make_aif_reference(horizon=horizon)
    obs = Observation(
        jnp.asarray(batch["count"]), jnp.asarray(batch["co2"]), jnp.asarray(batch["bus"])
    )
    keys = jax.vmap(jax.random.key)(jnp.arange(len(runs)))
    actions = jax.jit(jax.vmap(lambda o, v, k: replay(k, controller, spec.model, o, v)[0]))(
        obs, jnp.asarray(batch["valid"]), keys
    )
    phase = np.where(np.asarray(actions) == 0, 0, 2)
    mismatches = (phase != batch["phase"]) & batch["valid"]
    return len(runs), int(batch["valid"].sum()), int(mismatches.sum())


@pytest.mark.slow
@pytest.mark.parametrize("scenario", [1, 2])
def test_replay__published_traces_zero_mismatches(reference_dir, spec, scenario):
    path = reference_dir / "published" / f"traces_aif_s{scenario}.csv"
    seeds, ticks, mismatches = _replay_file(path, spec, spec.reference.horizon)
    assert seeds == 100
    assert ticks > 36_000
    assert mismatches == 0


def test_replay__short_horizon_changes_decisions(reference_dir, spec, tmp_path):
    # SPEC 6.2: truncating H to 100 changes about 5 % of decisions; replayed here on 8 seeds of S1
    # the carried prior follows the changed decisions, so flips propagate (measured: 12 %).
    src = reference_dir / "published" / "traces_aif_s1.csv"
    lines = src.read_text().splitlines()
    keep = [lines[0]] + [ln for ln in lines[1:] if int(ln.split(",")[2]) <= 8]
    path = tmp_path / "s1_8.csv"
    path.write_text("\n".join(keep) + "\n")
    _, ticks, mismatches = _replay_file(path, spec, 100)
    assert 0.01 < mismatches / ticks < 0.25


def test_step__refuses_float32(spec):
    controller = R.make_aif_reference(horizon=3)
    model32 = jax.tree.map(lambda x: jnp.asarray(x, jnp.float32), spec.model)
    obs = Observation(jnp.asarray([3, 4]), jnp.asarray([1000.0, 2000.0]), jnp.asarray([0, 0]))
    with pytest.raises(ValueError, match="float64"):
        controller.step(jax.random.key(0), model32, controller.init(model32), obs)
