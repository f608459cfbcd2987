"""RunConfig.per_second: idle and CO2 also sampled after every 1 s step (the paper's metric
interval, SPEC 8), summed into the run's truth; the per-tick records stay the same."""

import numpy as np


def _run(shared_pool, paper, per_second):
    with shared_pool(paper, workers=1, max_time=300.0, per_second=per_second) as pool:
        batch, ticks = pool.start([3]), []
        while not batch.done.all():
            if batch.valid[0]:
                ticks.append((float(batch.idle[0].sum()), float(batch.co2[0].sum())))
            batch = pool.tick(np.array([[-1]], np.int32))
        (summary,) = pool.summaries()
    return np.array(ticks), summary.truth


def test_per_second__sums_every_step_and_leaves_the_ticks_alone(shared_pool, paper):
    ticks, truth = _run(shared_pool, paper, True)
    plain_ticks, plain = _run(shared_pool, paper, False)
    np.testing.assert_array_equal(ticks, plain_ticks)  # sampling does not touch the simulation
    assert "idle_1s" not in plain
    assert truth["seconds_sampled"] == 300.0
    assert truth["idle_1s"] == truth["idle_1s_3600"] and truth["co2_1s"] == truth["co2_1s_3600"]
    # every 10th sample is a tick's sample: the per-second sums hold the tick sums and more
    assert truth["co2_1s"] > ticks[:, 1].sum() > 0
    assert truth["idle_1s"] >= ticks[:, 0].sum()
    assert 5 < truth["co2_1s"] / ticks[:, 1].sum() < 20
