"""`python -m benchmarks.replay_traces`: exit status, output format, malformed files."""

import pytest

from benchmarks import replay_traces


@pytest.fixture(scope="module")
def small_trace(reference_dir, tmp_path_factory):
    """The first two seeds of the published S2 traces."""
    lines = (reference_dir / "published" / "traces_aif_s2.csv").read_text().splitlines()
    keep = [lines[0]] + [ln for ln in lines[1:] if int(ln.split(",")[2]) <= 2]
    path = tmp_path_factory.mktemp("traces") / "s2_two_seeds.csv"
    path.write_text("\n".join(keep) + "\n")
    return path


def _lines(path):
    return path.read_text().splitlines()


def _write(tmp_path, lines):
    path = tmp_path / "t.csv"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_main__published_seeds_replay_with_zero_mismatches(small_trace, capsys):
    assert replay_traces.main([str(small_trace)]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0].startswith("scenario 2 seed 1: ") and out[0].endswith(" 0 mismatches")
    assert out[1].startswith("scenario 2 seed 2: ")
    n = sum(1 for _ in _lines(small_trace)) - 1
    assert out[-1] == f"mismatches: 0 of {n} ticks"


def test_main__tampered_phase_is_counted_and_fails(small_trace, tmp_path, capsys):
    lines = _lines(small_trace)
    header = lines[0].split(",")
    col = header.index("phase")
    row = lines[5].split(",")
    row[col] = "0" if row[col] == "2" else "2"
    lines[5] = ",".join(row)
    assert replay_traces.main([str(_write(tmp_path, lines))]) == 1
    out = capsys.readouterr().out.splitlines()
    assert "1 mismatches (first at t = 50 s, row 5)" in out[0]
    assert out[-1].startswith("mismatches: 1 of ")


def test_main__rule_based_controller_runs(small_trace, capsys):
    # the rule-based controller decides differently from AIF: mismatches, exit 1.
    assert replay_traces.main([str(small_trace), "--controller", "rule_based"]) == 1
    last = capsys.readouterr().out.splitlines()[-1]
    assert last.startswith("mismatches: ") and not last.startswith("mismatches: 0 ")


def test_main__missing_column(small_trace, tmp_path, capsys):
    lines = [ln.rsplit(",", 1)[0] for ln in _lines(small_trace)[:5]]  # drops idle_time_EW
    assert replay_traces.main([str(_write(tmp_path, lines))]) == 2
    assert "missing column(s) idle_time_EW" in capsys.readouterr().err


def test_main__non_numeric_value_names_row(small_trace, tmp_path, capsys):
    lines = _lines(small_trace)[:6]
    row = lines[3].split(",")
    row[8] = "three"  # observed_NS
    lines[3] = ",".join(row)
    assert replay_traces.main([str(_write(tmp_path, lines))]) == 2
    err = capsys.readouterr().err
    assert "row 3" in err and "observed_NS" in err and "'three'" in err


def test_main__ticks_out_of_order_names_row(small_trace, tmp_path, capsys):
    lines = _lines(small_trace)[:6]
    lines[3], lines[4] = lines[4], lines[3]
    assert replay_traces.main([str(_write(tmp_path, lines))]) == 2
    err = capsys.readouterr().err
    assert "row 4" in err and "out of order" in err


def test_main__bad_phase_code(small_trace, tmp_path, capsys):
    lines = _lines(small_trace)[:4]
    row = lines[2].split(",")
    row[12] = "1"
    lines[2] = ",".join(row)
    assert replay_traces.main([str(_write(tmp_path, lines))]) == 2
    assert "row 2" in capsys.readouterr().err


def test_main__missing_file(tmp_path, capsys):
    assert replay_traces.main([str(tmp_path / "nope.csv")]) == 2
    assert "not found" in capsys.readouterr().err
