"""DQN learning curves: the CSV's exact bytes (as the trainer always wrote them), atomic writes,
and a PNG."""

from __future__ import annotations

import os

import numpy as np
import pandas as pd

from closedloop.curves import CURVE_FIELDS, write_curve_csv, write_curve_png

ROWS = [
    {"episode": e, "seed": 42000 + e, "epsilon": 0.05, "reward": -1.5 * e, "cum_idle": 10.0 * e,
     "n_ticks": 360, "loss": 0.25, "updates": 100 * e, "wall_s": 1.0 + e}
    for e in range(12)
]  # fmt: skip


def test_write_curve_csv__header_rows_crlf_and_no_temp_left(tmp_path):
    path = tmp_path / "sub" / "curve.csv"
    write_curve_csv(path, ROWS[:1])
    write_curve_csv(path, ROWS[:2])
    assert path.read_bytes() == (
        b"episode,seed,epsilon,reward,cum_idle,n_ticks,loss,updates,wall_s\r\n"
        b"0,42000,0.05,-0.0,0.0,360,0.25,0,1.0\r\n"
        b"1,42001,0.05,-1.5,10.0,360,0.25,100,2.0\r\n"
    )
    assert list(CURVE_FIELDS) == path.read_text().splitlines()[0].split(",")
    assert [p.name for p in path.parent.iterdir()] == ["curve.csv"]
    assert oct(os.stat(path).st_mode & 0o777) == "0o644"


def test_write_curve_png__a_png_and_no_temp_left(tmp_path):
    path = tmp_path / "curve.png"
    write_curve_png(path, ROWS, "DQN training, paper/S1")
    assert path.read_bytes()[:4] == b"\x89PNG"
    assert [p.name for p in tmp_path.iterdir()] == ["curve.png"]


def _ticks(lengths, value=1.0, controller="c"):
    """One row per decision (t = 10, 20, ...) per seed, `value` * seed each tick."""
    return pd.DataFrame(
        [
            {"scenario": 4, "controller": controller, "seed": seed, "time": 10.0 * (k + 1),
             "v": value * seed}
            for seed, n in lengths.items()
            for k in range(n)
        ]
    )  # fmt: skip


def test_cumulative_curves__ended_runs_carry_their_total_to_the_common_end():
    from closedloop.figures import cumulative_curves

    curves = cumulative_curves(_ticks({1: 3, 2: 5}), "v")  # seed 1 ends at t = 30, seed 2 at 50
    assert curves["time"].tolist() == [10.0, 20.0, 30.0, 40.0, 50.0]
    # brute force: seed 1 totals 1 * 3 from t = 30 on; seed 2 adds 2 per tick
    seed1 = np.array([1, 2, 3, 3, 3.0])
    seed2 = np.array([2, 4, 6, 8, 10.0])
    np.testing.assert_allclose(curves["mean"], (seed1 + seed2) / 2)
    np.testing.assert_allclose(curves["std"], np.std([seed1, seed2], axis=0, ddof=1))
    assert curves["n"].tolist() == [2] * 5


def test_cumulative_curves__mean_of_nonnegative_values_never_drops():
    from closedloop.figures import cumulative_curves

    rng = np.random.default_rng(0)
    lengths = {seed: int(n) for seed, n in enumerate(rng.integers(360, 370, size=20))}
    ticks = _ticks(lengths).assign(v=rng.exponential(size=sum(lengths.values())))
    # the runs that end first are the busiest: averaging only the runs still going, the mean
    # would fall at each end
    ticks["v"] *= 1 + 9 * (ticks.groupby("seed")["time"].transform("max") < 3650)
    for _, g in cumulative_curves(ticks, "v").groupby("controller"):
        assert (np.diff(g["mean"].to_numpy()) >= 0).all()


def test_figure_cumulative__plots_the_carried_mean(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from closedloop.figures import CAPTIONS, figure_cumulative

    ticks = _ticks({1: 2, 2: 4}).assign(v=lambda d: 20.0 / d.seed**2)  # 20 and 5 per tick
    fig, ax = plt.subplots()
    figure_cumulative(ticks, 4, "v", "cumulative v", ax)
    y = ax.lines[0].get_ydata()
    plt.close(fig)
    # seed 1 holds 40 after t = 20; averaging the runs still going gives 12.5, 25, 15, 20
    np.testing.assert_allclose(y, [12.5, 25.0, 27.5, 30.0])
    assert "carried forward" in CAPTIONS["fig_s4_cumulative_idle.png"]
