"""benchmarks.efe_latency: the JSON schema, the ratios, and that aifjax and numpy time the same
computation (not timing assertions)."""

import json
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks import efe_latency as bench


def test_quick_run__writes_the_documented_json(tmp_path):
    out = tmp_path / "efe.json"
    started = os.sched_getaffinity(0)
    assert bench.main(["--quick", "--json", str(out)]) == 0
    assert os.sched_getaffinity(0) == started  # pinned for the run only
    result = json.loads(out.read_text())
    assert set(result) >= {"machine", "cases", "ratios"}
    assert result["machine"]["cpu_count"] >= 1 and result["machine"]["x64"] is True
    assert result["machine"]["cpu_affinity"] == [min(started)]  # --cpus one, the default
    impls = {c["impl"] for c in result["cases"]}
    assert impls == {"aifjax", "numpy", "pymdp", "floor"}
    for c in result["cases"]:
        assert isinstance(c["name"], str) and isinstance(c["batch"], int)
        assert c["us_per_call"] > 0
        assert c["us_per_decision"] == pytest.approx(c["us_per_call"] / c["batch"])
        assert 0 < c["us_per_call_min"] <= c["us_per_call"]
    names = {(c["impl"], c["name"]) for c in result["cases"]}
    # cases that time the same computation in different implementations share a name
    assert ("numpy", "aif_decision_reference") in names
    assert ("aifjax", "aif_decision_reference") in names
    for depth in (1, 3):
        assert ("aifjax", f"categorical_step_depth{depth}") in names
        assert ("pymdp", f"categorical_step_depth{depth}") in names
    # quick mode runs batches 1 and 2: the batch-1 ratios are computed
    ratios = {(r["name"], r["baseline"], r["batch"]): r for r in result["ratios"]}
    assert ("aif_decision_reference", "numpy", 1) in ratios
    assert ("categorical_step_depth3", "pymdp", 1) in ratios
    r = ratios[("aif_decision_reference", "numpy", 1)]
    by = {(c["impl"], c["name"], c["batch"]): c for c in result["cases"]}
    want = (
        by[("numpy", "aif_decision_reference", 1)]["us_per_decision"]
        / by[("aifjax", "aif_decision_reference", 1)]["us_per_decision"]
    )
    assert r["speedup"] == pytest.approx(want)
    assert r["met"] == (r["speedup"] >= r["target"])
    assert r["speedup_fastest"] > 0


def test_compute_ratios__uses_the_batch1_numpy_cost_per_decision():
    cases = [
        {"impl": "numpy", "name": "aif_decision_reference", "batch": 1, "us_per_decision": 4e4},
        {"impl": "aifjax", "name": "aif_decision_reference", "batch": 1, "us_per_decision": 200},
        {"impl": "aifjax", "name": "aif_decision_reference", "batch": 64, "us_per_decision": 50},
    ]
    got = {(r["batch"]): r for r in bench.compute_ratios(cases)}
    assert got[1]["speedup"] == pytest.approx(200.0) and got[1]["met"]
    assert got[64]["speedup"] == pytest.approx(800.0) and got[64]["met"]


@pytest.mark.parametrize("how", ["dot", "fused"])
def test_reference_decision__aifjax_equals_the_numpy_loop(how):
    means, sigmas, _ = bench.paper_params()
    params = bench.reference_params(means, sigmas)
    pref = np.asarray(params.pref)
    rng = np.random.default_rng(0)
    decide = jax.jit(lambda p, pr, o: bench.reference_decision(p, pr, o, 60, how))
    prior = np.stack([bench.INITIAL, bench.INITIAL])
    for _ in range(3):
        obs = np.stack(
            [[rng.uniform(0, 30), rng.uniform(5, 60), rng.integers(0, 3)] for _ in range(2)]
        )
        a_np, g_np = bench.numpy_reference_decision(means, sigmas, pref, prior, obs, 60)
        a_jx, g_jx, _ = decide(params, jnp.asarray(prior), jnp.asarray(obs))
        np.testing.assert_allclose(g_jx, g_np, rtol=1e-9)
        assert int(a_jx) == a_np
        # carry a different prior into the next case
        prior = rng.dirichlet(np.ones(6), size=2)


def test_reference_decision__full_horizon_stops_scoring_early_and_equals_the_numpy_loop():
    means, sigmas, _ = bench.paper_params()
    params = bench.reference_params(means, sigmas)
    pref = np.asarray(params.pref)
    prior = np.stack([bench.INITIAL, bench.INITIAL])
    obs = np.array([[12.0, 30.0, 1.0], [25.0, 55.0, 2.0]])
    a_np, g_np = bench.numpy_reference_decision(means, sigmas, pref, prior, obs, bench.HORIZON)
    decide = jax.jit(lambda p, pr, o: bench.reference_decision(p, pr, o))
    a_jx, g_jx, scored = decide(params, jnp.asarray(prior), jnp.asarray(obs))
    np.testing.assert_allclose(g_jx, g_np, rtol=1e-9)
    assert int(a_jx) == a_np
    assert int(np.max(scored)) < bench.HORIZON // 2  # the repeating carry was found


def test_paper_decision__returns_finite_efe_per_first_action():
    means, sigmas, _ = bench.paper_params()
    params = (bench.paper_model(means, sigmas), jnp.asarray(means[:, 0]))
    prior = jnp.asarray(np.stack([bench.INITIAL, bench.INITIAL]))
    obs = jnp.asarray([[12.0, 30.0, 1.0], [25.0, 55.0, 2.0]])
    a, g = jax.jit(lambda p, pr, o: bench.paper_decision(p, pr, o, 30))(params, prior, obs)
    assert g.shape == (2,) and np.all(np.isfinite(g)) and int(a) == int(np.argmin(g))


def test_transitions_by_action__follow_spec_6_1():
    t = bench.transitions_by_action()
    np.testing.assert_array_equal(t[0, 0], bench.T_GREEN)  # NS green: NS factor green
    np.testing.assert_array_equal(t[1, 0], bench.T_RED_EW)  # ... and EW red
    np.testing.assert_array_equal(t[0, 1], bench.T_RED)
    np.testing.assert_array_equal(t[1, 1], bench.T_GREEN_EW)
    np.testing.assert_allclose(t.sum(axis=-1), 1.0)


def test_pin_cpus__sets_and_checks_the_affinity():
    started = os.sched_getaffinity(0)
    try:
        assert bench.pin_cpus("all") == started
        assert bench.pin_cpus(str(min(started))) == {min(started)}
        assert os.sched_getaffinity(0) == {min(started)}
        with pytest.raises(SystemExit, match="not within the allowed cores"):
            bench.pin_cpus("9999")
        with pytest.raises(SystemExit, match="expected 'one', 'all'"):
            bench.pin_cpus("first")
    finally:
        os.sched_setaffinity(0, started)
