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


def test_validate__each_map_loaded_once_and_no_fit_then_fit_and_resolve(monkeypatch, tmp_path):
    from closedloop import netfit, setup
    from tests.closedloop.test_netfit import _fake_ticks

    loads, calls = [], []
    real = setup.load_scenario
    monkeypatch.setattr(setup, "load_scenario", lambda *a: loads.append(a) or real(*a))
    monkeypatch.setattr(netfit, "CACHE_DIR", tmp_path)  # no fitted model cached
    monkeypatch.setattr(netfit, "record_ticks", lambda *a: pytest.fail("validate ran SUMO"))
    cfg = load_sweep("resco_quick").replace(
        maps=("cologne1", "cologne3"), scenarios=(0, 4), controllers=("max_pressure", "aif_net")
    )
    specs = setup.validate(cfg)
    assert len(loads) == 2 and list(specs) == cells(cfg)
    fits = {s.key: s.fit for s in specs.values() if s.fit is not None}
    assert fits[("cologne1", 0, "aif_net")] == fits[("cologne1", 4, "aif_net")]  # S0 data
    assert len(set(fits.values())) == 2
    assert all(p.parent == tmp_path and not p.exists() for p in fits.values())
    assert len({s.hash for s in specs.values()}) == len(specs)
    # the fit is its own step; then one resolved cell each, sharing a controller per map
    monkeypatch.setattr(netfit, "record_ticks", lambda *a: _fake_ticks(*a, calls))
    assert sorted(setup.fit_missing(specs.values())) == sorted(set(fits.values()))
    assert len(calls) == 2 and setup.fit_missing(specs.values()) == []
    resolved = setup.resolve(specs)
    assert [c.hash for c in resolved.values()] == [s.hash for s in specs.values()]
    a, b = resolved[("cologne1", 0, "aif_net")], resolved[("cologne1", 4, "aif_net")]
    assert a.controller is b.controller and a.scenario.disturbances.name == "S0"
    assert len(loads) == 2
