"""sumo_bridge.env in sumo-rl mode: equal to sumo-rl 1.4.5 (run in a subprocess on libsumo) in
observations and all four rewards at every step, same files, seed and actions (whole episodes
with sumo-rl's defaults are `python -m benchmarks.env_equality`); sumo-rl's phase building; its
mode's errors."""

import pytest

from perf.env_equality import compare, map_kwargs
from sumo_bridge.env import EnvError, parallel_env
from sumo_bridge.layouts import sumo_rl_greens, sumo_rl_yellows, yellow_index


def test_sumo_rl_mode__equals_sumo_rl_on_cologne8():
    # eight lights (one waiting-time book over all), other timing than sumo-rl's defaults, and
    # the built reward not the default one; all four rewards are compared at every step
    r = compare("cologne8", steps=40, reward="pressure", seed=3, action_seed=1, delta_time=7,
                yellow_time=3, min_green=10)  # fmt: skip
    assert r.steps == 40 and r.agents == 8
    assert r.worst <= 1e-6, r


def test_sumo_rl_phases__greens_and_pair_yellows_as_sumo_rl_builds_them():
    program = ["GGrr", "yyrr", "rrGG", "rryy", "rrrr", "GGrr"]
    greens = sumo_rl_greens(program)
    assert greens == ["GGrr", "rrGG", "GGrr"]  # no yellow, no all-red, duplicates kept
    yellows = sumo_rl_yellows(greens)
    assert len(yellows) == 6
    assert yellows[yellow_index(0, 1, 3)] == "yyrr"
    assert yellows[yellow_index(1, 0, 3)] == "rryy"
    assert yellows[yellow_index(0, 2, 3)] == "GGrr"  # made even when no link changes


def test_sumo_rl_mode__rejects_resco_only_functions():
    kwargs = map_kwargs("single-intersection")
    with pytest.raises(EnvError, match="'drq' needs RESCO's measures"):
        parallel_env(**kwargs, observation_fn="drq")
    with pytest.raises(EnvError, match="must be longer than yellow_time"):
        parallel_env(**kwargs, delta_time=2, yellow_time=2)
    with pytest.raises(EnvError, match="render_mode"):
        parallel_env(**kwargs, render_mode="human")
