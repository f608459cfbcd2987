import numpy as np
import pandas as pd
import pytest

from closedloop.metrics import run_metrics


def test_run_metrics__reproduces_published_summaries(reference_dir):
    """Every seed's metrics, recomputed from the published per-tick trace, equal its summary row."""
    summary = pd.read_csv(reference_dir / "published" / "summary_aif.csv")
    for scenario in (1, 2):
        traces = pd.read_csv(reference_dir / "published" / f"traces_aif_s{scenario}.csv")
        expected = summary[summary.scenario == scenario].set_index("seed")
        assert traces.seed.nunique() == 100
        for seed, run in traces.groupby("seed"):
            got = run_metrics(
                idle=run[["idle_time_NS", "idle_time_EW"]].to_numpy(),
                co2=run[["North_CO2", "East_CO2"]].to_numpy(),
                bus=run[["bus_count_NS", "bus_count_EW"]].to_numpy(),
                phase=run["phase"].to_numpy(),
            )
            row = expected.loc[seed]
            assert got["n_ticks"] == row.n_ticks
            assert got["switches"] == row.switches
            assert got["cum_idle"] == pytest.approx(row.cum_idle, abs=1e-6)
            assert got["cum_co2"] == pytest.approx(row.cum_co2, abs=5e-3)
            assert got["bus_pct"] == pytest.approx(row.bus_pct, abs=5e-5)


def test_run_metrics__hand_example():
    idle = np.array([[1.0, 2.0], [0.0, 3.0], [4.0, 0.0]])
    co2 = np.array([[10.0, 0.0], [0.0, 5.0], [1.0, 1.0]])
    bus = np.array([[1, 0], [0, 0], [0, 2]])
    phase = np.array([0, 2, 0])
    got = run_metrics(idle, co2, bus, phase)
    # tick 0: NS bus, NS green -> served; tick 1: no bus; tick 2: EW bus, NS green -> not served
    assert got == {"cum_idle": 10.0, "cum_co2": 17.0, "bus_pct": 50.0, "switches": 2, "n_ticks": 3}


def test_run_metrics__no_bus_gives_nan_and_shapes_are_checked():
    got = run_metrics(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((2, 2)), np.array([0, 0]))
    assert np.isnan(got["bus_pct"]) and got["switches"] == 0
    with pytest.raises(ValueError, match="idle must have shape"):
        run_metrics(np.zeros((3, 2)), np.zeros((2, 2)), np.zeros((2, 2)), np.array([0, 0]))
