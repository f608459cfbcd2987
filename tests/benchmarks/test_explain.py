"""`python -m benchmarks.explain`: one decision, in words."""

import re

import numpy as np
import pytest

from benchmarks import explain
from closedloop.explain import attribute


@pytest.fixture(scope="module")
def small_trace(reference_dir, tmp_path_factory):
    lines = (reference_dir / "published" / "traces_aif_s1.csv").read_text().splitlines()
    keep = [lines[0]] + [ln for ln in lines[1:] if int(ln.split(",")[2]) == 3]
    path = tmp_path_factory.mktemp("traces") / "s1_seed3.csv"
    path.write_text("\n".join(keep) + "\n")
    return path


def _trace(pv, ev, lam=0.5):
    return {"pv": np.asarray(pv, float), "ev": np.asarray(ev, float), "lam": np.asarray(lam)}


@pytest.mark.parametrize(
    ("pv", "ev", "who"),
    [
        ((1.0, 0.0), (0.0, 0.5), "pragmatic value (it outweighs"),  # dPV -1, dEV +0.25
        ((0.1, 0.0), (0.0, 1.0), "epistemic value (it outweighs"),  # dPV -0.1, dEV +0.5: EW
        ((1.0, 0.0), (1.0, 0.0), "both agree; pragmatic value contributes more"),
        ((0.1, 0.0), (1.0, 0.0), "both agree; epistemic value contributes more"),
        ((0.0, 0.0), (0.0, 0.0), "neither"),
    ],
)
def test_attribute__names_the_deciding_component(pv, ev, who):
    text, d_pv, d_ev = attribute(_trace(pv, ev))
    assert text.startswith(who)
    assert d_pv == pytest.approx(-(pv[0] - pv[1]))
    assert d_ev == pytest.approx(-0.5 * (ev[0] - ev[1]))


@pytest.mark.parametrize("controller", ["aif_reference", "aif"])
def test_main__prints_every_stage(small_trace, capsys, controller):
    code = explain.main(
        [str(small_trace), "--seed", "3", "--time", "1500", "--controller", controller]
    )
    assert code == 0
    out = capsys.readouterr().out
    for needle in (
        "posterior",
        "predicted belief",
        "NS green",
        "EW green",
        "decision:",
        "decided by:",
        "G(NS) - G(EW)",
    ):
        assert needle in out
    # the G difference splits exactly into the two printed parts
    m = re.search(
        r"G\(NS\) - G\(EW\) = ([-+.\d]+) = pragmatic ([-+.\d]+) \+ epistemic ([-+.\d]+)", out
    )
    assert m is not None
    total, pv, ev = map(float, m.groups())
    assert total == pytest.approx(pv + ev, abs=2e-5)
    rows = {
        ln.split()[0] + ln.split()[1]: ln.split()
        for ln in out.splitlines()
        if ln.startswith("  NS green ") or ln.startswith("  EW green ")
    }
    g_ns, g_ew = float(rows["NSgreen"][-1]), float(rows["EWgreen"][-1])
    assert total == pytest.approx(g_ns - g_ew, abs=2e-5)
    decided_ns = "decision: NS green" in out
    assert decided_ns == (g_ns <= g_ew)


def test_main__reference_decision_matches_logged_phase(small_trace, capsys):
    for t in ("10", "2500"):
        assert explain.main([str(small_trace), "--seed", "3", "--time", t]) == 0
        assert "(matches)" in capsys.readouterr().out


def test_main__unknown_tick_or_seed(small_trace, capsys):
    assert explain.main([str(small_trace), "--seed", "3", "--time", "1505"]) == 2
    assert "no tick at t = 1505" in capsys.readouterr().err
    assert explain.main([str(small_trace), "--seed", "4", "--time", "10"]) == 2
    assert "no rows for seed 4" in capsys.readouterr().err
