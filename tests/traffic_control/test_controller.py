"""The controller interface and registry."""

import dataclasses

import pytest

from traffic_control.controller import (
    CONTROLLERS,
    Controller,
    EmptyTrace,
    get_controller,
    register_controller,
)


@pytest.mark.parametrize(
    ("name", "policy"),
    [
        ("rule_based", "on_switch"),
        ("rule_based_fixed", "every_tick"),
        ("aif_reference", "every_tick"),
        ("aif", "every_tick"),
    ],
)
def test_get_controller__builtins_declare_light_policy(name, policy):
    controller = get_controller(name)
    assert controller.name == name
    assert controller.light_policy == policy
    assert controller.initial_action == 1  # EW green at t = 0 (SPEC 5, 6.2)


def test_get_controller__unknown_name_lists_known():
    with pytest.raises(KeyError, match=r"unknown controller 'nope'.*rule_based"):
        get_controller("nope")


def test_get_controller__unknown_option_raises():
    with pytest.raises(ValueError, match=r"aif_reference: .*horizon_typo"):
        get_controller("aif_reference", horizon_typo=3)


def test_controller__rejects_bad_light_policy():
    with pytest.raises(ValueError, match="light_policy"):
        Controller("x", "sometimes", lambda p: p, lambda p, s, o, k: (s, 0, EmptyTrace()))


def test_register_controller__custom_constructor():
    def make():
        return Controller("mine", "every_tick", lambda p: p, lambda p, s, o, k: (s, 0, None))

    register_controller("mine_test", make)
    try:
        assert get_controller("mine_test").name == "mine"
    finally:
        del CONTROLLERS["mine_test"]


def test_controller__is_frozen():
    controller = get_controller("rule_based")
    with pytest.raises(dataclasses.FrozenInstanceError):
        controller.name = "other"
