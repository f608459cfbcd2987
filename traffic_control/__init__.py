"""The paper's traffic-signal instance of the aifjax core (SPEC sections 3, 5, 6).

Public API (controllers are resolved lazily by name through `get_controller`):

- `types`: Measurement, Observation, action constants, LightPolicy.
- `controller`: Controller, get_controller, register_controller, CONTROLLERS.
- `model`: TrafficModel, ModelSpec, model_from_dict (validated from a parsed model file).
- `sensor`: SensorConfig, observe, tick_key (SPEC 3).
- `rule_based`, `aif_reference`, `aif`: the controllers of SPEC 5, 6.2, 6.3; `replay`: a scan of
  recorded observations through any controller; `fit`: the likelihood from labelled ticks.
"""

from traffic_control.controller import (
    CONTROLLERS,
    Controller,
    EmptyTrace,
    get_controller,
    register_controller,
)
from traffic_control.model import ModelSpec, TrafficModel, model_from_dict
from traffic_control.replay import replay
from traffic_control.sensor import SensorConfig, observe, tick_key
from traffic_control.types import (
    ACTION_EW_GREEN,
    ACTION_NS_GREEN,
    EW,
    NS,
    NUM_ACTIONS,
    LightPolicy,
    Measurement,
    Observation,
)

__all__ = [
    "ACTION_EW_GREEN",
    "ACTION_NS_GREEN",
    "CONTROLLERS",
    "EW",
    "NS",
    "NUM_ACTIONS",
    "Controller",
    "EmptyTrace",
    "LightPolicy",
    "Measurement",
    "ModelSpec",
    "Observation",
    "SensorConfig",
    "TrafficModel",
    "get_controller",
    "model_from_dict",
    "observe",
    "register_controller",
    "replay",
    "tick_key",
]
