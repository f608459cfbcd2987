"""DQN learning curves: the CSV's exact bytes (as the trainer always wrote them), atomic writes,
and a PNG."""

from __future__ import annotations

import os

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
