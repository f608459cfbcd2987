"""The cost of one decision call on a network map: every light of R simulations in one jitted call
(the driver's own decision function: `closedloop.network.NetworkWiring` under `closedloop.driver`),
per light-decision, beside the same call on a one-light map."""

from __future__ import annotations

from types import SimpleNamespace
from typing import Any

import jax
import numpy as np

from closedloop.driver import _decide_fn
from closedloop.network import NetworkWiring
from perf.timing import time_jax
from traffic_control import registry
from traffic_control.network import plan_arrays
from traffic_control.sensor import SensorConfig


def cpu_per_call(fn, args, repeats: int) -> float:
    """CPU seconds (all of this process's threads) per call over ``repeats`` calls: on a shared,
    oversubscribed machine the wall time of a call depends on the other processes, its CPU time
    much less."""
    import time

    jax.block_until_ready(fn(*args))
    t0 = time.process_time()
    for _ in range(repeats):
        jax.block_until_ready(fn(*args))
    return (time.process_time() - t0) / repeats


def random_batch(plans, rows: int, seed: int = 0) -> SimpleNamespace:
    """A plausible TickBatch of ``rows`` fresh ticks for the plans' lights (padded shapes)."""
    rng = np.random.default_rng(seed)
    lights = len(plans)
    n = max(len(p.lanes) for p in plans)
    k = max(max(len(p.out_lanes) for p in plans), 1)
    queue = rng.integers(0, 8, (rows, lights, n)).astype(np.int32)
    approach = rng.integers(0, 5, (rows, lights, n)).astype(np.int32)
    return SimpleNamespace(
        phase=np.zeros((rows, lights), np.int32),
        count=queue + approach,
        queue=queue,
        approach=approach,
        wait=queue * 7.0,
        speed=approach * 8.0,
        bus=np.zeros((rows, lights, n), np.int32),
        heavy=np.zeros((rows, lights, n), np.int32),
        out_queue=rng.integers(0, 8, (rows, lights, k)).astype(np.int32),
        weather=np.zeros(rows, bool),
        tick=np.arange(1, rows + 1, dtype=np.int32),
    )


def time_decision(
    name: str, plans, scenario: Any, rows: int, repeats: int = 50
) -> dict[str, float]:
    """Median seconds of one decision call for every light of ``rows`` simulations, its compile
    time, and the cost per light-decision. A controller whose params are fitted to the map
    (`network_source = "fitted"`, aif_net) uses the map's fitted model (fitted first if the cache
    lacks it, `closedloop.netfit`)."""
    source = None
    if registry.registration(name).network_source == "fitted":
        from closedloop.netfit import fitted_model

        source = fitted_model(name, scenario)
    controller, params = registry.make(name, plans=plan_arrays(plans), checkpoint=source)
    pool = SimpleNamespace(plans=plans, scenario=scenario)
    wiring = NetworkWiring(pool, controller, params, SensorConfig())
    decide = _decide_fn(wiring)
    batch = random_batch(plans, rows)
    state = jax.vmap(lambda _: wiring.init(params))(np.arange(rows))
    roots = jax.vmap(jax.random.key)(np.arange(rows, dtype=np.uint32))
    args = (params, state, wiring.measure(batch), roots, batch.tick, np.arange(rows),
            np.ones(rows, bool))  # fmt: skip
    compile_s, (median_us, _) = time_jax(decide, args, repeats)
    call = median_us * 1e-6
    return {
        "controller": name,
        "lights": len(plans),
        "rows": rows,
        "call_s": call,
        "cpu_s": cpu_per_call(decide, args, repeats),
        "per_light_decision_s": call / (rows * len(plans)),
        "compile_s": compile_s,
    }


def time_junction(name: str, rows: int, repeats: int = 50) -> dict[str, float]:
    """The same for a controller of the paper's junction (one light, two directions): one jitted
    call of its step vmapped over ``rows`` simulations (the model shared)."""
    import jax.numpy as jnp

    from perf.efe import controller_case, random_observations
    from traffic_control.types import Observation

    step, init, params = controller_case(name, None)
    obs = Observation(
        *(jnp.asarray(x) for x in random_observations(np.random.default_rng(0), rows))
    )
    keys = jax.random.split(jax.random.key(0), rows)
    states = jax.vmap(lambda _: init(params))(jnp.arange(rows))
    args = (keys, params, states, obs)
    compile_s, (median_us, _) = time_jax(step, args, repeats)
    call = median_us * 1e-6
    return {
        "controller": name,
        "lights": 1,
        "rows": rows,
        "call_s": call,
        "cpu_s": cpu_per_call(step, args, repeats),
        "per_light_decision_s": call / rows,
        "compile_s": compile_s,
    }


def map_plans(name: str) -> tuple[Any, Any]:
    """(plans, scenario) of a map in configs/scenarios/resco/."""
    from closedloop.setup import MAP_DIR
    from sumo_bridge import load_scenario, signal_plans

    scenario = load_scenario(MAP_DIR / f"{name}.toml", "S0")
    return signal_plans(scenario), scenario
