"""The lockstep driver's logic against a fake pool (STYLE: a fake simulator only where a test is
about the driver): runs of different lengths, padding rows, a failed run, both light policies."""

from types import SimpleNamespace

import numpy as np
import pytest

from closedloop.driver import Wiring, run_chunk, stream_runs, wiring_for
from sumo_bridge.layouts import Layout
from sumo_bridge.types import LEAVE_LIGHT, RunFailure, RunSummary
from traffic_control.registry import make
from traffic_control.sensor import SensorConfig


class FakePool:
    """W rows; seed s runs `lengths[s]` ticks with heavy NS traffic and an empty EW approach.

    `stagger`: in streaming calls (min_ready set) only every other running row moves per call,
    the rest stay in flight (neither valid nor done), as a real pool's slower workers do.
    """

    def __init__(self, workers, lengths, failing=(), stagger=False):
        self.workers = workers
        self.lengths = lengths
        self.failing = set(failing)
        self.stagger = stagger
        self.scenario = SimpleNamespace(
            signal=SimpleNamespace(action_phases=(0, 2)),
            disturbances=SimpleNamespace(occlusion=False),
        )
        self.sent = []  # phases passed to tick(), per call
        self.launched = []  # (row, seed) of every launch()
        self.calls = 0

    def _batch(self, moved):
        b = Layout.junction(4, 2).empty(self.workers)  # one light, a lane per direction
        b.done[:] = True
        for r, (seed, t) in self.rows.items():
            done = t > self.lengths[seed]
            b.done[r] = done
            b.valid[r] = r in moved and not done
            b.tick[r] = min(t, self.lengths[seed])
            b.time[r] = 10.0 * b.tick[r]
            b.count[r, 0] = (20, 0)
            b.bus[r, 0] = (1, 0)
            b.idle[r, 0] = (float(t), 0.0)
            b.co2[r, 0] = (1000.0, 0.0)
        return b

    def start(self, seeds, batch_size, initial_phase, initial_duration):
        assert batch_size == self.workers
        self.rows = {r: (s, 1) for r, s in enumerate(seeds)}
        self.initial = (initial_phase, initial_duration)
        return self._batch(set(self.rows))

    def launch(self, row, seed, initial_phase, initial_duration):
        assert self.rows.get(row, (None, 10**9))[1] > self.lengths.get(
            self.rows.get(row, (0,))[0], 0
        )
        self.launched.append((row, seed))
        self.rows[row] = (seed, 0)

    def tick(self, phases, min_ready=None):
        self.sent.append(np.asarray(phases).copy())
        self.calls += 1
        running = [r for r, (s, t) in self.rows.items() if t <= self.lengths[s]]
        moved = set(running)
        if self.stagger and min_ready is not None:
            moved = {r for r in running if (r + self.calls) % 2 == 0 or self.rows[r][1] == 0}
        for r in moved:
            s, t = self.rows[r]
            self.rows[r] = (s, t + 1)
        return self._batch(moved)

    def result(self, row):
        s = self.rows[row][0]
        if s in self.failing:
            return RunFailure("fake", s, "1.25.0", "boom", "boom", 3)
        return RunSummary("fake", s, "1.25.0", self.lengths[s], 0.0, False)


def test_run_chunk__masks_finished_and_padding_rows_and_records_each_run():
    pool = FakePool(workers=3, lengths={1: 12, 2: 5}, failing={2})
    outs = run_chunk(pool, *make("rule_based"), [1, 2], SensorConfig())
    assert [o.seed for o in outs] == [1, 2]  # the padding row yields nothing
    assert len(outs[0].ticks["tick"]) == 12 and list(outs[0].ticks["tick"]) == list(range(1, 13))
    assert len(outs[1].ticks["tick"]) == 5  # recorded up to its end, then masked
    assert outs[0].metrics["n_ticks"] == 12
    assert outs[1].metrics == {} and outs[1].summary.failed
    assert pool.initial == (2, 10.0)  # EW green with 10 s left (SPEC 5)
    assert len(pool.sent) == 12  # every decision is sent; the last tick ends the runs


def test_run_chunk__on_switch_sets_the_light_only_when_the_decision_changes():
    pool = FakePool(workers=2, lengths={1: 20, 2: 20})
    out = run_chunk(pool, *make("rule_based"), [1, 2], SensorConfig())
    actions = out[0].ticks["action"]
    previous = np.concatenate([[1], actions[:-1]])  # EW green before the first decision
    np.testing.assert_array_equal(out[0].ticks["light_set"], actions != previous)
    # NS is much heavier: switch to NS at once, hold, switch back after max_evals, and so on
    assert actions[0] == 0 and 0 < out[0].metrics["switches"] < 19
    sent = np.stack(pool.sent)[:, 0, 0]
    expected = np.where(actions != previous, 2 * actions, LEAVE_LIGHT)
    np.testing.assert_array_equal(sent, expected)


@pytest.mark.parametrize("name", ["rule_based_fixed", "aif_reference"])
def test_run_chunk__every_tick_controllers_set_the_light_at_every_live_tick(name):
    controller, params = make(name)
    pool = FakePool(workers=2, lengths={1: 6, 2: 4})
    outs = run_chunk(pool, controller, params, [1, 2], SensorConfig())
    assert all(o.ticks["light_set"].all() for o in outs)
    sent = np.stack(pool.sent)
    assert sent.shape == (6, 2, 1) and (sent[:4] >= 0).all()  # both rows live for 4 ticks
    assert (sent[4:, 0] >= 0).all()  # row 1 goes on; row 2's entries no longer reach a worker


def test_stream_runs__refills_rows_and_streaming_gives_the_lockstep_outputs():
    lengths = {1: 7, 2: 3, 3: 5, 4: 9, 5: 2}
    controller, params = make("rule_based")
    lockstep = FakePool(workers=2, lengths=lengths)
    ref = run_chunk(lockstep, controller, params, [1, 2, 3, 4, 5], SensorConfig())
    assert [o.seed for o in ref] == [1, 2, 3, 4, 5]
    assert [seed for _, seed in lockstep.launched] == [3, 4, 5]  # each as soon as a row is free
    assert lockstep.launched[0] == (1, 3)  # seed 2 (row 1) ends first
    staggered = FakePool(workers=2, lengths=lengths, stagger=True)
    outs = list(
        stream_runs(staggered, controller, params, [1, 2, 3, 4, 5], SensorConfig(), min_ready=1)
    )
    assert sorted(o.seed for o in outs) == [1, 2, 3, 4, 5]
    by_seed = {o.seed: o for o in outs}
    for o in ref:
        assert len(o.ticks["tick"]) == lengths[o.seed]
        np.testing.assert_array_equal(by_seed[o.seed].ticks["tick"], o.ticks["tick"])
        np.testing.assert_array_equal(by_seed[o.seed].ticks["action"], o.ticks["action"])
        np.testing.assert_array_equal(by_seed[o.seed].ticks["observed_ns"], o.ticks["observed_ns"])
        assert by_seed[o.seed].metrics == o.metrics
    assert staggered.calls > lockstep.calls  # rows really were in flight


def test_wiring_for__the_junction_wiring_is_a_wiring():
    wiring = wiring_for(FakePool(2, {1: 3}), *make("rule_based"), SensorConfig())
    assert isinstance(wiring, Wiring) and wiring.lights == 1
    assert wiring.no_commands(2).shape == (2, 1)  # one light: the pool's (B, L) codes


def test_stream_runs__rejects_duplicate_seeds():
    with pytest.raises(ValueError, match="duplicates"):
        list(
            stream_runs(
                FakePool(2, {1: 3}),
                *make("rule_based"),
                [1, 1],
                SensorConfig(),
            )
        )
