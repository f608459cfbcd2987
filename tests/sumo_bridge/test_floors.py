"""The benchmark floors on real SUMO: the same traffic as the bridge, with less around it."""

import pytest

from sumo_bridge import run_batch
from sumo_bridge.floors import bare_runs, echo_runs, relay_runs
from tests.sumo_bridge.conftest import leave_light

pytestmark = pytest.mark.usefixtures("no_orphans")


def test_relay_runs__the_bare_traffic_with_a_round_trip_per_tick(shared_pool, paper):
    with shared_pool(paper, workers=2) as pool:
        bare = bare_runs(pool, [1, 2])
        relayed, trips = relay_runs(pool, [1, 2])
        leave = run_batch(  # SUMO's own program, as in the bare runs
            paper, [1, 2], leave_light, pool=pool, initial_phase=None
        )
        ticks = [r.summary.n_ticks for r in leave]
    assert relayed == bare  # (steps, end time): the light untouched, the same runs
    assert min(ticks) > 300  # whole runs (the static program takes about 367 ticks)
    assert trips == sum(steps // 10 for steps, _ in bare) == sum(ticks)  # one per decision


def test_echo_runs__the_bridge_runs_with_each_record_answered_unread(shared_pool, paper):
    with shared_pool(paper, workers=2, max_ticks=40) as pool:
        echoed, records = echo_runs(pool, [4, 5, 6])  # three seeds on two workers
        bridged = run_batch(paper, [4, 5, 6], leave_light, pool=pool, initial_phase=None)
    # the same runs, summaries and all (trip-level truth of the truncated runs)
    assert echoed == [r.summary for r in bridged]
    assert all(s.n_ticks == 40 and s.truncated for s in echoed)
    assert records == 3 * 40  # one answer per record: the first tick's and every later one


def test_floors__refuse_while_runs_are_live(shared_pool, paper):
    with shared_pool(paper, workers=1, max_ticks=2) as pool:
        pool.start([1])
        with pytest.raises(RuntimeError, match="bare runs while runs are still live"):
            bare_runs(pool, [2])
        with pytest.raises(RuntimeError, match="echo runs while runs are still live"):
            echo_runs(pool, [2])
