"""benchmarks.pymdp_examples: aifjax and pymdp 1.0 agree on the T-maze and the grid world."""

from benchmarks import pymdp_examples as bench
from perf import pymdp_examples as pe


def test_examples__agree_with_pymdp_to_1e5(capsys):
    assert bench.main(["--steps", "6", "--only", "tmaze", "grid_world"]) == 0
    last = capsys.readouterr().out.strip().splitlines()[-1]
    assert last.startswith("max difference vs pymdp: ")
    assert float(last.rsplit(" ", 1)[1]) <= 1e-5


def test_examples__learning_moves_the_parameters():
    ex = pe.grid_world(steps=5)
    ours = pe.run_aifjax(ex)
    assert abs(ours["pB"][-1][0] - ex.pB[0]).max() >= 1.0  # counts were added
    ex = pe.tmaze(steps=3)
    ours = pe.run_aifjax(ex)
    assert abs(ours["pA"][-1][1] - ex.pA[1]).max() >= 1.0
