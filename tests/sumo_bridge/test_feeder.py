"""RowFeeder and run_batch on real SUMO: more seeds than workers, streaming, the traces."""

import numpy as np
import pytest

from sumo_bridge import SumoPool, action_phases, run_batch
from tests.sumo_bridge.conftest import PAPER as _PAPER
from tests.sumo_bridge.conftest import alternate as _alternate

pytestmark = pytest.mark.usefixtures("no_orphans")


def _trace_of(results, seed):
    return next(r for r in results if r.seed == seed).trace


def test_run_batch__more_seeds_than_workers_and_deterministic(shared_pool, paper):
    with shared_pool(paper, workers=2, max_ticks=30) as pool:
        first = run_batch(paper, [3, 4, 5], _alternate, pool=pool)
        pids = set(pool.worker_pids())
        # fresh processes, other rows, streaming: rows answer out of step, seed 3 refills a row
        with SumoPool(paper, workers=2, max_ticks=30) as other:
            again = run_batch(paper, [4, 5, 3], _alternate, pool=other, min_ready=1)
            assert pids.isdisjoint(other.worker_pids())
    assert [r.seed for r in first] == [3, 4, 5]
    for r in first:
        assert len(r.trace["time"]) == r.summary.n_ticks == 30
        assert len(r.trace["phase_set"]) == 30
        other = _trace_of(again, r.seed)
        for key, value in r.trace.items():
            np.testing.assert_array_equal(value, other[key], err_msg=key)
    # the phases set at tick k are shown at tick k + 1
    t = first[0].trace
    np.testing.assert_array_equal(t["phase"][1:], t["phase_set"][:-1])
    # different seeds give different traffic
    assert not np.array_equal(first[0].trace["idle"], first[1].trace["idle"])


def test_run_batch__trace_is_the_ticks_the_policy_saw(shared_pool, paper):
    # the trace is decoded from the packed records in one call; it must equal, field by field
    # and dtype by dtype, the rows of the batches the policy was given
    seen: list[dict] = []

    def policy(batch):
        for r in np.flatnonzero(batch.valid):
            seen.append({f: np.copy(getattr(batch, f)[r]) for f in batch._fields})
        return _alternate(batch)

    with shared_pool(paper, workers=1, max_ticks=15) as pool:
        trace = run_batch(paper, [3], policy, pool=pool)[0].trace
    assert len(seen) == len(trace["time"]) == 15
    for f in seen[0]:
        want = np.stack([row[f] for row in seen])
        assert trace[f].dtype == want.dtype, f
        np.testing.assert_array_equal(trace[f], want, err_msg=f)
    want = action_phases(_PAPER, (trace["tick"] // 3) % 2)
    np.testing.assert_array_equal(trace["phase_set"], want)
