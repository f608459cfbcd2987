"""The paper's traffic-signal instance of the aifjax core (SPEC sections 3, 5, 6).

Public API (controllers are built by name through `traffic_control.registry.make`):

- `types`: Measurement, Observation, action constants, LightPolicy.
- `controller`: Controller, EmptyTrace; `registry`: make, register, Registration, names.
- `model`: TrafficModel, ModelSpec, model_from_dict (validated from a parsed model file).
- `sensor`: SensorConfig, observe, tick_key (SPEC 3).
- `rule_based`, `aif_reference`, `aif`: the controllers of SPEC 5, 6.2, 6.3; `replay`: a scan of
  recorded observations through any controller; `fit`: the likelihood from labelled ticks.
"""

from sumo_bridge.extra import require_extra

require_extra("traffic_control", ("msgspec", "flax", "optax", "tomli_w"))

from traffic_control.controller import Controller, EmptyTrace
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
    "model_from_dict",
    "observe",
    "replay",
    "tick_key",
]
