"""Latency of one AIF decision of the paper's size: `python -m benchmarks.efe_latency`.

Paper size: 2 factors (NS, EW) x 6 states, 3-d Gaussian observations, 2 joint actions, a greedy
rollout of H = 500 with gamma = 0.99 for each first action, float64. Cases, all in one run:

- ``aif_decision_reference``: the published decision (SPEC 6.2 steps 2-5: posterior, then two
  500-step rollouts of the reference scoring with crossed weights, per-decision renormalisation
  and the lagged greedy choice), in aifjax (a ``greedy_efe`` with a plug-in ``ScoreFn``) at batch
  1, 8, 64, 512, and as a plain numpy loop the way the published implementation runs it (Python
  loop over the 500 steps, numpy matmuls, ``scipy.stats.multivariate_normal`` for the posterior).
  The rollouts stop scoring once their carry repeats exactly (``RolloutConfig.cycle``: period 4
  after ~160 steps here; the same actions and G to rounding); ``..._every_step`` scores all 500
  steps (aifjax only, for information).
- ``aif_decision_paper``: the paper-faithful decision (SPEC 6.3: exact log-space filtering,
  G = -(PV + 0.5 EV) with Eq. 7 preferences, load-share weights and the pairwise-distance
  information gain), aifjax only, with the same cycle check.
- ``aif_reference_controller``: the shipped controller ``aifjax.traffic`` ``aif_reference`` (the
  same decision from its model file, with its carried prior and full decision trace), aifjax only,
  at the same batch sizes; printed beside the numpy loop for information (no target).
- ``floor``: an empty jitted function on the same inputs (the dispatch floor).
- ``categorical_step_depth{1,3}``: infer states + plan (exhaustive policies of depth 1 and 3) +
  select an action on a categorical model of equal size (2 x 6 states, 6 outcomes per factor,
  2 joint actions), in aifjax (``Agent.step``) and pymdp 1.0 (``infer_states`` +
  ``infer_policies`` + ``sample_action``), at batch 1 and 400. Both return what pymdp's step
  returns (the action and every policy's EFE; aifjax also the carried prior);
  ``..._full_trace`` times aifjax returning its whole ``AgentTrace`` (aifjax only).

Compile time is reported apart; each figure is the median of repeated calls with
``block_until_ready``. Ratios against the baselines are computed from this one run. The whole run
is pinned to one core by default (``--cpus``; see ``pin_cpus``), ``--cpus all`` leaves it as
started.
"""

from __future__ import annotations

import argparse
import itertools
import json
import math
import os
import platform
import sys
import time
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

REPO_ROOT = Path(__file__).resolve().parents[1]
REFERENCE_PARAMS = REPO_ROOT.parent / "shared" / "reference" / "frozen_params.npz"

# SPEC 6.1 (paper, NS; row = from state). EW differ in one row each.
T_RED = np.array(
    [
        [0.40, 0.55, 0.04, 0.01, 0, 0],
        [0.05, 0.30, 0.55, 0.09, 0.01, 0],
        [0, 0, 0.20, 0.70, 0.08, 0.02],
        [0, 0, 0, 0.20, 0.60, 0.20],
        [0, 0, 0, 0, 0.70, 0.30],
        [0, 0, 0, 0, 0.10, 0.90],
    ]
)
T_GREEN = np.array(
    [
        [0.80, 0.18, 0.02, 0, 0, 0],
        [0.15, 0.60, 0.22, 0.03, 0, 0],
        [0.08, 0.32, 0.44, 0.14, 0.02, 0],
        [0.02, 0.08, 0.33, 0.42, 0.13, 0.02],
        [0.01, 0.03, 0.33, 0.43, 0.15, 0.05],
        [0.05, 0.10, 0.25, 0.30, 0.20, 0.10],
    ]
)
T_RED_EW = T_RED.copy()
T_RED_EW[2] = (0, 0, 0.40, 0.50, 0.08, 0.02)
T_GREEN_EW = T_GREEN.copy()
T_GREEN_EW[5] = (0, 0, 0, 0.30, 0.50, 0.20)
INITIAL = np.array([0.5, 0.4, 0.08, 0.01, 0.01, 0.0])
PREF_MEAN = np.array([5.0, 14.0, 0.0])
HORIZON, GAMMA, LAM = 500, 0.99, 0.5
GREEN, RED = 0, 1

# Targets of the issue (ratios within one run).
TARGETS = (
    ("aif_decision_reference", "numpy", 1, 100.0),
    ("aif_decision_reference", "numpy", 64, 400.0),
    ("categorical_step_depth1", "pymdp", 1, 3.0),
    ("categorical_step_depth1", "pymdp", 400, 3.0),
    ("categorical_step_depth3", "pymdp", 1, 3.0),
    ("categorical_step_depth3", "pymdp", 400, 3.0),
)


def paper_params(path: Path = REFERENCE_PARAMS) -> tuple[np.ndarray, np.ndarray, str]:
    """(MEANS (6, 3), SIGMAS (6, 3, 3), source): the published fit, else random of that shape."""
    if path.is_file():
        d = np.load(path)
        return np.asarray(d["MEANS"], np.float64), np.asarray(d["SIGMAS"], np.float64), str(path)
    rng = np.random.default_rng(0)
    means = np.sort(rng.uniform(0, 40, size=(6, 1)), axis=0) * np.array([1.0, 2.0, 0.07])
    a = rng.normal(size=(6, 3, 3))
    sigmas = a @ np.swapaxes(a, -1, -2) + 3.0 * np.eye(3)
    return means, sigmas, "random (reference params not found)"


def transitions_by_direction() -> np.ndarray:
    """(D, 2, S, S): [direction, green/red]."""
    return np.stack([np.stack([T_GREEN, T_RED]), np.stack([T_GREEN_EW, T_RED_EW])])


def transitions_by_action() -> np.ndarray:
    """(F, A, S, S): action a gives direction d green if a == d, else red (SPEC 6.1)."""
    by_dir = transitions_by_direction()
    return np.stack(
        [np.stack([by_dir[d, GREEN if a == d else RED] for a in range(2)]) for d in range(2)]
    )


# ---------------------------------------------------------------- numpy: the published loop


def numpy_reference_decision(
    means: np.ndarray,
    sigmas: np.ndarray,
    pref: np.ndarray,
    prior: np.ndarray,
    obs: np.ndarray,
    horizon: int = HORIZON,
    gamma: float = GAMMA,
) -> tuple[int, np.ndarray]:
    """SPEC 6.2 steps 2-5 as the published implementation computes them (Python loop)."""
    from scipy.stats import multivariate_normal

    trans = transitions_by_direction()
    post = np.zeros_like(prior)
    for d in range(2):
        logs = np.array(
            [multivariate_normal(means[j], sigmas[j]).logpdf(obs[d]) for j in range(means.shape[0])]
        )
        z = logs + np.log(prior[d] + 1e-300)
        z = np.exp(z - z.max())
        post[d] = z / z.sum()
    totals = np.zeros(2)
    for a0 in range(2):
        b, q, a = post.copy(), prior.copy(), a0
        w = np.array([obs[0, 0], obs[1, 0]])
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
            e_ns, e_ew = -pv_ns - 0.5 * kl_ns, -pv_ew - 0.5 * kl_ew
            g_total += gamma**t * (e_ns if a == 0 else e_ew)
            nxt = g_ns if a == 0 else g_ew
            b = nxt / nxt.sum(axis=1, keepdims=True)
            a = 0 if e_ns <= e_ew else 1
            q = b
            w = np.array([b[0] @ means[:, 0], b[1] @ means[:, 0]])
        totals[a0] = g_total
    return (0 if totals[0] <= totals[1] else 1), totals


# ---------------------------------------------------------------- aifjax


class ReferenceParams(NamedTuple):
    obs: Any  # GaussianObs (S states, 3 dims), shared by both directions
    trans: Any  # (A, D, S, S) transition of direction d under action a (SPEC 6.1)
    pref: Any  # (S,) normalised Eq. 7 scores l
    count_means: Any  # (S,) MEANS[:, 0]


def reference_params(means: np.ndarray, sigmas: np.ndarray):
    import jax.numpy as jnp

    import aifjax as ax

    obs = ax.gaussian_obs(means, sigmas)
    lp = ax.gaussian_log_preference(obs, PREF_MEAN, sigmas[0])
    lp = lp - jnp.max(lp)
    lp = lp / jnp.abs(jnp.min(lp))
    by_action = np.swapaxes(transitions_by_action(), 0, 1)  # (A, D, S, S)
    return ReferenceParams(obs, jnp.asarray(by_action), lp, obs.means[:, 0])


def reference_score_fn(how: str = "dot"):
    """SPEC 6.2 step 3 as an aifjax ``ScoreFn``: aux = (q (D, S), w (D,)).

    ``how`` lowers the small contractions ("dot" or "fused", see ``aifjax.Contraction``).
    """
    import jax.numpy as jnp

    import aifjax as ax

    def score(params: ReferenceParams, b, aux):
        q, w = aux
        # g[a, d] = b_d T_(a, d): NS action = (green NS, red EW), EW action = (red NS, green EW)
        g = ax.contract("ds,adst->adt", b, params.trans, how)  # (A, D, S)
        s = ax.contract("adt,t->ad", g, params.pref, how)  # (A, D)
        den = w[0] + w[1] + 1e-300
        # crossed weights of the published code: PV_NS = w_NS s_NS,NS + w_EW s_NS,EW,
        # PV_EW = w_EW s_EW,NS + w_NS s_EW,EW
        weights = jnp.stack([w, w[::-1]]) / den  # (A, D)
        pv = jnp.sum(weights * s, axis=-1)
        pv = pv / jnp.abs(pv[0] + pv[1] + 1e-300)
        cg, cq = jnp.clip(g, 1e-6, 1.0), jnp.clip(q, 1e-6, 1.0)
        # one log per term, log(cg / cq): the float64 log is the costliest op here on CPU
        kl = jnp.sum(cg * jnp.log(cg / cq[None]), axis=(1, 2))
        kl = kl / jnp.abs(kl[0] + kl[1] + 1e-300)
        e = -pv - 0.5 * kl
        nb = g / jnp.sum(g, axis=-1, keepdims=True)
        nw = ax.contract("ads,s->ad", nb, params.count_means, how)  # (A, D)
        return ax.OneStep(
            g=e,
            components=ax.EFEComponents(pv=pv, ev=kl, g=e),
            next_belief=nb,
            next_aux=(nb, nw),
        )

    return score


def rollout_config(horizon: int, cycle: bool, lagged: bool) -> Any:
    """The benchmark's rollout; ``cycle``: stop scoring once the carry repeats exactly
    (``RolloutConfig.cycle``; same actions, sums equal to rounding)."""
    import aifjax as ax
    from aifjax.traffic.model import CYCLE_FROM, CYCLE_LAG

    return ax.RolloutConfig(
        horizon=horizon,
        gamma=GAMMA,
        lagged=lagged,
        unroll=5,
        cycle=CYCLE_LAG if cycle else 0,
        cycle_from=CYCLE_FROM,
    )


def reference_decision(
    params: ReferenceParams, prior, obs, horizon: int = HORIZON, how="dot", cycle: bool = True
):
    """SPEC 6.2 steps 2-5 in aifjax: (action, G (A,), steps scored per rollout (A,))."""
    import jax
    import jax.numpy as jnp

    import aifjax as ax

    logs = jax.vmap(ax.mvn_log_pdf, in_axes=(None, 0))(params.obs, obs)  # (D, S)
    z = logs + jnp.log(prior + 1e-300)
    z = jnp.exp(z - jnp.max(z, axis=-1, keepdims=True))
    post = z / jnp.sum(z, axis=-1, keepdims=True)
    cfg = rollout_config(horizon, cycle, lagged=True)
    r = ax.greedy_efe(reference_score_fn(how), cfg, params, post, (prior, obs[:, 0]), 2)
    return jnp.argmin(r.g).astype(jnp.int32), r.g, r.scored


def paper_model(means: np.ndarray, sigmas: np.ndarray):
    import aifjax as ax

    obs = ax.gaussian_obs(means, sigmas)
    lp = ax.gaussian_log_preference(obs, PREF_MEAN, sigmas[0])
    init = np.stack([INITIAL, INITIAL])
    return ax.make_model([obs, obs], transitions_by_action(), np.stack([lp, lp]), init)


def paper_score_fn(how: str = "dot"):
    """SPEC 6.3 one step: G = -(PV + lam EV), PV weighted by expected load shares."""
    import jax.numpy as jnp

    import aifjax as ax

    def score(params, b, w):
        model, count_means = params
        comps, q = ax.one_step_efe(model, b, w, LAM, how)
        counts = ax.contract("afs,s->af", q, count_means, how)  # (A, F)
        shares = counts / jnp.sum(counts, axis=-1, keepdims=True)
        return ax.OneStep(g=comps.g, components=comps, next_belief=q, next_aux=shares)

    return score


def paper_decision(params, prior, obs, horizon: int = HORIZON, how="dot"):
    import jax.numpy as jnp

    import aifjax as ax

    model, _ = params
    post = ax.infer_states(model, prior, obs)
    counts = obs[:, 0]
    shares = counts / jnp.maximum(jnp.sum(counts), 1e-12)
    cfg = rollout_config(horizon, cycle=True, lagged=False)
    r = ax.greedy_efe(paper_score_fn(how), cfg, params, post, shares, 2)
    return jnp.argmin(r.g).astype(jnp.int32), r.g


def _reference_controller(horizon: int):
    """The shipped SPEC 6.2 controller and its model (configs/models/paper.toml), float64."""
    from aifjax.traffic.controller import get_controller
    from benchmarks.common import controller_and_params

    _, model = controller_and_params("aif_reference")
    return get_controller("aif_reference", horizon=horizon), model


def _observation(obs):
    """(B, D, 3) benchmark observations (count, CO2 in g/s, buses) as a traffic `Observation`."""
    from aifjax.traffic.types import Observation

    return Observation(obs[..., 0], obs[..., 1] * 1000.0, obs[..., 2])


# ---------------------------------------------------------------- categorical (pymdp-sized)


def categorical_parts(seed: int = 0):
    """A (F, O, S), B (F, A, S, S) row = from, log C (F, O), D (F, S): 2 x 6 states, 6 outcomes."""
    rng = np.random.default_rng(seed)
    a_mat = np.swapaxes(rng.dirichlet(np.ones(6), size=(2, 6)), -1, -2)
    log_c = np.log(rng.dirichlet(np.ones(6), size=2))
    return a_mat, transitions_by_action(), log_c, np.stack([INITIAL, INITIAL])


def aifjax_categorical(depth: int, how: str = "dot"):
    import jax

    import aifjax as ax

    a_mat, trans, log_c, init = categorical_parts()
    obs = [ax.categorical_obs(a_mat[f]) for f in range(2)]
    lp = np.stack([np.asarray(ax.categorical_log_preference(obs[f], log_c[f])) for f in range(2)])
    model = ax.make_model(obs, trans, lp, init)
    agent = ax.make_agent(
        ax.AgentConfig(planner="exhaustive", depth=depth, gamma=1.0, lam=1.0, contract=how)
    )
    full = jax.jit(jax.vmap(lambda m, s, o, k: agent.step(k, m, s, o), in_axes=(None, 0, 0, 0)))

    def matched(model, state, obs, key):
        # the outputs pymdp's step returns (action, policy EFE), plus the new state; XLA drops
        # the parts of the trace nobody reads
        new_state, action, trace = agent.step(key, model, state, obs)
        return new_state, action, trace.policy_efe.g

    return model, agent, jax.jit(jax.vmap(matched, in_axes=(None, 0, 0, 0))), full


def pymdp_categorical(depth: int, batch: int):
    import jax
    import jax.numpy as jnp
    from pymdp.agent import Agent

    a_mat, trans, log_c, init = categorical_parts()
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


# ---------------------------------------------------------------- timing


def time_jax(fn: Callable, args: Sequence[Any], repeats: int) -> tuple[float, tuple[float, float]]:
    """(compile + first call s, (median, fastest) us of ``repeats`` further calls)."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return first, (float(np.median(times)) * 1e6, float(np.min(times)) * 1e6)


def time_numpy(fn: Callable, args: Sequence[Any], repeats: int) -> tuple[float, float]:
    """(median, fastest) microseconds of ``repeats`` calls."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn(*args)
        times.append(time.perf_counter() - t0)
    return float(np.median(times)) * 1e6, float(np.min(times)) * 1e6


def machine_info() -> dict[str, Any]:
    import jax
    import scipy

    try:
        from importlib.metadata import version

        pymdp_version = version("inferactively-pymdp")
    except Exception:
        pymdp_version = None
    return {
        "platform": platform.platform(),
        "processor": platform.processor() or platform.machine(),
        "cpu_count": os.cpu_count(),
        "python": sys.version.split()[0],
        "jax": jax.__version__,
        "numpy": np.__version__,
        "scipy": scipy.__version__,
        "pymdp": pymdp_version,
        "jax_device": str(jax.devices()[0].device_kind),
        "x64": bool(jax.config.jax_enable_x64),
        "cpu_affinity": sorted(os.sched_getaffinity(0)),
    }


def compute_ratios(cases: list[dict[str, Any]]) -> list[dict[str, Any]]:
    """Speed-up of aifjax over each baseline case of the same name, per decision."""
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
                "met": bool(speedup >= target),
            }
        )
    return out


def run(quick: bool = False, log: Callable[[str], None] = print) -> dict[str, Any]:
    import jax
    import jax.numpy as jnp

    horizon = 20 if quick else HORIZON
    batches = (1, 2) if quick else (1, 8, 64, 512)
    pymdp_batches = (1, 2) if quick else (1, 400)
    repeats = 3 if quick else 50
    np_repeats = 1 if quick else 5

    means, sigmas, source = paper_params()
    machine = machine_info()
    machine["params"] = source
    machine["shapes"] = {"F": 2, "S": 6, "O": 3, "A": 2, "H": horizon, "gamma": GAMMA}
    log(f"machine: {json.dumps(machine)}")
    cases: list[dict[str, Any]] = []

    def add(
        impl: str,
        name: str,
        batch: int,
        stats: tuple[float, float],
        compile_s: float | None = None,
        variant: str | None = None,
    ):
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
            }
        )
        extra = "" if compile_s is None else f"  (first call incl. compile {compile_s:.2f} s)"
        extra += "" if variant is None else f" [{variant}]"
        log(
            f"{impl:>7} {name:<26} batch {batch:>4}: median {us:12.1f} us/call "
            f"{us / batch:10.2f} us/decision (fastest {us_min / batch:10.2f}){extra}"
        )

    rng = np.random.default_rng(0)
    ref = reference_params(means, sigmas)
    paper = (paper_model(means, sigmas), jnp.asarray(means[:, 0]))

    def variant(batch: int) -> str:
        # fewer kernels per step for one unbatched decision; matmul kernels once batched
        return "fused" if batch == 1 else "dot"

    def ref_fn(how: str, cycle: bool = True):
        one = lambda p, pr, o: reference_decision(p, pr, o, horizon, how, cycle)  # noqa: E731
        return jax.jit(jax.vmap(one, in_axes=(None, 0, 0)))

    def paper_fn(how: str):
        one = lambda p, pr, o: paper_decision(p, pr, o, horizon, how)  # noqa: E731
        return jax.jit(jax.vmap(one, in_axes=(None, 0, 0)))

    floor_fn = jax.jit(lambda p, pr, o: pr)
    controller, model = _reference_controller(horizon)
    ctrl_fn = jax.jit(
        jax.vmap(lambda p, s, o: controller.step(None, p, s, o), in_axes=(None, 0, 0))
    )
    for batch in batches:
        prior = jnp.asarray(np.broadcast_to(INITIAL, (batch, 2, 6)))
        counts = np.stack(
            [rng.uniform(0, 30, batch), rng.uniform(5, 60, batch), rng.integers(0, 3, batch)],
            axis=-1,
        )
        obs = jnp.asarray(counts[:, None, :].repeat(2, axis=1))
        c, us = time_jax(floor_fn, (ref, prior, obs), repeats)
        add("floor", "floor", batch, us, c)
        how = variant(batch)
        fn = ref_fn(how)
        c, us = time_jax(fn, (ref, prior, obs), repeats)
        add("aifjax", "aif_decision_reference", batch, us, c, how)
        scored = np.asarray(fn(ref, prior, obs)[2])
        log(f"  steps scored per rollout: median {np.median(scored):.0f} of {horizon}")
        c, us = time_jax(ref_fn(how, cycle=False), (ref, prior, obs), repeats)
        add("aifjax", "aif_decision_reference_every_step", batch, us, c, how)
        c, us = time_jax(paper_fn(how), (paper, prior, obs), repeats)
        add("aifjax", "aif_decision_paper", batch, us, c, how)
        state = jax.vmap(lambda _: controller.init(model))(jnp.arange(batch))
        o = _observation(obs)
        c, us = time_jax(ctrl_fn, (model, state, o), repeats)
        add("aifjax", "aif_reference_controller", batch, us, c)
    obs1 = np.array([[12.0, 30.0, 1.0], [25.0, 55.0, 2.0]])
    prior1 = np.stack([INITIAL, INITIAL])
    pref = np.asarray(ref.pref)
    numpy_reference_decision(means, sigmas, pref, prior1, obs1, 2)  # warm-up: scipy import
    us = time_numpy(
        numpy_reference_decision, (means, sigmas, pref, prior1, obs1, horizon), np_repeats
    )
    add("numpy", "aif_decision_reference", 1, us)

    try:
        import pymdp  # noqa: F401
    except ImportError:
        log("pymdp not installed: skipping the categorical comparison")
        have_pymdp = False
    else:
        have_pymdp = True
    for depth in (1, 3):
        name = f"categorical_step_depth{depth}"
        for batch in pymdp_batches:
            how = variant(batch)
            model, agent, step, full = aifjax_categorical(depth, how)
            state = jax.tree.map(
                lambda x, n=batch: jnp.broadcast_to(x, (n, *x.shape)), agent.init(model)
            )
            o = jnp.asarray(rng.integers(0, 6, size=(batch, 2)), dtype=jnp.int32)
            keys = jax.random.split(jax.random.key(0), batch)
            c, us = time_jax(step, (model, state, o, keys), repeats)
            add("aifjax", name, batch, us, c, how)
            if not quick:
                c, us = time_jax(full, (model, state, o, keys), repeats)
                add("aifjax", name + "_full_trace", batch, us, c, how)
            if have_pymdp:
                pagent, pstep = pymdp_categorical(depth, batch)
                pobs = [o[:, f : f + 1] for f in range(2)]
                c, us = time_jax(pstep, (pagent, pobs, pagent.D, jax.random.key(0)), repeats)
                add("pymdp", name, batch, us, c)

    ratios = compute_ratios(cases)
    numpy_us = next(c for c in cases if c["impl"] == "numpy")["us_per_decision"]
    for c in cases:
        if c["name"] == "aif_reference_controller":
            log(
                f"information: aif_reference controller vs numpy at batch {c['batch']}: "
                f"{numpy_us / c['us_per_decision']:.1f}x on medians"
            )
    for r in ratios:
        status = "met" if r["met"] else "NOT met"
        log(
            f"ratio {r['name']} vs {r['baseline']} at batch {r['batch']}: "
            f"{r['speedup']:.1f}x on medians, {r['speedup_fastest']:.1f}x on fastest repeats "
            f"(target {r['target']:.0f}x on medians, {status})"
        )
    return {"machine": machine, "cases": cases, "ratios": ratios}


def pin_cpus(spec: str) -> set[int]:
    """Set this process's CPU affinity before JAX starts its threads: JAX's CPU runtime hands each
    call between threads, and a hand-off across cores (a wake-up on another vCPU) costs tens of
    microseconds in a VM, more than a small decision itself; on one core every implementation
    (numpy, pymdp, aifjax) runs with the same cheap hand-offs. Returns the cores used."""
    allowed = sorted(os.sched_getaffinity(0))
    if spec == "all":
        return set(allowed)
    if spec == "one":
        cpus = {allowed[0]}
    else:
        try:
            cpus = {int(c) for c in spec.split(",") if c.strip()}
        except ValueError:
            msg = f"--cpus: expected 'one', 'all' or core ids like 0,1; got {spec!r}"
            raise SystemExit(msg) from None
        if not cpus or not cpus <= set(allowed):
            raise SystemExit(f"--cpus: {sorted(cpus)} not within the allowed cores {allowed}")
    os.sched_setaffinity(0, cpus)
    return cpus


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--json", type=Path, default=None, help="write the results here")
    parser.add_argument("--quick", action="store_true", help="tiny settings (for tests)")
    parser.add_argument(
        "--cpus",
        default="one",
        help="CPU affinity of the whole run (every implementation): 'one' (default: the first "
        "allowed core), 'all' (as started), or a comma list of core ids",
    )
    args = parser.parse_args(argv)
    started = os.sched_getaffinity(0)
    pin_cpus(args.cpus)
    import jax

    jax.config.update("jax_enable_x64", True)  # the paper-size decision is float64
    try:
        result = run(quick=args.quick)
    finally:
        os.sched_setaffinity(0, started)  # a caller in this process (a test) keeps its cores
    if args.json is not None:
        args.json.parent.mkdir(parents=True, exist_ok=True)
        args.json.write_text(json.dumps(result, indent=2))
    if not math.isfinite(sum(c["us_per_call"] for c in result["cases"])):
        return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
