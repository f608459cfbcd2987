"""Sweep protocols: controllers restricted to some maps (``only_maps``)."""

import pytest

from closedloop.protocol import SweepConfigError, load_sweep
from closedloop.setup import cells, skipped, validate


def test_only_maps__restricts_a_controllers_cells_and_says_where():
    cfg = load_sweep("resco_quick").replace(
        maps=("cologne1", "ingolstadt1"),
        controllers=("max_pressure", "greedy"),
        only_maps={"greedy": ("cologne1",)},
    )
    assert [(m, c) for m, _, c in cells(cfg)] == [
        ("cologne1", "max_pressure"),
        ("cologne1", "greedy"),
        ("ingolstadt1", "max_pressure"),
    ]
    assert skipped(cfg) == {"greedy": ("ingolstadt1",)}
    assert set(validate(cfg)) == set(cells(cfg))


def test_only_maps__no_cell_left_is_a_clear_error():
    cfg = load_sweep("resco_quick").replace(
        maps=("ingolstadt1",), controllers=("greedy",), only_maps={"greedy": ("cologne1",)}
    )
    with pytest.raises(SweepConfigError, match="nothing to run: greedy"):
        validate(cfg)


def test_only_maps__bad_shape_names_the_field():
    with pytest.raises(SweepConfigError, match="only_maps"):
        load_sweep("resco_quick").replace(only_maps={"greedy": "cologne1"})
