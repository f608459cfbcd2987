"""The supervised pool on real SUMO: shapes, masking, determinism, disturbances, supervision.

Supervision is tested with real failures: an exception raised inside the worker, a worker that
exits, one that hangs, one killed with SIGKILL from the test, Ctrl-C and SIGKILL of a driver
process; afterwards no worker process may remain.
"""

import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from sumo_bridge import (
    BridgeError,
    RunFailure,
    RunSummary,
    SumoPool,
    TickBatch,
    load_scenario,
    run_batch,
)
from tests.sumo_bridge.conftest import alternate as _alternate

REPO = Path(__file__).resolve().parents[2]
pytestmark = pytest.mark.usefixtures("no_orphans")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_pool__shapes_dtypes_and_truncation(shared_pool, paper):
    with shared_pool(paper, workers=2, max_ticks=3) as pool:
        batch = pool.start([1, 2])
        assert isinstance(batch, TickBatch)
        # one light, its lanes the two directions
        assert batch.count.shape == batch.idle.shape == (2, 1, 2) and batch.time.shape == (2,)
        assert batch.count.dtype == np.int32 and batch.idle.dtype == np.float64
        assert batch.done.dtype == bool and batch.tick.dtype == np.int32
        assert batch.valid.all() and not batch.done.any()
        assert batch.time.tolist() == [10.0, 10.0] and batch.tick.tolist() == [1, 1]
        assert batch.phase.tolist() == [[2], [2]]  # initial light: EW green
        assert (batch.heavy >= batch.bus).all() and (batch.count >= batch.heavy).all()
        with pytest.raises(ValueError, match="actions"):
            pool.tick(np.zeros((3, 1), np.int32))
        with pytest.raises(ValueError, match="actions"):
            pool.tick(np.zeros((2, 1), np.float64))
        bad = r"actions\[1, 0\]: expected -1 or a phase index below 4"
        with pytest.raises(ValueError, match=bad):
            pool.tick(np.array([[0], [4]], np.int32))
        with pytest.raises(RuntimeError, match="still live"):
            pool.start([3])
        for _ in range(2):
            batch = pool.tick(np.array([[0], [-1]], np.int32))
        assert batch.time.tolist() == [30.0, 30.0]
        batch = pool.tick(np.array([[0], [-1]], np.int32))
        assert batch.done.all() and not batch.valid.any()
        assert batch.time.tolist() == [30.0, 30.0]  # last values kept in done rows
        summaries = pool.summaries()
        assert all(isinstance(s, RunSummary) and s.truncated and s.n_ticks == 3 for s in summaries)
        assert [s.seed for s in summaries] == [1, 2]
        assert summaries[0].scenario == "paper" and summaries[0].sumo_version == "1.25.0"
        with pytest.raises(ValueError, match="run_batch"):
            pool.start([1, 2, 3])
        with pytest.raises(ValueError, match="duplicates"):
            pool.start([4, 4])


def test_pool__max_time_cuts_the_run(shared_pool, paper):
    with shared_pool(paper, workers=1, max_time=100.0) as pool:
        batch, n = pool.start([1]), 0
        while not batch.done.all():
            n += int(batch.valid[0])
            last = float(batch.time[0])
            batch = pool.tick(np.array([[-1]], np.int32))
        (summary,) = pool.summaries()
    assert n == summary.n_ticks == 10 and last == 100.0 and summary.truncated


def test_launch__refuses_a_running_row_and_streams_the_new_run(shared_pool, paper):
    with shared_pool(paper, workers=2, max_ticks=4) as pool:
        batch = pool.start([1], batch_size=2)
        with pytest.raises(RuntimeError, match=r"row 0 .*still running"):
            pool.launch(0, 2)
        with pytest.raises(ValueError, match="already running"):
            pool.launch(1, 1)
        pool.launch(1, 2)  # the padding row
        assert not batch.done[0] and batch.valid[0]
        batch = pool.tick(np.array([[-1], [-1]], np.int32), min_ready=2)
        assert batch.valid.all() and list(batch.tick) == [2, 1]  # row 1's first tick arrives
        while not pool.all_done:
            batch = pool.tick(np.array([[-1], [-1]], np.int32), min_ready=1)
        assert pool.result(0).n_ticks == 4 and pool.result(1).n_ticks == 4
        assert [s.seed for s in pool.summaries()] == [1, 2]


def test_pool__raise_is_named_and_retried_transparently(paper):
    with SumoPool(paper, workers=2, max_ticks=12) as pool:
        clean = run_batch(paper, [7, 8], _alternate, pool=pool)
        faulty = run_batch(paper, [7, 8], _alternate, pool=pool, faults={0: ("raise", 5, 1)})
        errors = pool.errors
    assert len(errors) == 1 and isinstance(errors[0], BridgeError)
    message = str(errors[0])
    assert "'paper'" in message and "seed 7" in message and "injected fault" in message
    assert errors[0].seed == 7
    assert faulty[0].summary.retried and not faulty[1].summary.retried
    for a, b in zip(clean, faulty, strict=True):
        for key, value in a.trace.items():
            np.testing.assert_array_equal(value, b.trace[key], err_msg=key)


def test_pool__crash_twice_records_failure_and_others_finish(paper):
    with SumoPool(paper, workers=2, max_ticks=10) as pool:
        results = run_batch(paper, [1, 2], _alternate, pool=pool, faults={1: ("exit", 4, 2)})
        errors = pool.errors
    ok, failed = results[0].summary, results[1].summary
    assert isinstance(ok, RunSummary) and ok.n_ticks == 10
    assert isinstance(failed, RunFailure) and failed.failed and failed.seed == 2
    assert "seed 2" in failed.error and "exit code 3" in failed.error
    assert "seed 2" in failed.first_error
    assert failed.n_ticks == 3  # delivered before the failing tick
    assert len(results[1].trace["time"]) == 3
    assert len(errors) == 2


HANG_TIMEOUT_S = 8.0  # a worker silent this long is hung (SUMO starts in well under that)


def test_pool__streaming_hang_is_detected_while_the_other_row_goes_on(shared_pool, paper):
    with shared_pool(paper, workers=2, max_ticks=12) as clean_pool:
        clean = run_batch(paper, [3, 4], _alternate, pool=clean_pool)
    # the deadline leaves a loaded machine time to start SUMO; the injected hang lasts an hour
    with SumoPool(paper, workers=2, timeout_s=HANG_TIMEOUT_S, max_ticks=12) as pool:
        hung = run_batch(
            paper, [3, 4], _alternate, pool=pool, min_ready=1, faults={0: ("hang", 2, 1)}
        )
        errors = pool.errors
    assert len(errors) == 1 and "hung" in str(errors[0]) and "seed 3" in str(errors[0])
    assert hung[0].summary.retried and not hung[1].summary.retried
    for a, b in zip(clean, hung, strict=True):
        for key, value in a.trace.items():
            np.testing.assert_array_equal(value, b.trace[key], err_msg=key)


def test_pool__hang_times_out_and_is_retried(paper):
    with SumoPool(paper, workers=1, timeout_s=HANG_TIMEOUT_S, max_ticks=6) as pool:
        t0 = time.monotonic()
        (result,) = run_batch(paper, [3], _alternate, pool=pool, faults={0: ("hang", 2, 1)})
        elapsed = time.monotonic() - t0
        errors = pool.errors
    assert len(errors) == 1 and "hung" in str(errors[0]) and "seed 3" in str(errors[0])
    assert result.summary.retried and result.summary.n_ticks == 6
    assert HANG_TIMEOUT_S <= elapsed < HANG_TIMEOUT_S + 30


def test_pool__worker_killed_mid_run_is_replaced(paper):
    with SumoPool(paper, workers=2, max_ticks=20) as pool:
        clean = run_batch(paper, [5, 6], _alternate, pool=pool)
        policy = _alternate
        batch = pool.start([5, 6])
        rows = [[batch.idle[i].copy()] for i in range(2)]
        for k in range(19):
            if k == 7:
                victim = pool.worker_pids()[1]
                os.kill(victim, signal.SIGKILL)
            batch = pool.tick(policy(batch))
            for i in range(2):
                if batch.valid[i]:
                    rows[i].append(batch.idle[i].copy())
        batch = pool.tick(policy(batch))
        assert batch.done.all()
        summaries = pool.summaries()
        assert not _alive(victim) and pool.worker_pids()[1] != victim
        assert len(pool.errors) == 1 and "seed 6" in str(pool.errors[0])
        # the killed worker could not remove its run's SUMO outputs; the finished runs did
        root = pool.out_root
        assert [d.split("_")[2] for d in os.listdir(root)] == ["6"]
    assert not os.path.exists(root)  # close() removed them
    assert summaries[1].retried and summaries[1].n_ticks == 20
    for i in range(2):
        np.testing.assert_array_equal(np.array(rows[i]), clean[i].trace["idle"])


_DRIVER = """
import sys, time, numpy as np
from sumo_bridge import SumoPool, load_scenario
with SumoPool(load_scenario("paper"), workers=2) as pool:
    batch = pool.start([1, 2])
    print(" ".join(str(p) for p in pool.worker_pids()), pool.out_root, flush=True)
    while not batch.done.all():
        time.sleep(0.05)
        batch = pool.tick(np.full((2, 1), -1, np.int32))
"""


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGKILL], ids=["SIGINT", "SIGKILL"])
def test_pool__driver_interrupted_or_killed_leaves_no_workers(sig):
    proc = subprocess.Popen(
        [sys.executable, "-c", _DRIVER],
        cwd=REPO,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
        env={**os.environ, "PYTHONPATH": str(REPO)},
    )
    root = None
    try:
        *pids, root = proc.stdout.readline().split()
        pids = [int(p) for p in pids]
        assert len(pids) == 2 and all(_alive(p) for p in pids)
        proc.send_signal(sig)
        proc.wait(timeout=30)
        deadline = time.monotonic() + 10
        while any(_alive(p) for p in pids) and time.monotonic() < deadline:
            time.sleep(0.05)
        assert not any(_alive(p) for p in pids)
        if sig == signal.SIGINT:
            assert "KeyboardInterrupt" in proc.stderr.read()
            assert not os.path.exists(root)  # the pool closed: the runs' outputs are gone
    finally:
        if root is not None:  # a SIGKILLed driver cannot remove them
            shutil.rmtree(root, ignore_errors=True)
        if proc.poll() is None:
            proc.kill()
            proc.wait()
        proc.stdout.close()
        proc.stderr.close()


def test_pool__s4_weather_window_and_accident(shared_pool, paper):
    s4 = load_scenario("paper", "S4")
    with shared_pool(s4, workers=1, max_ticks=240) as pool:
        (result,) = run_batch(s4, [1], _alternate, pool=pool)
    t, weather = result.trace["time"], result.trace["weather"]
    np.testing.assert_array_equal(weather, (t >= 1500) & (t < 2000))
    ev = result.summary.events
    assert result.summary.scenario == "paper/S4"
    assert ev["accident_stop_time"] >= 2000
    assert ev["accident_end"] == "removed"
    assert ev["accident_end_time"] == ev["accident_stop_time"] + 300
    assert ev["accident_lane"] in (0, 1) and ev["accident_victim"]
    assert ev["accident_position"] >= 189.6 - 10 - 1e-9
    # S3 (no accident) on the same seed: no events, same traffic before the accident
    s3 = load_scenario("paper", "S3")
    with shared_pool(s3, workers=1, max_ticks=240) as pool:
        (plain,) = run_batch(s3, [1], _alternate, pool=pool)
    assert plain.summary.events == {}
    before = t < ev["accident_stop_time"]
    np.testing.assert_array_equal(plain.trace["idle"][before], result.trace["idle"][before])
    after = t >= ev["accident_stop_time"] + 60
    assert result.trace["idle"][after].sum() > plain.trace["idle"][after].sum()


_JAX_DRIVER = """
import sys
import jax  # the driver imports JAX; its spawned workers must not

from sumo_bridge import SumoPool, load_scenario

if __name__ == "__main__":
    with SumoPool(load_scenario("paper"), workers=1) as pool:
        (info,) = pool.probe_workers()
        print("jax" in info["modules"], "libsumo" in info["modules"], "libsumo" in sys.modules)
"""


@pytest.mark.parametrize("how", ["script", "module"])
def test_pool__workers_import_no_jax_even_from_a_jax_main(tmp_path, how):
    (tmp_path / "jax_driver.py").write_text(_JAX_DRIVER)
    target = [str(tmp_path / "jax_driver.py")] if how == "script" else ["-m", "jax_driver"]
    proc = subprocess.run(
        [sys.executable, *target],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": str(REPO)},
        check=False,
    )
    assert proc.returncode == 0, proc.stderr
    # worker: no jax, libsumo loaded; driver: libsumo never imported
    assert proc.stdout.split() == ["False", "True", "False"]
