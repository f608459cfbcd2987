"""`python -m benchmarks.sweep` as a user runs it: a subprocess on real SUMO, resumable, both
executors, interrupted by Ctrl-C and SIGTERM."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pandas as pd
import pytest

from benchmarks import sweep
from closedloop.records import RunStore

REPO = Path(__file__).resolve().parents[2]
FAST = ["--no-timing", "--scenarios", "1", "--workers", "2"]
METRICS = ["scenario", "controller", "seed", "cum_idle", "cum_co2", "bus_pct", "switches"]
KEY = ["scenario", "controller", "seed"]
SWEEPS = REPO / "traffic_control" / "configs" / "sweeps"


def _cli(args, tmp_path, own_tmp=True, **kwargs):
    """Starts the sweep command; its pools' temporary folders go under tmp_path/tmp (Ray's
    socket paths would be too long there: ``own_tmp=False`` leaves TMPDIR as it is)."""
    env = dict(os.environ)
    if own_tmp:
        env["TMPDIR"] = str(tmp_path / "tmp")
        (tmp_path / "tmp").mkdir(exist_ok=True)
    cmd = [sys.executable, "-m", "benchmarks.sweep", *args]
    return subprocess.Popen(
        cmd, cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kwargs
    )


def _run_cli(args, tmp_path, timeout=600, own_tmp=True):
    proc = _cli(args, tmp_path, own_tmp)
    out, err = proc.communicate(timeout=timeout)
    return proc.returncode, out, err


def _metrics(path):
    runs = pd.read_parquet(path / "runs.parquet")
    return runs[METRICS].sort_values(KEY).reset_index(drop=True)


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--controllers", "nope"], "unknown controller"),
        (["--seeds", "5-3"], "empty"),
        (["--scenarios", "7"], "--scenarios: Expected `int` <= 4"),
        (["--workers", "0"], "--workers"),
        (["--net", "missing.net.xml", "--routes", "missing.rou.xml"], "file not found"),
        (["--net", "x.net.xml"], "go together"),
        (["--min-ready", "-1"], "--min-ready: Expected `int` >= 0"),
    ],
)
def test_sweep__bad_configuration_is_a_clear_error_before_any_run(argv, message, tmp_path, capsys):
    code = sweep.main([*argv, "--out", str(tmp_path / "out")])
    assert code == 2
    assert message in capsys.readouterr().err
    assert not (tmp_path / "out").exists()


def test_sweep__a_malformed_net_is_named_and_exits_2(tmp_path):
    net, routes = tmp_path / "bad.net.xml", tmp_path / "r.rou.xml"
    net.write_text('<net>\n<edge id="a"\n')
    routes.write_text("<routes>\n</routes>\n")
    junction, network = [], ["--config", str(SWEEPS / "resco_quick.toml")]
    for protocol in (junction, network):
        argv = [*protocol, "--net", str(net), "--routes", str(routes), "--out", str(tmp_path / "o")]
        code, _, err = _run_cli(argv, tmp_path)
        assert code == 2, err
        assert f"network.net_file: {net} is not well-formed XML" in err
        assert "Traceback" not in err
    assert not (tmp_path / "o").exists()


def test_sweep__a_bad_flag_is_named_alone(tmp_path):
    argv = ["--scenarios", "9", "--workers", "2", "--seeds", "1-2", "--out", str(tmp_path / "o")]
    code, _, err = _run_cli(argv, tmp_path)
    assert code == 2, err
    assert "sweep: error: --scenarios: Expected `int` <= 4\n" in err
    assert "--workers" not in err and "--seeds" not in err and "Traceback" not in err


def test_sweep__a_missing_checkpoint_is_named(tmp_path, capsys):
    protocol = (REPO / "traffic_control" / "configs" / "sweeps" / "quick.toml").read_text()
    protocol = protocol.replace('"checkpoints/dqn"', f'"{tmp_path}"')
    (tmp_path / "p.toml").write_text(protocol)
    argv = ["--config", str(tmp_path / "p.toml"), "--controllers", "dqn", "--out", str(tmp_path)]
    assert sweep.main(argv) == 2
    assert f"dqn: no checkpoint for scenario 1 at {tmp_path}/dqn_S1.ckpt" in capsys.readouterr().err


def test_sweep__command_writes_results_and_resumes_skipping_finished_runs(tmp_path):
    out = tmp_path / "out"
    argv = [*FAST, "--controllers", "rule_based", "--seeds", "1-2", "--out", str(out)]
    code, _, err = _run_cli(argv, tmp_path)
    assert code == 0, err
    runs = pd.read_parquet(out / "runs.parquet")
    assert sorted(runs.seed) == [1, 2]
    assert (runs.status == "ok").all()
    assert runs.n_ticks.between(355, 375).all()
    # teleports are off: a vehicle is teleported only after a collision (rule_based S1 seed 2 of
    # the generated scenario has one; the published routes too, in 2 of seeds 1-20)
    assert (runs.trip_teleports == runs.trip_collisions).all()
    assert (runs.trip_teleports_jam == 0).all()
    assert (runs.sumo_version == "1.25.0").all()
    ticks = pd.read_parquet(out / "ticks.parquet")
    assert len(ticks) == runs.n_ticks.sum()
    assert set(ticks.phase.unique()) <= {0, 2}
    report = (out / "report.md").read_text()
    assert "| 1 | rule_based | cum_idle | 14172 ± 601 |" in report
    summary = pd.read_csv(out / "summary.csv")
    assert summary.loc[0, "n"] == 2
    for fig in ("fig_idle_co2.png", "fig_s4_cumulative_idle.png", "fig_cumulative_switches.png"):
        assert (out / fig).stat().st_size > 1000

    # One finished run lost; the rerun does only that one, identically.
    store = RunStore(out)
    keys = sorted(store.done_keys())
    kept = json.loads((store.runs_dir / f"{keys[0]}.json").read_text())
    lost = json.loads((store.runs_dir / f"{keys[1]}.json").read_text())
    (store.runs_dir / f"{keys[1]}.json").unlink()
    mtime = (store.runs_dir / f"{keys[0]}.json").stat().st_mtime_ns
    code, _, err = _run_cli(argv, tmp_path)
    assert code == 0, err
    assert "2 runs (1 already done)" in err
    assert (store.runs_dir / f"{keys[0]}.json").stat().st_mtime_ns == mtime
    assert json.loads((store.runs_dir / f"{keys[0]}.json").read_text()) == kept
    redone = json.loads((store.runs_dir / f"{keys[1]}.json").read_text())
    timing = ("decide_s", "light_decisions")  # wall-clock measurements, not results
    assert {k: v for k, v in redone.items() if k not in timing} == {
        k: v for k, v in lost.items() if k not in timing
    }
    assert not list((tmp_path / "tmp").glob("sumo_bridge_pool_*"))


def test_sweep__ray_and_streaming_give_the_local_results(tmp_path):
    base = [*FAST, "--controllers", "rule_based", "aif_reference", "--seeds", "3-4", "--no-report"]
    code, _, err = _run_cli([*base, "--out", str(tmp_path / "local")], tmp_path)
    assert code == 0, err
    ray_argv = [*base, "--out", str(tmp_path / "ray"), "--executor", "ray"]
    code, _, err = _run_cli(ray_argv, tmp_path, own_tmp=False)
    assert code == 0, err
    local = _metrics(tmp_path / "local")
    assert len(local) == 4
    pd.testing.assert_frame_equal(local, _metrics(tmp_path / "ray"))
    # streaming (rows answer out of step, decisions in batches of 1 or 3) gives the same runs
    stream = [*base, "--workers", "3", "--min-ready", "1", "--out", str(tmp_path / "stream")]
    code, _, err = _run_cli(stream, tmp_path)
    assert code == 0, err
    pd.testing.assert_frame_equal(local, _metrics(tmp_path / "stream"))


@pytest.mark.parametrize("how", ["ctrl-c", "sigterm"])
def test_sweep__interrupted_saves_finished_runs_says_so_in_one_line_and_resumes(how, tmp_path):
    out = tmp_path / "out"
    argv = [*FAST, "--controllers", "rule_based", "--seeds", "1-8", "--out", str(out)]
    proc = _cli(argv, tmp_path, start_new_session=True)
    deadline = time.monotonic() + 300
    while not list((out / "runs").glob("*.json")) and time.monotonic() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.2)
    if how == "ctrl-c":  # a terminal's Ctrl-C reaches the whole process group
        os.killpg(proc.pid, signal.SIGINT)
    else:  # a scheduler's or `timeout`'s SIGTERM reaches the sweep alone
        proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    lines = [line for line in err.splitlines() if line.startswith("sweep: interrupted")]
    saved = len(RunStore(out).done_keys())
    assert lines == [
        f"sweep: interrupted; {saved} of 8 runs saved in {out}; rerun the same command to resume"
    ]
    assert 1 <= saved < 8
    assert not list((tmp_path / "tmp").glob("sumo_bridge_pool_*"))
    # the rerun picks up where it stopped
    proc = _cli([*argv, "--no-report"], tmp_path)
    _, err = proc.communicate(timeout=600)
    assert proc.returncode == 0, err
    assert f"8 runs ({saved} already done)" in err


def test_sweep__a_network_map_command_writes_rescos_metrics(tmp_path):
    out = tmp_path / "out"
    argv = ["--config", "resco_quick", "--maps", "cologne1", "--seeds", "1", "--workers", "2",
            "--controllers", "max_pressure", "fixed_time", "--no-timing",
            "--out", str(out)]  # fmt: skip
    code, _, err = _run_cli(argv, tmp_path)
    assert code == 0, err
    runs = pd.read_parquet(out / "runs.parquet")
    columns = ("map", "controller", "seed", "delay_mean", "trip_time_mean", "waiting_time_mean",
               "throughput", "switches", "n_lights", "sumo_version")  # fmt: skip
    assert set(columns) <= set(runs.columns)
    assert set(runs["map"]) == {"cologne1"} and (runs.n_lights == 1).all()
    # the observation at begin and one after each of RESCO's 360 decisions of 10 s
    assert (runs.n_ticks == 361).all()
    mp, ft = (
        runs.set_index("controller").loc[c, "delay_mean"] for c in ("max_pressure", "fixed_time")
    )
    assert 5 < mp < ft < 200
    # decision throughput: every decision but the compiling first call, timed
    assert (runs.decide_s > 0).all() and runs.light_decisions.between(300, 361).all()
    report = (out / "report.md").read_text()
    assert "| cologne1 | S0 | max_pressure | 1 |" in report
    assert "decisions/s" in report
    assert (out / "fig_delay.png").stat().st_size > 1000


@pytest.mark.parametrize(
    ("argv", "message"),
    [
        (["--maps", "nowhere"], "nowhere"),
        (["--maps", "cologne1", "--controllers", "aif_reference"], "has no network version"),
        (["--scenarios", "0"], "scenario 0 (clean detectors) is for network maps"),
    ],
)
def test_sweep__bad_network_configuration_is_a_clear_error(argv, message, tmp_path, capsys):
    assert sweep.main(["--config", "resco_quick" if "--maps" in argv else "quick", *argv,
                       "--out", str(tmp_path / "out")]) == 2  # fmt: skip
    assert message in capsys.readouterr().err
