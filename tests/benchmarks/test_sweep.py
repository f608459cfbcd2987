"""The sweep end to end on real SUMO (a few short-listed runs), its resumability and executors."""

import json
import tomllib

import pandas as pd
import pytest

from benchmarks import sweep
from benchmarks.store import RunStore

FAST = ["--no-timing", "--scenarios", "1", "--workers", "2"]


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--controllers", "nope"], "unknown controller"),
        (["--seeds", "5-3"], "empty"),
        (["--scenarios", "7"], "drawn from 1-4"),
        (["--net", "missing.net.xml", "--routes", "missing.rou.xml"], "file not found"),
        (["--net", "x.net.xml"], "go together"),
        (["--controllers", "dqn"], "no checkpoint"),
        (["--min-ready", "-1"], "--min-ready must be >= 0"),
    ],
)
def test_sweep__bad_configuration_is_a_clear_error_before_any_run(
    argv, message, tmp_path, capsys, monkeypatch
):
    if "dqn" in argv:
        monkeypatch.setattr(
            sweep, "dqn_checkpoint_path", lambda cfg, number: tmp_path / "none.ckpt"
        )
    code = sweep.main([*argv, "--out", str(tmp_path / "out")])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_sweep__writes_results_and_resumes_skipping_finished_runs(tmp_path, capsys):
    out = tmp_path / "out"
    argv = [*FAST, "--controllers", "rule_based", "--seeds", "1-2", "--out", str(out)]
    assert sweep.main(argv) == 0
    runs = pd.read_parquet(out / "runs.parquet")
    assert sorted(runs.seed) == [1, 2]
    assert (runs.status == "ok").all()
    assert runs.n_ticks.between(355, 375).all()
    assert (runs.trip_teleports == 0).all() and (runs.sumo_version == "1.25.0").all()
    ticks = pd.read_parquet(out / "ticks.parquet")
    assert len(ticks) == runs.n_ticks.sum()
    assert set(ticks.phase.unique()) <= {0, 2}
    report = (out / "report.md").read_text()
    assert "| 1 | rule_based | cum_idle | 14172 ± 601 |" in report
    summary = pd.read_csv(out / "summary.csv")
    assert summary.loc[0, "n"] == 2
    for fig in ("fig_idle_co2.png", "fig_s4_cumulative_idle.png", "fig_cumulative_switches.png"):
        assert (out / fig).stat().st_size > 1000

    # Interrupted sweep: one finished run lost; the rerun does only that one, identically.
    store = RunStore(out)
    keys = sorted(store.done_keys())
    kept = json.loads((store.runs_dir / f"{keys[0]}.json").read_text())
    lost = json.loads((store.runs_dir / f"{keys[1]}.json").read_text())
    (store.runs_dir / f"{keys[1]}.json").unlink()
    mtime = (store.runs_dir / f"{keys[0]}.json").stat().st_mtime_ns
    capsys.readouterr()
    assert sweep.main(argv) == 0
    assert "2 runs (1 already done)" in capsys.readouterr().err
    assert (store.runs_dir / f"{keys[0]}.json").stat().st_mtime_ns == mtime
    assert json.loads((store.runs_dir / f"{keys[0]}.json").read_text()) == kept
    assert json.loads((store.runs_dir / f"{keys[1]}.json").read_text()) == lost


# ray.init forks its helper processes from this (JAX-threaded) process, which JAX warns about;
# the children exec at once, so the warning is expected here and only here.
@pytest.mark.filterwarnings("ignore:os.fork\\(\\) was called:RuntimeWarning")
@pytest.mark.filterwarnings("ignore::pytest.PytestUnraisableExceptionWarning")
def test_sweep__ray_executor_gives_the_local_results(tmp_path):
    import ray  # noqa: F401  (installed by `make install`: the ray extra)

    base = [*FAST, "--controllers", "rule_based", "aif_reference", "--seeds", "3-4"]
    assert sweep.main([*base, "--out", str(tmp_path / "local"), "--no-report"]) == 0
    assert (
        sweep.main([*base, "--out", str(tmp_path / "ray"), "--no-report", "--executor", "ray"]) == 0
    )
    cols = ["scenario", "controller", "seed", "cum_idle", "cum_co2", "bus_pct", "switches"]
    local = pd.read_parquet(tmp_path / "local" / "runs.parquet")
    remote = pd.read_parquet(tmp_path / "ray" / "runs.parquet")
    key = ["scenario", "controller", "seed"]
    local = local[cols].sort_values(key).reset_index(drop=True)
    remote = remote[cols].sort_values(key).reset_index(drop=True)
    assert len(local) == 4
    pd.testing.assert_frame_equal(local, remote)
    # streaming (rows answer out of step, decisions in batches of 1 or 3) gives the same runs
    stream = [*base, "--workers", "3", "--min-ready", "1", "--out", str(tmp_path / "stream")]
    assert sweep.main([*stream, "--no-report"]) == 0
    streamed = pd.read_parquet(tmp_path / "stream" / "runs.parquet")
    streamed = streamed[cols].sort_values(key).reset_index(drop=True)
    pd.testing.assert_frame_equal(local, streamed)


@pytest.mark.parametrize(
    ("changes", "message"),
    [({"min_ready": -1}, "min_ready must be an integer >= 0"), ({"min_ready": 3}, "cannot exceed")],
)
def test_sweep_config__min_ready_is_checked(changes, message):
    from benchmarks.sweep_config import SWEEP_DIR, SweepConfigError, parse_sweep

    table = tomllib.loads((SWEEP_DIR / "quick.toml").read_text())
    table.update(workers=2, **changes)
    with pytest.raises(SweepConfigError, match=message):
        parse_sweep(table, "quick.toml")
