"""The driver on a network scenario against a fake pool (the driver's logic only): every light of
every row decided in one call, per-light commands by light policy, RESCO metrics per run."""

from types import SimpleNamespace

import numpy as np
import pytest

from closedloop.driver import Wiring, run_chunk, wiring_for
from sumo_bridge import RunSummary, TickBatch
from sumo_bridge.signals import LightPlan
from traffic_control.network import plan_arrays
from traffic_control.registry import make
from traffic_control.sensor import SensorConfig

L, N, K = 2, 3, 1


def _light(tls, greens, inbound):
    inbound = np.asarray(inbound)
    p = len(greens)
    return LightPlan(tls, greens, ((-1,) * p,) * p, (), ("a", "b", "c")[: inbound.shape[1]],
                     inbound, (), (), np.zeros((p, 0), int), np.ones(p, bool))  # fmt: skip


class FakeNetPool:
    """Two lights; light 0's lane 2 has a long queue, light 1's lane 0. Seed s runs lengths[s]."""

    def __init__(self, workers, lengths):
        self.workers, self.lengths = workers, lengths
        self.plans = (
            _light("x", ("GGr", "rrG"), [[1, 1, 0], [0, 0, 1]]),
            _light("y", ("Gr", "rG", "GG"), [[1, 0, 0], [0, 1, 0], [1, 1, 0]]),
        )
        self.scenario = SimpleNamespace(disturbances=SimpleNamespace(occlusion=False, noise=False))
        self.sent = []

    def _batch(self):
        w = self.workers
        z = np.zeros((w, L, N), np.int32)
        b = TickBatch(
            time=np.zeros(w), done=np.ones(w, bool), valid=np.zeros(w, bool),
            tick=np.zeros(w, np.int32), weather=np.zeros(w, bool), pending=np.zeros(w, np.int32),
            phase=np.zeros((w, L), np.int32), count=z.copy(), halting=z.copy(), queue=z.copy(),
            approach=z.copy(), bus=z.copy(), heavy=z.copy(), wait=z.astype(float),
            speed=z.astype(float), co2=z.astype(float), idle=z.astype(float),
            out_queue=np.zeros((w, L, K), np.int32),
        )  # fmt: skip
        for r, (seed, t) in self.rows.items():
            done = t > self.lengths[seed]
            b.done[r], b.valid[r] = done, not done
            b.tick[r] = min(t, self.lengths[seed])
            b.queue[r, 0, 2], b.queue[r, 1, 0] = 7, 5
            b.count[r] = b.queue[r]
            b.idle[r] = 1.0
            b.phase[r] = self.shown.get(r, 0)
        return b

    def start(self, seeds, batch_size, light_policy, detection_m):
        self.options = (light_policy, detection_m)
        self.rows = {r: (s, 1) for r, s in enumerate(seeds)}
        self.shown = {}
        return self._batch()

    def launch(self, row, seed, **light):
        self.rows[row] = (seed, 0)

    def tick(self, commands, min_ready=None):
        self.sent.append(np.asarray(commands).copy())
        for r, (s, t) in self.rows.items():
            self.rows[r] = (s, t + 1)
            self.shown[r] = np.where(commands[r] >= 0, commands[r], self.shown.get(r, 0))
        return self._batch()

    def result(self, row):
        s = self.rows[row][0]
        truth = {"delay_mean": 10.0 + s, "trip_time_mean": 60.0, "waiting_time_mean": 5.0,
                 "throughput": 100.0}  # fmt: skip
        return RunSummary("fake", s, "1.25.0", self.lengths[s], 0.0, False, truth=truth)


def test_network_driver__every_light_decided_and_commanded_per_light():
    pool = FakeNetPool(workers=2, lengths={1: 4, 2: 6})
    controller, params = make("max_pressure", plans=plan_arrays(pool.plans))
    outs = run_chunk(pool, controller, params, [1, 2], SensorConfig())
    assert pool.options == ("every_tick", 200.0)
    # light 0: action 1 serves lane 2 (queue 7); light 1: actions 0 and 2 tie at 5, the first wins
    np.testing.assert_array_equal(pool.sent[0], [[1, 0], [1, 0]])
    out = outs[1]
    assert len(out.ticks["tick"]) == 6
    np.testing.assert_array_equal(out.ticks["action_0"], 1)
    np.testing.assert_array_equal(out.ticks["action_1"], 0)
    assert out.metrics["delay_mean"] == 12.0 and out.metrics["n_lights"] == 2
    assert out.metrics["switches"] == 1  # light 0 goes from green 0 to 1 once
    assert out.metrics["cum_idle"] == 6 * L * N * 1.0
    assert out.ticks["queue_0"][0] == 7 and out.ticks["observed_1"][0] == 5


def test_wiring_for__the_network_wiring_is_a_wiring():
    pool = FakeNetPool(workers=2, lengths={1: 1})
    controller, params = make("max_pressure", plans=plan_arrays(pool.plans))
    wiring = wiring_for(pool, controller, params, SensorConfig())
    assert isinstance(wiring, Wiring) and wiring.lights == L
    assert wiring.no_commands(2).shape == (2, L)


def test_network_driver__fixed_time_leaves_the_programs_and_greedy_sees_50_m():
    pool = FakeNetPool(workers=1, lengths={1: 3})
    controller, params = make("fixed_time", plans=plan_arrays(pool.plans))
    run_chunk(pool, controller, params, [1], SensorConfig())
    assert pool.options[0] == "program" and all((c == -1).all() for c in pool.sent)
    controller, params = make("greedy", plans=plan_arrays(pool.plans))
    run_chunk(pool, controller, params, [1], SensorConfig())
    assert pool.options == ("every_tick", 50.0)


@pytest.mark.parametrize("name", ["rule_based", "random"])
def test_network_driver__rule_based_and_random_decide_valid_actions(name):
    pool = FakeNetPool(workers=2, lengths={1: 5, 2: 5})
    controller, params = make(name, plans=plan_arrays(pool.plans))
    outs = run_chunk(pool, controller, params, [1, 2], SensorConfig())
    for out in outs:
        assert set(out.ticks["action_0"]) <= {0, 1} and set(out.ticks["action_1"]) <= {0, 1, 2}


def test_make__network_only_and_junction_only_names_are_refused_clearly():
    with pytest.raises(ValueError, match="decides network lights"):
        make("max_pressure")
    pool = FakeNetPool(1, {1: 1})
    with pytest.raises(ValueError, match="has no network version"):
        make("aif_reference", plans=plan_arrays(pool.plans))
