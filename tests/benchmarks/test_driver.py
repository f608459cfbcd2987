"""The lockstep driver's logic against a fake pool (STYLE: a fake simulator only where a test is
about the driver): runs of different lengths, padding rows, a failed run, both light policies."""

from types import SimpleNamespace

import numpy as np
import pytest

from aifjax.traffic.controller import get_controller
from aifjax.traffic.rule_based import RuleBasedParams
from aifjax.traffic.sensor import SensorConfig
from benchmarks.driver import run_chunk
from sumo_bridge.types import LEAVE_LIGHT, RunFailure, RunSummary, empty_batch


class FakePool:
    """W rows; seed s runs `lengths[s]` ticks with heavy NS traffic and an empty EW approach."""

    def __init__(self, workers, lengths, failing=()):
        self.workers = workers
        self.lengths = lengths
        self.failing = set(failing)
        self.scenario = SimpleNamespace(
            signal=SimpleNamespace(action_phases=(0, 2)),
            disturbances=SimpleNamespace(occlusion=False),
        )
        self.sent = []  # phases passed to tick(), per call

    def _batch(self):
        b = empty_batch(self.workers)
        for r, seed in enumerate(self.seeds):
            done = self.t > self.lengths[seed]
            b.done[r] = done
            b.valid[r] = not done
            b.tick[r] = min(self.t, self.lengths[seed])
            b.time[r] = 10.0 * b.tick[r]
            b.count[r] = (20, 0)
            b.bus[r] = (1, 0)
            b.idle[r] = (float(self.t), 0.0)
            b.co2[r] = (1000.0, 0.0)
        b.done[len(self.seeds) :] = True
        return b

    def start(self, seeds, batch_size, initial_phase, initial_duration):
        assert batch_size == self.workers
        self.seeds, self.t = list(seeds), 1
        self.initial = (initial_phase, initial_duration)
        return self._batch()

    def tick(self, phases):
        self.sent.append(np.asarray(phases).copy())
        self.t += 1
        return self._batch()

    def summaries(self):
        out = []
        for s in self.seeds:
            if s in self.failing:
                out.append(RunFailure("fake", s, "1.25.0", "boom", "boom", 3))
            else:
                out.append(RunSummary("fake", s, "1.25.0", self.lengths[s], 0.0, False))
        return out


def test_run_chunk__masks_finished_and_padding_rows_and_records_each_run():
    pool = FakePool(workers=3, lengths={1: 12, 2: 5}, failing={2})
    outs = run_chunk(pool, get_controller("rule_based"), RuleBasedParams(), [1, 2], SensorConfig())
    assert [o.seed for o in outs] == [1, 2]  # the padding row yields nothing
    assert len(outs[0].ticks["tick"]) == 12 and list(outs[0].ticks["tick"]) == list(range(1, 13))
    assert len(outs[1].ticks["tick"]) == 5  # recorded up to its end, then masked
    assert outs[0].metrics["n_ticks"] == 12
    assert outs[1].metrics == {} and outs[1].summary.failed
    assert pool.initial == (2, 10.0)  # EW green with 10 s left (SPEC 5)
    assert len(pool.sent) == 12  # every decision is sent; the last tick ends the runs


def test_run_chunk__on_switch_sets_the_light_only_when_the_decision_changes():
    pool = FakePool(workers=2, lengths={1: 20, 2: 20})
    out = run_chunk(pool, get_controller("rule_based"), RuleBasedParams(), [1, 2], SensorConfig())
    actions = out[0].ticks["action"]
    previous = np.concatenate([[1], actions[:-1]])  # EW green before the first decision
    np.testing.assert_array_equal(out[0].ticks["light_set"], actions != previous)
    # NS is much heavier: switch to NS at once, hold, switch back after max_evals, and so on
    assert actions[0] == 0 and 0 < out[0].metrics["switches"] < 19
    sent = np.stack(pool.sent)[:, 0]
    expected = np.where(actions != previous, 2 * actions, LEAVE_LIGHT)
    np.testing.assert_array_equal(sent, expected)


@pytest.mark.parametrize("name", ["rule_based_fixed", "aif_reference"])
def test_run_chunk__every_tick_controllers_set_the_light_at_every_live_tick(name):
    from benchmarks.common import controller_and_params

    controller, params = controller_and_params(name)
    pool = FakePool(workers=2, lengths={1: 6, 2: 4})
    outs = run_chunk(pool, controller, params, [1, 2], SensorConfig())
    assert all(o.ticks["light_set"].all() for o in outs)
    sent = np.stack(pool.sent)
    assert sent.shape == (6, 2) and (sent[:4] >= 0).all()  # both rows live for 4 ticks
    assert (sent[4:, 0] >= 0).all()  # row 1 goes on; row 2's entries no longer reach a worker
