"""The protocol's `days` setting: one fixed day, or a fresh day per run seed (closedloop.setup)."""

import pytest

from closedloop.protocol import load_sweep
from closedloop.setup import map_scenario
from sumo_bridge.config import ConfigError


def test_days__sweeps_default_to_a_fresh_day_per_seed():
    assert load_sweep("quick").days == load_sweep("paper").days == "per_seed"


def test_days__applied_to_the_junction_scenario_or_left_to_it():
    cfg = load_sweep("quick")
    assert map_scenario(cfg, "").demand.days == "per_seed"
    assert map_scenario(cfg.replace(days="fixed"), "").demand.days == "fixed"
    assert map_scenario(cfg.replace(days=None), "").demand.days == "fixed"  # paper.toml's


def test_days__bad_value_and_demandless_scenario_are_named(reference_dir):
    cfg = load_sweep("quick")
    with pytest.raises(ConfigError, match="days"):
        cfg.replace(days="weekly")
    with pytest.raises(ConfigError, match="scenario 'reference' has no \\[demand\\]"):
        map_scenario(cfg.replace(network="reference"), "")
