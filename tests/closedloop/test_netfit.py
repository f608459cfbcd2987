"""The network AIF's fitted model: cached by content and refitted when the data or settings
change; a real SUMO fit on cologne1; the controller on real SUMO through the network driver."""

import jax
import numpy as np
import pytest

from closedloop import netfit
from closedloop.driver import run_chunk
from closedloop.setup import MAP_DIR
from sumo_bridge import SumoPool, load_scenario, signal_plans, sumo_version
from traffic_control.aif_net import read_model_file
from traffic_control.aif_net_config import load_settings
from traffic_control.network import plan_arrays
from traffic_control.registry import make
from traffic_control.sensor import SensorConfig


@pytest.fixture(scope="module")
def cologne1(resco_dir):
    return load_scenario(MAP_DIR / "cologne1.toml")


def _fake_ticks(scenario, settings, detection_m, calls):
    calls.append(tuple(settings.fit.seeds))
    plans = plan_arrays(signal_plans(scenario))
    n_l, _, n = np.shape(plans.inbound)
    rng = np.random.default_rng(len(calls))
    out = []
    for _ in settings.fit.seeds:
        q = rng.integers(0, 10, (60, n_l, n))
        a = rng.integers(0, 4, (60, n_l, n))
        out.append({"phase": rng.integers(0, 4, (60, n_l)), "count": q + a, "queue": q,
                    "approach": a, "wait": q * 5.0})  # fmt: skip
    return out


def test_fitted_model__cached_and_refitted_when_data_or_settings_change(
    cologne1, tmp_path, monkeypatch
):
    calls = []
    monkeypatch.setattr(netfit, "record_ticks", lambda *a: _fake_ticks(*a, calls))
    s = load_settings()
    first = netfit.fitted_model("aif_net", cologne1, settings=s, cache_dir=tmp_path)
    again = netfit.fitted_model("aif_net", cologne1, settings=s, cache_dir=tmp_path)
    assert first == again and len(calls) == 1
    # a model setting: a new model file from the cached ticks, no new recording
    h4 = netfit.fitted_model("aif_net", cologne1, settings=s.replace(model={"horizon": 4}),
                             cache_dir=tmp_path)  # fmt: skip
    assert h4 != first and len(calls) == 1
    assert read_model_file(h4)[1]["settings"]["model"]["horizon"] == 4
    # the data: other seeds are recorded anew
    other = netfit.fitted_model("aif_net", cologne1, settings=s.replace(fit={"seeds": [1009]}),
                                cache_dir=tmp_path)  # fmt: skip
    assert other not in (first, h4) and calls == [(1001, 1002, 1003), (1009,)]
    # the same settings under the online name share the file (its [online] is in it)
    assert netfit.fitted_model("aif_net_online", cologne1, settings=s, cache_dir=tmp_path) == first


def test_fitted_model__a_real_sumo_fit_on_cologne1_and_a_run_in_the_driver(
    cologne1, tmp_path, capsys
):
    jax.config.update("jax_enable_x64", True)
    s = load_settings().replace(fit={"seeds": [1001, 1002], "duration_s": 300.0},
                                model={"horizon": 4})  # fmt: skip
    path = netfit.fitted_model("aif_net", cologne1, settings=s, cache_dir=tmp_path)
    assert "aif_net: fitted cologne1" in capsys.readouterr().out
    arrays, meta = read_model_file(path)
    assert meta["map"] == "cologne1" and meta["behaviour"] == "max_pressure"
    assert meta["seeds"] == [1001, 1002] and meta["sumo"] == sumo_version()
    assert meta["settings"]["fit"]["levels"] == 6 and meta["ticks"] == [31, 31]
    assert arrays["transitions"].shape == (1, 4, 4, 6, 6)
    np.testing.assert_allclose(arrays["transitions"].sum(-1), 1.0)
    assert arrays["counts"].sum() == 2 * 30 * 4  # every phase's level change of every tick pair
    means = arrays["means"][:, 0]
    assert np.all(np.diff(means) > 0)  # the levels are ordered by count

    sc = cologne1.with_disturbances("S0")
    plans = plan_arrays(signal_plans(sc))
    controller, params = make("aif_net", plans=plans, checkpoint=path)
    with SumoPool(sc, workers=1, max_time=sc.simulation.begin + 150.0) as pool:
        (out,) = run_chunk(pool, controller, params, [7], SensorConfig())
    assert not out.summary.failed and len(out.ticks["action_0"]) == 16
    assert set(out.ticks["action_0"]) <= {0, 1, 2, 3}
    post = np.stack([out.ticks[f"trace_posterior_0_0_{j}"] for j in range(6)], -1)
    np.testing.assert_allclose(post.sum(-1), 1.0)
    assert np.isfinite(out.ticks["trace_G_0_0"]).all()
