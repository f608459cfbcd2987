"""One AIF decision on a published trace explained: posterior, predicted beliefs, PV, EV and G per
action, and which term decided it (SPEC 6.4)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from closedloop.traces import PHASE_OF_ACTION, read_traces
from traffic_control.model_file import load_model
from traffic_control.registry import make
from traffic_control.replay import replay
from traffic_control.types import Observation

ACTION_NAMES = ("NS green", "EW green")
DIRECTIONS = ("NS", "EW")


def attribute(trace: dict[str, np.ndarray]) -> tuple[str, float, float]:
    """(deciding component, pragmatic share of G(NS) - G(EW), epistemic share)."""
    lam = float(trace["lam"])
    d_pv = -(trace["pv"][0] - trace["pv"][1])
    d_ev = -lam * (trace["ev"][0] - trace["ev"][1])
    d_g = d_pv + d_ev
    if d_g == 0:
        return "neither (a tie; ties go to NS green)", d_pv, d_ev
    if np.sign(d_pv) == np.sign(d_g) and np.sign(d_ev) == np.sign(d_g):
        main = "pragmatic value" if abs(d_pv) >= abs(d_ev) else "epistemic value"
        return f"both agree; {main} contributes more", d_pv, d_ev
    if np.sign(d_pv) == np.sign(d_g):
        return "pragmatic value (it outweighs the epistemic term)", d_pv, d_ev
    return "epistemic value (it outweighs the pragmatic term)", d_pv, d_ev


def _fmt(v: np.ndarray) -> str:
    return "[" + " ".join(f"{x:6.3f}" for x in v) + "]"


def explain(path: str, seed: int, time: float, controller_name: str, model_path: str) -> str:
    spec = load_model(model_path)
    runs = [r for r in read_traces(path) if r.seed == seed]
    if not runs:
        raise ValueError(f"{path}: no rows for seed {seed}")
    run = runs[0]
    hits = np.nonzero(run.time == time)[0]
    if hits.size == 0:
        raise ValueError(
            f"{path}: seed {seed} has no tick at t = {time:g} s "
            f"(ticks run from {run.time[0]:g} to {run.time[-1]:g} s)"
        )
    tick = int(hits[0])
    controller, params = make(controller_name, model=model_path)
    if controller_name not in ("aif_reference", "aif"):
        raise ValueError(f"--controller must be aif_reference or aif, got {controller_name!r}")
    n = tick + 1
    obs = Observation(
        jnp.asarray(run.observed[:n]), jnp.asarray(run.co2[:n]), jnp.asarray(run.bus[:n])
    )
    valid = jnp.ones((n,), bool)
    _, traces = jax.jit(lambda o, v, k: replay(k, controller, params, o, v))(
        obs, valid, jax.random.key(seed)
    )
    tr = {k: np.asarray(v[tick]) for k, v in traces._asdict().items()}
    action = int(tr["action"])
    logged = int(run.phase[tick])
    states = spec.states
    lines = [
        f"{controller_name} on {path}, scenario {run.scenario} seed {seed}, t = {time:g} s "
        f"(tick {tick + 1} of {len(run.time)}, row {run.rows[tick]})",
        f"observed: count NS {run.observed[tick, 0]}, EW {run.observed[tick, 1]} "
        f"(true {run.vehicles[tick, 0]}, {run.vehicles[tick, 1]}); CO2 NS "
        f"{run.co2[tick, 0]:.0f}, EW {run.co2[tick, 1]:.0f} mg/s; buses NS {run.bus[tick, 0]}, "
        f"EW {run.bus[tick, 1]}",
        "states: " + ", ".join(f"{i} {s}" for i, s in enumerate(states)),
        "posterior (after this observation):",
    ]
    for d, name in enumerate(DIRECTIONS):
        post = tr["posterior"][d]
        lines.append(f"  {name}  {_fmt(post)}  most likely: {states[int(np.argmax(post))]}")
    lines.append("predicted belief one step ahead:")
    for a, aname in enumerate(ACTION_NAMES):
        for d, name in enumerate(DIRECTIONS):
            q = tr["predicted"][a, d]
            lines.append(f"  if {aname}: {name}  {_fmt(q)}")
    lines.append(
        "per first action (PV: pragmatic value, higher is better; EV: epistemic value, higher is "
        "better; G = -(PV + lambda EV), lower is better):"
    )
    lines.append(
        f"  {'action':9s} {'PV step 1':>11s} {'EV step 1':>11s} {'PV':>11s} {'EV':>11s} {'G':>11s}"
    )
    for a, aname in enumerate(ACTION_NAMES):
        lines.append(
            f"  {aname:9s} {tr['pv_first'][a]:11.5f} {tr['ev_first'][a]:11.5f} "
            f"{tr['pv'][a]:11.5f} {tr['ev'][a]:11.5f} {tr['G'][a]:11.5f}"
        )
    who, d_pv, d_ev = attribute(tr)
    lines.append(f"lambda = {float(tr['lam']):g}")
    lines.append(
        f"decision: {ACTION_NAMES[action]} (phase {PHASE_OF_ACTION[action]}); logged phase "
        f"{logged} ({'matches' if PHASE_OF_ACTION[action] == logged else 'DIFFERS'})"
    )
    lines.append(
        f"G(NS) - G(EW) = {d_pv + d_ev:+.5f} = pragmatic {d_pv:+.5f} + epistemic {d_ev:+.5f} "
        "(negative favours NS green)"
    )
    lines.append(f"decided by: {who}")
    # the first step against the rest of the rollout: which one the decision follows
    lam = float(tr["lam"])
    g_first = -(tr["pv_first"] + lam * tr["ev_first"])
    d_first = float(g_first[0] - g_first[1])
    d_rest = float(tr["G"][0] - tr["G"][1]) - d_first
    lines.append(
        f"first step: G(NS) - G(EW) = {d_first:+.5f}; the continuation after it: {d_rest:+.5f} "
        f"({'it overrides the first step' if d_first * (d_first + d_rest) < 0 else 'it agrees'})"
    )
    return "\n".join(lines)
