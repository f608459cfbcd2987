"""Latency of one AIF decision of the paper's size, on the shipped controllers, against baselines.

Paper size (configs/models/paper.toml): 2 directions x 6 states, 3-d Gaussian observations, 2
actions, a greedy rollout of H = 500 with gamma = 0.99 for each first action, float64. Cases:

- ``aif_reference``: the shipped SPEC 6.2 controller's step, as the sweep builds it
  (``registry.make``: posterior, two 500-step rollouts of the reference scoring, the decision, the
  carried prior and the full decision trace), vmapped at batch 1, 8, 64, 512; and, impl
  ``numpy``, the same decision as a plain numpy loop the way the published implementation runs
  it (Python loop over the 500 steps, numpy matmuls, ``scipy.stats.multivariate_normal`` for the
  posterior). The controller's rollouts stop scoring once their carry repeats exactly (period 4
  after ~160 steps here; the same decisions, G to rounding); ``aif_reference_every_step`` is the
  same controller built with ``cycle=False``, every step scored.
- ``aif``: the shipped SPEC 6.3 controller's step (log-space filtering, load-share PV, EV as
  information gain, the same cycle check) at the same batch sizes; it has no numpy counterpart,
  its ratio against the numpy loop is printed for information.
- ``floor``: an empty jitted function on the same inputs (the dispatch floor).
- ``categorical_step_depth{1,3}``: infer states + plan (exhaustive policies of depth 1 and 3) +
  select an action on a categorical model of equal size (2 x 6 states, 6 outcomes per factor, the
  paper's transitions), in aifjax (``Agent.step``) and pymdp 1.0 (``infer_states`` +
  ``infer_policies`` + ``sample_action``), at batch 1 and 400. Both return what pymdp's step
  returns (the action and every policy's EFE; aifjax also the carried prior);
  ``..._full_trace`` times aifjax returning its whole ``AgentTrace``.
- ``tmaze_step``, ``grid_world_step``: the full agent step (prior, inference, planning,
  learning, action) on pymdp's T-maze and grid world, aifjax (``aifjax.mdp_agent``) vs pymdp
  1.0's ``infer_and_plan``, float32, at batch 1, 64, 1,024 and 4,096, with XLA's peak-memory
  estimate of each compiled step; ``{example}_{infer,plan,learn}`` each stage alone at batch
  1,024 (``perf.efe_learning``).

Ratios against the baselines come from the one run (``TARGETS``). ``quick``: only the
pymdp-example steps at batch 1 (a smoke run for the tests).
"""

from __future__ import annotations

import itertools
import json
from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np

from perf.efe_learning import stage_cases, step_cases
from perf.timing import machine_info, time_jax, time_numpy

HORIZON = 500
GREEN, RED = 0, 1
# (case, baseline impl, batch, target speed-up on medians)
TARGETS = (
    ("aif_reference", "numpy", 1, 100.0),
    ("aif_reference", "numpy", 64, 400.0),
    ("categorical_step_depth1", "pymdp", 1, 3.0),
    ("categorical_step_depth1", "pymdp", 400, 3.0),
    ("categorical_step_depth3", "pymdp", 1, 3.0),
    ("categorical_step_depth3", "pymdp", 400, 3.0),
    *(
        (f"{example}_step", "pymdp", batch, target)
        for example in ("tmaze", "grid_world")
        for batch, target in ((1, 1.0), (64, None), (1024, 3.0), (4096, 3.0))
    ),
)
STEP_BATCHES = (1, 64, 1024, 4096)
STAGE_BATCH = 1024


class NumpyModel(NamedTuple):
    """The model file's constants as the published implementation holds them (numpy)."""

    means: np.ndarray  # (S, O)
    sigmas: np.ndarray  # (S, O, O)
    trans: np.ndarray  # (D, 2, S, S): [direction, GREEN/RED], row = from state
    pref: np.ndarray  # (S,) Eq. 7, shifted to max 0 and scaled to min -1 (SPEC 6.2 step 1)
    co2_scale: float
    gamma: float
    lam: float


def numpy_model(model: Any) -> NumpyModel:
    """A `TrafficModel`'s leaves in numpy, with the reference preference computed in numpy."""
    m = {k: np.asarray(v, np.float64) for k, v in model._asdict().items()}
    inv = np.linalg.inv(m["pref_cov"])
    _, log_det = np.linalg.slogdet(m["pref_cov"])
    diff = m["pref_mean"][None, :] - m["means"]
    trace = np.einsum("ab,sba->s", inv, m["sigmas"])
    maha = np.einsum("sa,ab,sb->s", diff, inv, diff)
    pref = -0.5 * (m["means"].shape[1] * np.log(2 * np.pi) + log_det + trace + maha)
    pref = pref - pref.max()
    pref = pref / abs(pref.min())
    trans = np.stack([np.stack([m["t_green"][d], m["t_red"][d]]) for d in range(2)])
    scalars = (float(m["co2_scale"]), float(m["gamma"]), float(m["lam"]))
    return NumpyModel(m["means"], m["sigmas"], trans, pref, *scalars)


def numpy_reference_decision(
    nm: NumpyModel, prior: np.ndarray, count, co2, bus, horizon: int = HORIZON
) -> tuple[int, np.ndarray]:
    """SPEC 6.2 steps 2-5 as the published implementation computes them (Python loop):
    (decision, G per first action). ``co2`` in mg/s, as the controllers observe it."""
    from scipy.stats import multivariate_normal

    obs = np.stack([count, np.asarray(co2) * nm.co2_scale, bus], axis=-1).astype(np.float64)
    trans, means, pref, lam = nm.trans, nm.means, nm.pref, nm.lam
    post = np.zeros_like(prior)
    for d in range(2):
        logs = np.array(
            [multivariate_normal(means[j], nm.sigmas[j]).logpdf(obs[d]) for j in range(len(means))]
        )
        z = logs + np.log(prior[d] + 1e-300)
        z = np.exp(z - z.max())
        post[d] = z / z.sum()
    totals = np.zeros(2)
    for a0 in range(2):
        b, q, a = post.copy(), prior.copy(), a0
        w = obs[:, 0].copy()
        g_total = 0.0
        for t in range(horizon):
            g_ns = np.stack([b[0] @ trans[0, GREEN], b[1] @ trans[1, RED]])
            g_ew = np.stack([b[0] @ trans[0, RED], b[1] @ trans[1, GREEN]])
            s_ns, s_ew = g_ns @ pref, g_ew @ pref
            den = w[0] + w[1] + 1e-300
            pv_ns = (w[0] / den) * s_ns[0] + (w[1] / den) * s_ns[1]
            pv_ew = (w[1] / den) * s_ew[0] + (w[0] / den) * s_ew[1]
            norm = abs(pv_ns + pv_ew + 1e-300)
            pv_ns, pv_ew = pv_ns / norm, pv_ew / norm
            cq = np.clip(q, 1e-6, 1.0)
            c_ns, c_ew = np.clip(g_ns, 1e-6, 1.0), np.clip(g_ew, 1e-6, 1.0)
            kl_ns = np.sum(c_ns * (np.log(c_ns) - np.log(cq)))
            kl_ew = np.sum(c_ew * (np.log(c_ew) - np.log(cq)))
            knorm = abs(kl_ns + kl_ew + 1e-300)
            kl_ns, kl_ew = kl_ns / knorm, kl_ew / knorm
            e_ns, e_ew = -pv_ns - lam * kl_ns, -pv_ew - lam * kl_ew
            g_total += nm.gamma**t * (e_ns if a == 0 else e_ew)
            nxt = g_ns if a == 0 else g_ew
            b = nxt / nxt.sum(axis=1, keepdims=True)
            a = 0 if e_ns <= e_ew else 1
            q = b
            w = np.array([b[0] @ means[:, 0], b[1] @ means[:, 0]])
        totals[a0] = g_total
    return (0 if totals[0] <= totals[1] else 1), totals


def random_observations(rng: np.random.Generator, batch: int) -> tuple[np.ndarray, ...]:
    """(count, co2 mg/s, bus), each (batch, D), in the ranges the paper's junction sees."""
    return (
        rng.integers(0, 35, (batch, 2)),
        rng.uniform(5000.0, 60000.0, (batch, 2)),
        rng.integers(0, 3, (batch, 2)),
    )


def controller_case(name: str, horizon: int | None, **options: Any):
    """(jit(vmap(step)) with keys first, init, params) of the shipped controller ``name``."""
    import jax

    from traffic_control import registry

    if horizon is not None:
        options["horizon"] = horizon
    controller, params = registry.make(name, **options)
    step = jax.jit(jax.vmap(controller.step, in_axes=(0, None, 0, 0)))
    return step, controller.init, params


# ---------------------------------------------------------------- categorical (pymdp-sized)


def categorical_parts(model: Any, seed: int = 0):
    """A (F, O, S), B (F, A, S, S) row = from, log C (F, O), D (F, S): 2 x 6 states, 6 outcomes,
    the model file's transitions and initial belief."""
    from traffic_control.model import transitions

    rng = np.random.default_rng(seed)
    a_mat = np.swapaxes(rng.dirichlet(np.ones(6), size=(2, 6)), -1, -2)
    log_c = np.log(rng.dirichlet(np.ones(6), size=2))
    trans = np.swapaxes(np.asarray(transitions(model)), 0, 1)
    return a_mat, trans, log_c, np.asarray(model.initial_belief)


def aifjax_categorical(model: Any, depth: int, how: str = "dot"):
    """(categorical Model, Agent, jitted step returning pymdp's outputs, jitted full step)."""
    import jax

    import aifjax as ax

    a_mat, trans, log_c, init = categorical_parts(model)
    obs = [ax.categorical_obs(a_mat[f]) for f in range(2)]
    lp = np.stack([np.asarray(ax.categorical_log_preference(obs[f], log_c[f])) for f in range(2)])
    cat = ax.make_model(obs, trans, lp, init)
    agent = ax.make_agent(
        ax.AgentConfig(planner="exhaustive", depth=depth, discount=1.0, lam=1.0, contract=how)
    )
    full = jax.jit(jax.vmap(agent.step, in_axes=(0, None, 0, 0)))

    def matched(key, model, state, obs):
        # the outputs pymdp's step returns (action, policy EFE), plus the new state; XLA drops
        # the parts of the trace nobody reads
        new_state, action, trace = agent.step(key, model, state, obs)
        return new_state, action, trace.policy_efe.g

    return cat, agent, jax.jit(jax.vmap(matched, in_axes=(0, None, 0, 0))), full


def pymdp_categorical(model: Any, depth: int, batch: int):
    import jax
    import jax.numpy as jnp
    from pymdp.agent import Agent

    a_mat, trans, log_c, init = categorical_parts(model)
    A = [jnp.asarray(a_mat[f]) for f in range(2)]
    # pymdp: B[f][s', s, u]; the joint action a drives every factor with its control a.
    B = [jnp.asarray(np.moveaxis(np.swapaxes(trans[f], -1, -2), 0, -1)) for f in range(2)]
    pols = np.array([[[a, a] for a in seq] for seq in itertools.product(range(2), repeat=depth)])
    agent = Agent(
        A,
        B,
        [jnp.asarray(log_c[f]) for f in range(2)],
        [jnp.asarray(init[f]) for f in range(2)],
        A_dependencies=[[0], [1]],
        B_dependencies=[[0], [1]],
        num_controls=[2, 2],
        policies=jnp.asarray(pols),
        policy_len=depth,
        batch_size=batch,
    )

    def step(agent, obs, prior, key):
        qs = agent.infer_states(obs, prior)
        q_pi, neg_efe = agent.infer_policies(qs)
        action = agent.sample_action(q_pi, rng_key=jax.random.split(key, batch))
        return action, neg_efe

    return agent, jax.jit(step)


# ---------------------------------------------------------------- the run


def compute_ratios(cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Speed-up of aifjax over each baseline case of the same name, per decision (target None:
    printed for information)."""
    by_key = {(c["impl"], c["name"], c["batch"]): c for c in cases}
    out = []
    for name, base_impl, batch, target in TARGETS:
        ours = by_key.get(("aifjax", name, batch))
        # The numpy loop runs one decision at a time: its per-decision cost is its batch-1 cost.
        base = by_key.get((base_impl, name, batch)) or by_key.get((base_impl, name, 1))
        if ours is None or base is None:
            continue
        speedup = base["us_per_decision"] / ours["us_per_decision"]
        fastest = None
        if "us_per_decision_min" in base and "us_per_decision_min" in ours:
            fastest = base["us_per_decision_min"] / ours["us_per_decision_min"]
        out.append(
            {
                "name": name,
                "baseline": base_impl,
                "batch": batch,
                "speedup": speedup,
                "speedup_fastest": fastest,
                "target": target,
                "met": None if target is None else bool(speedup >= target),
            }
        )
    return out


def run(
    quick: bool = False, log: Callable[[str], None] = print, cases: str = "all"
) -> dict[str, Any]:
    """The cases (``cases``: "all", "controllers" or "pymdp"); returns {"machine", "cases",
    "ratios"} (the JSON the entry point writes). ``quick``: the pymdp-example steps at batch 1
    only."""
    if cases not in ("all", "controllers", "pymdp"):
        raise ValueError(f"cases must be 'all', 'controllers' or 'pymdp', got {cases!r}")
    repeats = 3 if quick else 50
    machine = machine_info()
    log(f"machine: {json.dumps(machine)}")
    which, cases = cases, []

    def add(impl, name, batch, stats, compile_s=None, variant=None, peak=None, kernels=None):
        us, us_min = stats
        cases.append(
            {
                "impl": impl,
                "name": name,
                "batch": batch,
                "us_per_call": us,
                "us_per_decision": us / batch,
                "us_per_call_min": us_min,
                "us_per_decision_min": us_min / batch,
                "compile_s": compile_s,
                "variant": variant,
                "peak_bytes": peak,
                "kernels": kernels,
            }
        )
        extra = "" if compile_s is None else f"  (first call incl. compile {compile_s:.2f} s)"
        extra += "" if variant is None else f" [{variant}]"
        extra += "" if peak is None else f" peak {peak / 2**20:.2f} MiB"
        extra += "" if kernels is None else f" kernels {kernels}"
        log(
            f"{impl:>7} {name:<26} batch {batch:>4}: median {us:12.1f} us/call "
            f"{us / batch:10.2f} us/decision (fastest {us_min / batch:10.2f}){extra}"
        )

    have_pymdp = _have_pymdp(log)
    if not quick and which != "pymdp":
        machine["shapes"], model = _controller_cases(repeats, add, log)
        rng = np.random.default_rng(1)
        _categorical_cases(model, (1, 400), repeats, rng, add, have_pymdp)
    if which != "controllers":
        step_cases((1,) if quick else STEP_BATCHES, repeats, have_pymdp, add)
    if not quick and which != "controllers" and have_pymdp:
        for example in ("tmaze", "grid_world"):
            stage_cases(example, STAGE_BATCH, repeats, add)

    ratios = compute_ratios(cases)
    numpy_cases = [c for c in cases if c["impl"] == "numpy"]
    for c in cases:
        if c["name"] == "aif" and numpy_cases:
            log(
                f"information: aif controller vs numpy (the reference decision) at batch "
                f"{c['batch']}: {numpy_cases[0]['us_per_decision'] / c['us_per_decision']:.1f}x "
                "on medians"
            )
    for r in ratios:
        status = (
            "for information"
            if r["target"] is None
            else f"target {r['target']:.0f}x on medians, {'met' if r['met'] else 'NOT met'}"
        )
        log(
            f"ratio {r['name']} vs {r['baseline']} at batch {r['batch']}: "
            f"{r['speedup']:.1f}x on medians, {r['speedup_fastest']:.1f}x on fastest repeats "
            f"({status})"
        )
    return {"machine": machine, "cases": cases, "ratios": ratios}


def _controller_cases(repeats: int, add, log) -> tuple[dict[str, Any], Any]:
    """The shipped controllers, the dispatch floor and the numpy loop (float64); returns the
    shapes timed and the model."""
    import jax
    import jax.numpy as jnp

    from traffic_control.types import Observation

    ref_step, ref_init, model = controller_case("aif_reference", None)
    every_step, _, _ = controller_case("aif_reference", None, cycle=False)
    aif_step, aif_init, _ = controller_case("aif", None)
    h = HORIZON
    rng = np.random.default_rng(0)
    floor_fn = jax.jit(lambda k, p, s, o: s)
    for batch in (1, 8, 64, 512):
        raw = random_observations(rng, batch)
        obs = Observation(*(jnp.asarray(x) for x in raw))
        keys = jax.random.split(jax.random.key(0), batch)
        states = jax.vmap(lambda _: ref_init(model))(jnp.arange(batch))
        args = (keys, model, states, obs)
        c, us = time_jax(floor_fn, args, repeats)
        add("floor", "floor", batch, us, c)
        c, us = time_jax(ref_step, args, repeats)
        add("aifjax", "aif_reference", batch, us, c)
        scored = jax.jit(jax.vmap(lambda p, o: _steps_scored(model, p, o, h)))(states.prior, obs)
        log(f"  steps scored per rollout: median {np.median(scored):.0f} of {h}")
        c, us = time_jax(every_step, args, repeats)
        add("aifjax", "aif_reference_every_step", batch, us, c)
        paper_states = jax.vmap(lambda _: aif_init(model))(jnp.arange(batch))
        c, us = time_jax(aif_step, (keys, model, paper_states, obs), repeats)
        add("aifjax", "aif", batch, us, c)
    nm = numpy_model(model)
    prior = np.asarray(model.initial_belief)
    one = (np.array([12, 25]), np.array([30000.0, 55000.0]), np.array([1, 2]))
    numpy_reference_decision(nm, prior, *one, horizon=2)  # warm-up: the scipy import
    us = time_numpy(numpy_reference_decision, (nm, prior, *one, h), 5)
    add("numpy", "aif_reference", 1, us)
    return {"D": 2, "S": 6, "O": 3, "A": 2, "H": h, "gamma": float(model.gamma)}, model


def _steps_scored(model, prior, obs, horizon: int):
    # the shipped reference rollout's steps scored per first action, for the log
    from traffic_control import aif_reference as R

    post = R.posterior(model, prior, obs)
    weights = obs.count.astype(post.dtype)
    return R.rollout(model, post, prior, weights, horizon).scored


def _have_pymdp(log) -> bool:
    try:
        import pymdp  # noqa: F401
    except ImportError:
        log("pymdp not installed: skipping the comparisons with pymdp")
        return False
    return True


def _categorical_cases(model, batches, repeats, rng, add, have_pymdp: bool) -> None:
    import jax
    import jax.numpy as jnp

    for depth in (1, 3):
        name = f"categorical_step_depth{depth}"
        for batch in batches:
            # fewer kernels per step for one unbatched call; matmul kernels once batched
            how = "fused" if batch == 1 else "dot"
            cat, agent, step, full = aifjax_categorical(model, depth, how)
            state = jax.tree.map(
                lambda x, n=batch: jnp.broadcast_to(x, (n, *x.shape)), agent.init(cat)
            )
            o = jnp.asarray(rng.integers(0, 6, size=(batch, 2)), dtype=jnp.int32)
            keys = jax.random.split(jax.random.key(0), batch)
            c, us = time_jax(step, (keys, cat, state, o), repeats)
            add("aifjax", name, batch, us, c, how)
            c, us = time_jax(full, (keys, cat, state, o), repeats)
            add("aifjax", name + "_full_trace", batch, us, c, how)
            if have_pymdp:
                pagent, pstep = pymdp_categorical(model, depth, batch)
                pobs = [o[:, f : f + 1] for f in range(2)]
                c, us = time_jax(pstep, (pagent, pobs, pagent.D, jax.random.key(0)), repeats)
                add("pymdp", name, batch, us, c)
