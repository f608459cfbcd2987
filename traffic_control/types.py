"""Types shared by the traffic controllers, the sensor channel and the driver.

Direction order everywhere is (NS, EW): index 0 is north-south (secondary road), 1 is east-west
(main road). Actions are indices, 0 = NS green, 1 = EW green; the bridge maps them to the SUMO phase
indices of the scenario (0 and 2 in the paper's program). Shapes: D = 2 directions.
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import jax
import jax.numpy as jnp

Array = jax.Array

NS: int = 0
EW: int = 1
ACTION_NS_GREEN: int = 0
ACTION_EW_GREEN: int = 1
NUM_ACTIONS: int = 2

# How a controller drives the light (the bridge reads this): "every_tick" re-asserts the decided
# phase at every decision (AIF, DQN); "on_switch" touches the light only when the decided phase
# changes, so SUMO's static program may run out a green on its own (published rule-based, SPEC 5).
LightPolicy = Literal["every_tick", "on_switch"]


class Measurement(NamedTuple):
    """True per-direction quantities at one decision tick of one simulation (SPEC 3-4)."""

    time: Array  # () simulation time, s
    count: Array  # (D,) vehicles on the direction's incoming edges, N_d
    heavy: Array  # (D,) buses + trucks there, K_d
    bus: Array  # (D,) buses there, B_d
    co2: Array  # (D,) summed CO2 emission rate, mg/s
    idle: Array  # (D,) summed waiting time, s
    weather: Array  # () bool, weather disturbance active at this tick


class Observation(NamedTuple):
    """What a controller sees: only the count is noisy (SPEC 3)."""

    count: Array  # (D,) detected count after binomial detection and occlusion
    co2: Array  # (D,) exact, mg/s
    bus: Array  # (D,) exact bus count


def check_observation(controller: str, obs: Observation) -> None:
    """Raises ValueError naming the field when an unbatched observation is not (D,) per field."""
    for field in ("count", "co2", "bus"):
        shape = jnp.shape(getattr(obs, field))
        if shape != (2,):
            raise ValueError(f"{controller}: obs.{field} must have shape (2,), got {shape}")
