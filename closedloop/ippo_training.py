"""Training RESCO's IPPO (traffic_control.ippo) through the environment: `vector_env` with W
simulations of a RESCO map, multi-agent form, RESCO's drq_norm observations and wait_norm rewards
(padded to the map's largest light, so each light's network sees the same arrays the sweep's
"ippo" controller gets from the driver).

Episodes run W at a time (`reset(seed=seed_base + e)`: simulation i runs episode e + i with SUMO
seed seed_base + e + i). Every tick each light samples its action from its own policy; the
transitions go into one rollout of T = ceil(1024 / W) ticks (each light 1,024 steps, RESCO's
update interval), which spans episodes (the last step of an episode is terminal); when full,
every light takes its PPO update and the rollout starts again.

Outputs in `out` (as closedloop.training's): `state.ckpt` (networks, Adam states, the partial
rollout, next episode, curve, wall time; written atomically every `checkpoint_every` episodes and
at the end; a later call with the same arguments resumes from it), `policy.ckpt` (every light's
network with the config and a summary), `curve.csv`, `curve.png`. `ship` copies them to
checkpoints/ippo/<map>/, where the registry's "ippo" loads policy.ckpt.
"""

from __future__ import annotations

import functools
import sys
import time
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from closedloop.curves import write_curve_csv
from closedloop.files import atomic_write
from closedloop.protocol import RESULTS_DIR
from closedloop.training import MAP_DIR, TrainResult, restore_run
from sumo_bridge import load_scenario, signal_plans
from traffic_control import dqn, ippo, registry
from traffic_control.idqn import Layout, TrainingProtocol, layout_meta
from traffic_control.network import plan_arrays

CURVE = ("episode", "seed", "reward", "n_ticks", "loss", "entropy", "updates", "wall_s")
SHIPPED = ("policy.ckpt", "curve.csv", "curve.png")


def ippo_out(map_name: str) -> Path:
    return RESULTS_DIR / "ippo" / map_name


def shipped_dir(map_name: str) -> Path:
    """Where the registry's "ippo" finds a map's policy: checkpoints/ippo/<map>/."""
    return registry.network_checkpoint_path("ippo", map_name).parent


def _map_plans(map_name: str, scenario: int):
    path = MAP_DIR / f"{map_name}.toml"
    if not path.is_file():
        known = ", ".join(sorted(p.stem for p in MAP_DIR.glob("*.toml")))
        raise ValueError(f"unknown map {map_name!r}; known maps: {known}")
    plans = signal_plans(load_scenario(path).with_disturbances(f"S{scenario}"))
    return plans, plan_arrays(plans)


def train_ippo(
    map_name: str,
    *,
    episodes: int | None = None,
    workers: int | None = None,
    out: Path | None = None,
    cfg: ippo.IPPOConfig | None = None,
    protocol: TrainingProtocol | None = None,
    max_decisions: int | None = None,
    stop_after: int | None = None,
    progress: bool = True,
    timeout_s: float = 300.0,
) -> TrainResult:
    """Train IPPO on `map_name` up to `episodes` (rounded up to whole chunks of W), resuming
    from `out`/state.ckpt if present (also with more episodes than before: it continues).
    `max_decisions` cuts every episode to that many decisions (smoke tests; recorded in the
    checkpoint); `stop_after` stops this call after that many episodes (an interruption, for
    tests); a worker silent for `timeout_s` is dead."""
    from sumo_bridge.env import vector_env

    if cfg is None or protocol is None:
        file_cfg, file_protocol = ippo.load_config()
        cfg, protocol = cfg or file_cfg, protocol or file_protocol
    episodes = protocol.episodes_for(map_name) if episodes is None else episodes
    w = protocol.workers if workers is None else workers
    if not isinstance(episodes, int) or episodes < 1:
        raise ValueError(f"episodes must be a positive int, got {episodes!r}")
    if not isinstance(w, int) or w < 1:
        raise ValueError(f"workers must be a positive int, got {w!r}")
    out = Path(out) if out is not None else ippo_out(map_name)
    light_plans, plans = _map_plans(map_name, protocol.scenario)
    layout = Layout.of(plans)
    valid = jnp.asarray(plans.valid, bool)
    ticks_per_rollout = cfg.rollout_ticks(w)
    # PPO has no schedule over the episodes, so a run may be extended: `episodes` is not part of
    # what a resume must match (a later call with more episodes continues the same training).
    run_id = {"map": map_name, "scenario": protocol.scenario, "seed_base": protocol.seed_base,
              "init_seed": protocol.init_seed, "max_decisions": max_decisions, "workers": w,
              "layout": layout_meta(layout)}  # fmt: skip

    k_init, k_run = jax.random.split(jax.random.key(protocol.init_seed))
    state = ippo.train_init(k_init, cfg, layout)
    buf = jax.tree.map(np.array, ippo.rollout_init(layout, ticks_per_rollout, w))  # writable
    pos, next_episode, wall_before = 0, 0, 0.0
    curve: list[dict[str, Any]] = []
    state_path = out / "state.ckpt"
    if state_path.exists():
        template = {"train": state, "rollout": buf, "pos": np.int64(0)}
        restored, meta = restore_run(state_path, cfg, template, run_id)
        state, pos = restored["train"], int(restored["pos"])
        buf = jax.tree.map(np.array, restored["rollout"])  # writable host copies
        curve, next_episode = list(meta["curve"]), int(meta["next_episode"])
        wall_before = float(meta["wall_s"])
        if progress:
            print(f"resuming ippo on {map_name} from {state_path} at episode {next_episode}",
                  file=sys.stderr)  # fmt: skip

    act = jax.jit(functools.partial(ippo.act, cfg, layout))
    update = jax.jit(functools.partial(ippo.update, cfg, layout))
    t_session = time.monotonic()
    episodes_run, last_saved = 0, next_episode

    def wall() -> float:
        return wall_before + (time.monotonic() - t_session)

    def save() -> None:
        meta = {"run": run_id, "next_episode": next_episode, "curve": curve, "wall_s": wall()}
        write_curve_csv(out / "curve.csv", curve, CURVE)
        atomic_write(state_path, dqn.checkpoint_to_bytes(
            cfg, {"train": state, "rollout": buf, "pos": np.int64(pos)}, meta))  # fmt: skip

    options: dict[str, Any] = {"observation_fn": "drq", "reward_fn": "wait_norm", "padded": True,
                               "timeout_s": timeout_s}  # fmt: skip
    if max_decisions is not None:
        sc = load_scenario(MAP_DIR / f"{map_name}.toml")
        options["num_seconds"] = max_decisions * sc.simulation.decision_interval
    agents = [p.tls_id for p in light_plans]
    env = None  # no simulation when the run is already as long as asked
    if next_episode < episodes:
        env = vector_env(f"resco/{map_name}", num_envs=w, disturbances=f"S{protocol.scenario}",
                         multi_agent=True, **options)  # fmt: skip
        if env.possible_agents != agents:
            env.close()
            raise RuntimeError(f"{map_name}: the env's agents {env.possible_agents} are not the "
                               f"plans' lights {agents}")  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    try:
        while next_episode < episodes and (stop_after is None or episodes_run < stop_after):
            seed = protocol.seed_base + next_episode
            obs, _ = env.reset(seed=seed)
            drq = np.stack([obs[a] for a in agents], axis=1)  # (W, L, N, 5)
            reward_sum, n_ticks, losses, entropies = np.zeros(w), 0, [], []
            key = jax.random.fold_in(k_run, next_episode)
            over = False
            while not over:
                k_act, k_upd = jax.random.split(jax.random.fold_in(key, n_ticks))
                a, logp = act(k_act, state.params, jnp.asarray(drq), valid)
                a_np = np.asarray(a)
                obs, rewards, _, truncs, _ = env.step({x: a_np[:, i] for i, x in enumerate(agents)})
                r = np.stack([rewards[x] for x in agents], axis=1).astype(np.float32)
                over = bool(truncs[agents[0]].all())
                buf.drq[pos], buf.action[pos], buf.logp[pos] = drq, a_np, np.asarray(logp)
                buf.reward[pos], buf.terminal[pos], buf.stored[pos] = r, over, True
                drq = np.stack([obs[x] for x in agents], axis=1)
                reward_sum += r.sum(axis=1)
                n_ticks += 1
                pos += 1
                if pos == ticks_per_rollout:
                    rollout = jax.tree.map(jnp.asarray, buf)
                    state, m = update(k_upd, state, valid, rollout, jnp.asarray(drq))
                    losses.append(float(m.loss))
                    entropies.append(float(m.entropy))
                    pos = 0
            for i in range(w):
                curve.append({
                    "episode": next_episode + i, "seed": seed + i,
                    "reward": round(float(reward_sum[i]), 3), "n_ticks": n_ticks,
                    "loss": round(float(np.mean(losses)), 5) if losses else "",
                    "entropy": round(float(np.mean(entropies)), 5) if entropies else "",
                    "updates": int(state.updates), "wall_s": round(wall(), 2),
                })  # fmt: skip
            next_episode += w
            episodes_run += w
            if progress:
                last = curve[-1]
                print(f"ippo {map_name}: episode {last['episode'] + 1}/{episodes} reward "
                      f"{np.mean(reward_sum):.1f} updates {last['updates']} wall "
                      f"{last['wall_s']:.0f} s", file=sys.stderr)  # fmt: skip
            if next_episode - last_saved >= protocol.checkpoint_every:
                save()
                last_saved = next_episode
    finally:
        if env is not None:  # an interruption keeps the last state.ckpt (at an episode's end)
            env.close()
    save()
    total = wall()
    if next_episode >= episodes:
        write_png(out / "curve.png", curve, f"IPPO training, {map_name} S{protocol.scenario}")
        tail = curve[-10:]
        summary = {"run": run_id, "wall_s": total, "updates": int(state.updates),
                   "layout": layout_meta(layout), "episodes": next_episode,
                   "last_10_reward_mean": float(np.mean([r["reward"] for r in tail]))}  # fmt: skip
        atomic_write(out / "policy.ckpt", dqn.checkpoint_to_bytes(cfg, state.params, summary))
    return TrainResult(state, curve, total, total - wall_before, episodes_run)


def write_png(path: Path, rows: list[dict[str, Any]], title: str) -> None:
    """Episode reward and the updates' entropy per episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = np.array([r["episode"] for r in rows])
    fig, axes = plt.subplots(2, 1, figsize=(7, 5), sharex=True)
    labels = ("episode reward (wait_norm)", "policy entropy")
    for ax, key, label in zip(axes, ("reward", "entropy"), labels, strict=True):
        y = np.array([np.nan if r[key] == "" else r[key] for r in rows], float)
        ax.plot(ep, y, lw=1.0)
        ax.set_ylabel(label)
        ax.grid(alpha=0.3)
    axes[-1].set_xlabel("episode")
    axes[0].set_title(title)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def ship(out: Path, map_name: str) -> Path:
    """Copy a finished training's policy.ckpt, curve.csv, curve.png to checkpoints/ippo/<map>/."""
    out, target = Path(out), shipped_dir(map_name)
    if not (out / "policy.ckpt").exists():
        raise FileNotFoundError(f"{out}: training is not finished (no policy.ckpt)")
    target.mkdir(parents=True, exist_ok=True)
    for name in SHIPPED:
        atomic_write(target / name, (out / name).read_bytes())
    return target / "policy.ckpt"
