"""The controller interface, and controllers built by name through the registry."""

import dataclasses

import pytest

from traffic_control import registry
from traffic_control.controller import Controller, EmptyTrace
from traffic_control.registry import Registration


@pytest.mark.parametrize(
    ("name", "policy"),
    [
        ("rule_based", "on_switch"),
        ("rule_based_fixed", "every_tick"),
        ("aif_reference", "every_tick"),
        ("aif", "every_tick"),
    ],
)
def test_make__builtins_declare_light_policy(name, policy):
    controller, _ = registry.make(name)
    assert controller.name == name
    assert controller.light_policy == policy == registry.registration(name).light_policy
    assert controller.initial_action == 1  # EW green at t = 0 (SPEC 5, 6.2)


def test_make__unknown_name_lists_known():
    with pytest.raises(KeyError, match=r"unknown controller 'nope'.*rule_based"):
        registry.make("nope")


def test_make__unknown_option_raises():
    with pytest.raises(ValueError, match=r"aif_reference: .*horizon_typo"):
        registry.make("aif_reference", horizon_typo=3)


def test_controller__rejects_bad_light_policy():
    with pytest.raises(ValueError, match="light_policy"):
        Controller("x", "sometimes", lambda p: p, lambda p, s, o, k: (s, 0, EmptyTrace()))


def make_mine():
    return Controller("mine", "every_tick", lambda p: p, lambda p, s, o, k: (s, 0, None))


def default_params():
    return None


def test_register__custom_constructor():
    registry.register(Registration("mine_test", f"{__name__}:make_mine", light_policy="on_switch"))
    try:
        controller, params = registry.make("mine_test")
        assert (controller.name, controller.light_policy) == ("mine_test", "on_switch")
        assert params is None
    finally:
        registry._REGISTRY.pop("mine_test")


def test_controller__is_frozen():
    controller, _ = registry.make("rule_based")
    with pytest.raises(dataclasses.FrozenInstanceError):
        controller.name = "other"
