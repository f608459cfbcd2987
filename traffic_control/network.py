"""Types of the network controllers: one traffic light of any map, its phases and its lanes.

A network controller decides one light: ``step(key, plan, state, obs)`` with the light's
`PhasePlan` as params (the driver vmaps over the lights of a map, ``in_axes=0`` for the plans,
and over simulations, sharing them). Arrays are padded to the map's largest light, with masks, so
every light of every simulation is decided in one jitted call.

Shapes: P actions (green phases), N observed lanes, K outbound lanes.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

Array = jax.Array


class PhasePlan(NamedTuple):
    """One light's phases and lanes (leaves; numpy from `plan_arrays`, vmapped over lights)."""

    inbound: Array  # (P, N) how often each lane counts in action p's movements
    outbound: Array  # (P, K) the same for the lanes the movements leave to
    valid: Array  # (P,) bool: a real action (not padding)
    choosable: Array  # (P,) bool: the wave and pressure rules may pick it (RESCO valid_acts)
    lane_mask: Array  # (N,) bool
    out_mask: Array  # (K,) bool
    main: Array  # (P,) the rule-based main-road bonus of each action (the paper's EW green)


class LaneObs(NamedTuple):
    """What a network controller sees at one light at one decision (per lane within the
    controller's detection distance; padded lanes are 0)."""

    phase: Array  # () int32 current green (action index)
    count: Array  # (N,) vehicles detected
    queue: Array  # (N,) RESCO's queue: detected vehicles that have waited
    approach: Array  # (N,) detected vehicles that have not
    wait: Array  # (N,) RESCO's accumulated wait of the queued vehicles, s
    speed: Array  # (N,) sum of the detected vehicles' speeds, m/s
    bus: Array  # (N,) buses detected
    out_queue: Array  # (K,) RESCO queue of the outbound lanes, as their own light measures it


def plan_arrays(plans) -> PhasePlan:
    """`sumo_bridge.signals.LightPlan`s -> one `PhasePlan` with a leading light axis (L, ...),
    padded to the largest light (numpy leaves)."""
    p = max(len(pl.greens) for pl in plans)
    n = max(len(pl.lanes) for pl in plans)
    k = max(max(len(pl.out_lanes) for pl in plans), 1)

    def pad(a, shape):
        out = np.zeros(shape, np.result_type(a, np.float64) if a.dtype != bool else bool)
        out[tuple(slice(0, s) for s in a.shape)] = a
        return out

    rows = []
    for pl in plans:
        pi, ni, ki = len(pl.greens), len(pl.lanes), len(pl.out_lanes)
        main = np.zeros(p)
        rows.append(
            PhasePlan(
                inbound=pad(np.asarray(pl.inbound, np.float64), (p, n)),
                outbound=pad(np.asarray(pl.outbound, np.float64).reshape(pi, ki), (p, k)),
                valid=pad(np.ones(pi, bool), (p,)),
                choosable=pad(np.asarray(pl.choosable, bool), (p,)),
                lane_mask=pad(np.ones(ni, bool), (n,)),
                out_mask=pad(np.ones(ki, bool), (k,)),
                main=main,
            )
        )
    return PhasePlan(*(np.stack(leaves) for leaves in zip(*rows, strict=True)))


def first_best(scores: Array, mask: Array) -> Array:
    """() int32: the first action of highest score among ``mask`` (RESCO: the first strict
    maximum in action order wins)."""
    return jnp.argmax(jnp.where(mask, scores, -jnp.inf)).astype(jnp.int32)
