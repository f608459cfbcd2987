"""THE fidelity check: replay the published AIF decisions open-loop through the pool.

The logged `phase` column of ../shared/reference/published/traces_aif_s{1,2}.csv (every_tick policy:
setPhase at every decision) is fed to a pool run of the reference network with the same seed; the
measured columns must equal the logged ones at every tick and the run must have as many ticks as
the published summary says.
"""

import csv

import numpy as np
import pytest

from sumo_bridge import SumoPool, load_scenario

SEEDS = (1, 2)  # 363 and 364 ticks: rows of different lengths in one batch


def _published(reference_dir, scenario=1):
    rows: dict[int, list[dict]] = {s: [] for s in SEEDS}
    with open(reference_dir / "published" / f"traces_aif_s{scenario}.csv") as f:
        for r in csv.DictReader(f):
            if int(r["seed"]) in rows:
                rows[int(r["seed"])].append(r)
    with open(reference_dir / "published" / "summary_aif.csv") as f:
        n_ticks = {
            int(r["seed"]): int(r["n_ticks"])
            for r in csv.DictReader(f)
            if r["scenario"] == str(scenario) and int(r["seed"]) in rows
        }
    return rows, n_ticks


def _replay(scenario, rows, measure_mode):
    recorded = {s: [] for s in SEEDS}
    masks_ok = True
    with SumoPool(scenario, workers=2, timeout_s=60, measure_mode=measure_mode) as pool:
        batch = pool.start(list(SEEDS))
        k = 0
        while not batch.done.all():
            masks_ok &= batch.count.shape == (2, 1, 2) and not (batch.valid & batch.done).any()
            phases = np.full((2, 1), -1, dtype=np.int32)
            for i, s in enumerate(SEEDS):
                if batch.valid[i]:
                    recorded[s].append({f: np.copy(getattr(batch, f)[i]) for f in batch._fields})
                    phases[i, 0] = int(rows[s][k]["phase"]) if k < len(rows[s]) else -1
            batch = pool.tick(phases)
            k += 1
        summaries = pool.summaries()
    return recorded, summaries, masks_ok


@pytest.mark.slow
@pytest.mark.parametrize(("scenario", "measure_mode"), [(1, "edge"), (1, "ordered"), (2, "edge")])
def test_replay__published_aif_trace_reproduced(reference_dir, scenario, measure_mode):
    # S2 adds occlusion only, a sensor effect: the SUMO side is the same as in S1
    rows, n_ticks = _published(reference_dir, scenario)
    sc = load_scenario("reference", f"S{scenario}")
    recorded, summaries, masks_ok = _replay(sc, rows, measure_mode)
    assert masks_ok
    for s, summary in zip(SEEDS, summaries, strict=True):
        pub, ours = rows[s], recorded[s]
        assert len(ours) == len(pub) == n_ticks[s] == summary.n_ticks
        assert summary.sumo_version == "1.25.0" and not summary.truncated
        assert [float(r["ttime"]) for r in pub] == [float(o["time"]) for o in ours]
        exact = {
            "vehicles_NS": ("count", 0),
            "vehicles_EW": ("count", 1),
            "bus_count_NS": ("bus", 0),
            "bus_count_EW": ("bus", 1),
            "idle_time_NS": ("idle", 0),
            "idle_time_EW": ("idle", 1),
        }
        for col, (field, d) in exact.items():
            assert [float(r[col]) for r in pub] == [float(o[field][0, d]) for o in ours], col
        for col, d in (("North_CO2", 0), ("East_CO2", 1)):
            # per-vehicle CO2 already differs from the published values by a few ulps (another
            # machine's libm); any summation order reproduces them to ~3e-11 mg/s
            ours_co2 = [float(o["co2"][0, d]) for o in ours]
            pub_co2 = [float(r[col]) for r in pub]
            np.testing.assert_allclose(ours_co2, pub_co2, rtol=0, atol=1e-9)
        # the phase shown is the one set at the previous tick (setPhase restarts the green)
        shown = [int(o["phase"][0]) for o in ours[1:]]
        assert shown == [int(r["phase"]) for r in pub[:-1]]
        truth = summary.truth
        assert truth["arrived"] == truth["loaded"] == 1859
        assert truth["waiting_at_end"] == 0 and truth["running_at_end"] == 0
        assert truth["co2_integrated_mg"] > 0 and truth["tripinfo_time_loss_mean"] > 0
        # no jam teleports (time-to-teleport -1); seed 2 has one collision, teleported by SUMO
        assert truth["teleports_jam"] == 0 and truth["teleports"] == truth["collisions"]
