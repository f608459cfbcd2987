"""The network worker path on real SUMO: every RESCO map's shapes, RESCO's yellow and timing,
lights left to their programs, RESCO's wait bookkeeping, the trip metrics against
sumo_bridge.delay, streaming, supervision and the benchmark floors. Runs are a few hundred
simulated seconds (`end = begin + seconds`)."""

import os
import xml.etree.ElementTree as ET

import msgspec
import numpy as np
import pytest

from sumo_bridge import TickBatch, load_scenario, run_batch, signal_plans, user_network
from sumo_bridge.delay import read_schedule, read_tripinfo, resco_metrics
from sumo_bridge.floors import bare_runs, echo_runs, relay_runs
from sumo_bridge.measure import WaitBook
from sumo_bridge.netscenario import net_lights

MAPS = ("cologne1", "cologne3", "cologne8", "ingolstadt1", "ingolstadt7", "ingolstadt21",
        "grid4x4", "arterial4x4")  # fmt: skip
LANE_INT = ("count", "halting", "queue", "approach", "bus", "heavy")
LANE_FLOAT = ("wait", "speed", "co2", "idle")
pytestmark = pytest.mark.usefixtures("no_orphans")


def short(scenario, seconds: float, **simulation):
    """`scenario` (a RESCO map's name or a Scenario) ending `seconds` after its begin."""
    sc = load_scenario(f"resco/{scenario}") if isinstance(scenario, str) else scenario
    sim = msgspec.structs.replace(sc.simulation, end=sc.simulation.begin + seconds, **simulation)
    return msgspec.structs.replace(sc, simulation=sim)


def cycling(plans):
    """A policy: light l shows green (tick + l) mod P_l (every light switches every tick)."""
    greens = np.array([len(p.greens) for p in plans])

    def policy(batch: TickBatch) -> np.ndarray:
        return ((batch.tick[:, None] + np.arange(len(plans))) % greens).astype(np.int32)

    return policy


def _tls_states(tmp_path, tls_ids):
    """An additional file that makes SUMO write each light's state every step, and its reader:
    {tls: [(time, state), ...]}."""
    out = tmp_path / "tls.xml"
    events = "".join(
        f'<timedEvent type="SaveTLSStates" source="{t}" dest="{out}"/>' for t in tls_ids
    )
    add = tmp_path / "tls.add.xml"
    add.write_text(f"<additional>{events}</additional>")

    def read():
        states: dict[str, list] = {t: [] for t in tls_ids}
        for el in ET.parse(out).getroot().iter("tlsState"):
            states[el.get("id")].append((float(el.get("time")), el.get("state")))
        return states

    return ("--additional-files", str(add)), read


def test_every_map__starts_and_ticks_with_padded_shapes(shared_pool):
    with shared_pool(short("cologne1", 30), workers=1, max_ticks=3) as pool:
        for name in MAPS:
            sc = short(name, 30)
            pool.set_scenario(sc)
            plans = pool.plans
            assert plans == signal_plans(sc)
            L, N = len(plans), max(len(p.lanes) for p in plans)
            K = max(max(len(p.out_lanes) for p in plans), 1)
            batch = pool.start([1])
            assert isinstance(batch, TickBatch) and batch.valid.all()
            assert batch.time.tolist() == [sc.simulation.begin] and batch.tick.tolist() == [1]
            assert batch.phase.shape == (1, L) and (batch.phase == 0).all()  # green 0 at begin
            for f in LANE_INT:
                assert getattr(batch, f).shape == (1, L, N) and getattr(batch, f).dtype == np.int32
            for f in LANE_FLOAT:
                assert getattr(batch, f).shape == (1, L, N), f
                assert getattr(batch, f).dtype == np.float64
            assert batch.out_queue.shape == (1, L, K) and batch.pending.dtype == np.int32
            last = np.array([[len(p.greens) - 1 for p in plans]], np.int32)
            batch = pool.tick(last)
            assert batch.time.tolist() == [sc.simulation.begin + sc.simulation.decision_interval]
            np.testing.assert_array_equal(batch.phase, last)
            batch = pool.tick(np.full((1, L), -1, np.int32))  # keep
            np.testing.assert_array_equal(batch.phase, last)
            for l, p in enumerate(plans):  # padding past each light's lanes stays zero
                assert not batch.count[0, l, len(p.lanes) :].any()
                assert not batch.idle[0, l, len(p.lanes) :].any()
            assert (batch.queue + batch.approach == batch.count).all()
            assert (batch.halting <= batch.count).all() and (batch.bus <= batch.heavy).all()
            assert pool.tick(last).done.all()
            (summary,) = pool.summaries()
            assert summary.n_ticks == 3 and summary.truncated
            assert set(summary.lights) == {p.tls_id for p in plans}


def test_yellow__shown_for_y_seconds_then_the_green_and_a_direct_switch_waits(
    shared_pool, tmp_path
):
    sc = load_scenario("resco/cologne1")
    (plan,) = signal_plans(sc)
    options, read = _tls_states(tmp_path, [plan.tls_id])
    sc = short(sc, 40, sumo_options=options)
    begin = sc.simulation.begin
    with shared_pool(sc, workers=1) as pool:
        batch = pool.start([1])
        for action in (2, 2, 1, 0):
            batch = pool.tick(np.array([[action]], np.int32))
            assert batch.phase.tolist() == [[action]]
        assert batch.time.tolist() == [begin + 40]
        assert pool.tick(np.array([[0]], np.int32)).done.all()  # the record at `end` is the last
    shown = dict(read()[plan.tls_id])
    yellow = plan.program
    expected = (
        [yellow[plan.yellows[0][2]]] * 3  # a0 -> a2: its yellow for Y = 3 s
        + [plan.greens[2]] * 17  # then a2 until the next change
        + [yellow[plan.yellows[2][1]]] * 3
        + [plan.greens[1]] * 7
        + [plan.greens[1]] * 3  # a1 -> a0 has no yellow: a1 stays for Y s (RESCO.md 2)
        + [plan.greens[0]] * 7
    )
    assert [shown[begin + t] for t in range(40)] == expected


def test_uncontrolled_light__keeps_its_own_program(shared_pool, tmp_path, resco_dir):
    lights = net_lights(str(resco_dir / "cologne3" / "cologne3.net.xml"))
    options, read = _tls_states(tmp_path, sorted(lights))
    protocol = tmp_path / "protocol.toml"
    protocol.write_text(
        "[simulation]\nbegin = 25200\nend = 25400\n"
        f'sumo_options = ["{options[0]}", "{options[1]}"]\n'
        '[signals]\ncontrolled = ["360082"]\ngreens = "resco"\nresco_map = "cologne3"\n'
    )
    d = resco_dir / "cologne3"
    sc = user_network(d / "cologne3.net.xml", d / "cologne3.rou.xml", protocol)
    (plan,) = signal_plans(sc)
    with shared_pool(sc, workers=1) as pool:
        run_batch(sc, [1], cycling(pool.plans), pool=pool)
    states = read()
    assert {s for _, s in states["360082"]} <= set(plan.program)
    for tls in sorted(lights):
        if tls == "360082":
            continue
        phases = lights[tls].phases  # offset 0: the cycle is aligned to t = 0
        ends = np.cumsum([duration for _, duration in phases])
        for t, state in states[tls]:
            assert state == phases[int(np.searchsorted(ends, t % ends[-1], side="right"))][0]


def test_wait_book__resco_paper_code_by_hand():
    book = WaitBook(delta=10.0)
    # first observation: v2 halted 5 s is queued with its SUMO wait; nobody leaves W (no P yet)
    assert (book.wait("v1", 0.0), book.wait("v2", 5.0)) == (0.0, 5.0)
    book.end({"v1", "v2"})
    assert book.W == {"v2": 5.0}
    # v1 now halted: entered from SUMO; v2 gains delta; v3 is new and halted: queued now,
    # then dropped from W because it is newly detected
    assert [book.wait(v, w) for v, w in (("v1", 3.0), ("v2", 1.0), ("v3", 2.0))] == [3, 15, 2]
    book.end({"v1", "v2", "v3"})
    assert book.W == {"v1": 3.0, "v2": 15.0}
    # v3 moving again: not in W, SUMO's wait is 0: it approaches; v1 gains delta even if moving
    assert [book.wait(v, w) for v, w in (("v1", 0.0), ("v3", 0.0))] == [13.0, 0.0]
    book.end({"v1", "v3"})  # v2 left detection: never removed
    assert book.W == {"v1": 13.0, "v2": 15.0}
    # v2 seen again: it is in W (gains delta), then removed as newly detected
    assert book.wait("v2", 0.0) == 25.0
    book.end({"v1", "v2", "v3"})
    assert book.W == {"v1": 13.0}


def test_summary__resco_metrics_equal_sumo_bridge_delay_on_the_same_tripinfo(shared_pool):
    sc = short("cologne1", 300)
    with shared_pool(sc, workers=1, keep_outputs=True) as pool:
        (result,) = run_batch(sc, [3], cycling(pool.plans), pool=pool)
        summary = result.summary
        trips = read_tripinfo(os.path.join(summary.events["outputs"], "tripinfo.xml"))
    expected = resco_metrics(trips, read_schedule(sc.network.route_files), 25200, 25500)
    assert expected["departed"] > 100
    for key, value in expected.items():
        assert summary.truth[key] == value, key
    trace = result.trace
    assert len(trace["time"]) == summary.n_ticks == 31 and summary.end_time == 25500
    (light,) = summary.lights.values()
    assert light["switches"] == summary.truth["switches"] == 30  # every decision switches
    assert np.count_nonzero(np.diff(trace["phase"][:, 0])) == 30
    assert light["cum_idle"] == pytest.approx(trace["idle"].sum())
    assert light["cum_co2"] == pytest.approx(trace["co2"].sum())
    assert (trace["queue"] + trace["approach"] == trace["count"]).all()
    assert trace["queue"].sum() > 0 and (trace["wait"][trace["queue"] == 0] == 0).all()
    np.testing.assert_array_equal(trace["phase_set"][:-1, 0], trace["phase"][1:, 0])


def test_streaming_and_launch__the_same_runs_as_lockstep(shared_pool):
    sc = short("cologne8", 100)
    with shared_pool(sc, workers=2) as pool:
        policy = cycling(pool.plans)
        lockstep = run_batch(sc, [1, 2, 3], policy, pool=pool)
        streamed = run_batch(sc, [1, 2, 3], policy, pool=pool, min_ready=1)
    for a, b in zip(lockstep, streamed, strict=True):
        assert a.summary.n_ticks == 11 and a.summary.end_time == sc.simulation.end
        assert a.summary.truth == b.summary.truth and a.summary.lights == b.summary.lights
        for key, value in a.trace.items():
            np.testing.assert_array_equal(value, b.trace[key], err_msg=key)
    assert lockstep[0].trace["count"].shape == (11, 8, 6)


def test_supervision__a_raise_is_replayed_with_the_greens_sent(shared_pool):
    sc = short("cologne1", 100)
    with shared_pool(sc, workers=1) as pool:
        policy = cycling(pool.plans)
        (clean,) = run_batch(sc, [5], policy, pool=pool)
        (retried,) = run_batch(sc, [5], policy, pool=pool, faults={0: ("raise", 4, 1)})
        assert len(pool.errors) == 1 and "seed 5" in str(pool.errors[0])
    assert retried.summary.retried
    for key, value in clean.trace.items():
        np.testing.assert_array_equal(value, retried.trace[key], err_msg=key)


def test_program_policy__the_floors_run_the_same_traffic(shared_pool):
    sc = short("cologne8", 300)
    with shared_pool(sc, workers=2) as pool:
        bare = bare_runs(pool, [1, 2])
        relayed, beats = relay_runs(pool, [1, 2])
        echoed, records = echo_runs(pool, [1, 2])
        runs = run_batch(sc, [1, 2], cycling(pool.plans), pool=pool, light_policy="program")
    assert bare == relayed == [(300, sc.simulation.end)] * 2
    assert beats == 2 * 30 and records == 2 * 31  # a record at begin, then one per decision
    assert echoed == [r.summary for r in runs]  # the actions were not applied
    phase = runs[0].trace["phase"]
    greens = np.array([len(p.greens) for p in signal_plans(sc)])
    assert ((phase >= -1) & (phase < greens)).all() and (phase == -1).any()
    assert runs[0].summary.truth["switches"] > 0  # the programs cycle


def test_disturbances__weather_window_and_accident_on_the_busiest_approach(shared_pool):
    sc = short("cologne8", 300)
    d = msgspec.structs.replace(
        load_scenario("resco/cologne8", "S4").disturbances,
        weather_start=100.0, weather_end=200.0, accident_arm_time=60.0, accident_duration_s=100.0,
    )  # fmt: skip
    sc = msgspec.structs.replace(sc, disturbances=d)
    with shared_pool(sc, workers=1) as pool:
        (result,) = run_batch(sc, [1], cycling(pool.plans), pool=pool)
    t = result.trace["time"] - sc.simulation.begin
    np.testing.assert_array_equal(result.trace["weather"], (t >= 100) & (t < 200))
    ev = result.summary.events
    assert ev["accident_edge"] and ev["accident_victim"]
    assert 25260 <= ev["accident_stop_time"] < ev["accident_end_time"] <= 25500


def test_pool__network_options_and_actions_are_checked(shared_pool, paper):
    sc = short("cologne1", 30)
    with shared_pool(sc, workers=1) as pool:
        with pytest.raises(ValueError, match="initial_phase and initial_duration"):
            pool.start([1], initial_phase=0)
        with pytest.raises(ValueError, match="light_policy: expected one of"):
            pool.start([1], light_policy="sometimes")
        with pytest.raises(ValueError, match="detection_m: expected > 0"):
            pool.start([1], detection_m=0)
        pool.start([1], detection_m=50.0)
        with pytest.raises(ValueError, match=r"actions: expected \(1, 1\) integers"):
            pool.tick(np.zeros(1, np.int32))
        with pytest.raises(ValueError, match=r"actions\[0, 0\]: expected -1 or a green below 4"):
            pool.tick(np.array([[4]], np.int32))
    with shared_pool(paper, workers=1) as pool:
        assert pool.plans is None
        with pytest.raises(ValueError, match="options of a network scenario"):
            pool.start([1], detection_m=50.0)


def test_runs__depend_on_the_seed_only_not_on_the_worker_history(shared_pool):
    # in one process libsumo can repeat a seed differently after other runs (this sequence does
    # on cologne1); each run has a fresh child of its worker, so a seed gives one run whatever
    # the worker ran before
    sc = load_scenario("resco/cologne1")
    with shared_pool(sc, workers=1) as pool:
        bare_runs(pool, [1])
        first = run_batch(sc, [1], _keep, pool=pool, light_policy="program")[0]
        relay_runs(pool, [1])
        echoed, _ = echo_runs(pool, [1])
        again = run_batch(sc, [1], _keep, pool=pool, light_policy="program")[0]
    assert again.summary == first.summary == echoed[0]
    np.testing.assert_array_equal(again.trace["count"], first.trace["count"])


def _keep(batch: TickBatch) -> np.ndarray:
    return np.full(batch.phase.shape, -1, np.int32)
