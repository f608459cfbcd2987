"""IPPO on any RESCO network (RESCO.md 8): an independent PPO actor-critic per light.

Shapes: L lights, N observed lanes, P actions (greens), padded to the map's largest light by the
`PhasePlan` (lane_mask, valid); W simulations in lockstep; T ticks of a rollout; M minibatch.

- Observation `drq_norm` per light, (N, 5) (traffic_control.idqn.drq_norm: RESCO's state, padded
  rows 0); reward `wait_norm` per light (idqn.wait_norm). The same arrays the sweep's driver and
  `sumo_bridge.env`'s "drq" observation give, so a policy trained through the env runs in the sweep.
- Network per light (RESCO's, LeCun-normal init, zero biases): Conv2d(1 -> 64, 2x2, valid) -> ReLU
  -> flatten -> Dense 64 -> ReLU -> Dense 64 -> ReLU, then a policy head Dense P (gain 1e-2) +
  softmax over the light's valid greens, and a value head Dense 1. Independent: each light has its
  own weights and Adam state (the params carry a leading L; every function here is written for one
  light and vmapped over L).
- PPO (pfrl's, RESCO's hyperparameters, configs/models/ippo.toml): one update per light after
  every `update_interval` (1,024) of its steps (T = ceil(1024 / W) lockstep ticks); GAE (gamma
  0.99, lambda 0.95) with values of the current weights, the episode's last step terminal; 4
  epochs of minibatches of 256 over the shuffled rollout; clipped ratio (0.1); advantages
  standardised over the rollout; value loss mean squared error (coefficient 1); entropy bonus
  0.001; gradients clipped to global norm 0.5; Adam 2.5e-4 (eps 1e-5).
- Acting: sampled from the policy, in training and in the registry's "ippo" controller (with the
  driver's keys, so a seed replays): RESCO scores IPPO by its training episodes, which sample.
  `make_ippo(greedy=True)` takes the most likely valid green instead.
"""

from __future__ import annotations

import functools
import math
from pathlib import Path
from typing import Annotated, Any, NamedTuple

import flax.linen as nn
import jax
import jax.numpy as jnp
import msgspec
import numpy as np
import optax

from sumo_bridge.config import ConfigError, decode, read_toml
from sumo_bridge.resources import config_dir
from traffic_control import dqn
from traffic_control.controller import Controller
from traffic_control.idqn import Layout, TrainingProtocol, drq_norm, layout_meta
from traffic_control.network import LaneObs, PhasePlan, first_best

Array = jax.Array

DEFAULT_CONFIG = config_dir("models", "ippo.toml")

Positive = Annotated[int, msgspec.Meta(ge=1)]
PositiveFloat = Annotated[float, msgspec.Meta(gt=0.0)]
NonNegative = Annotated[float, msgspec.Meta(ge=0.0)]
Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]


class _Fields(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    channels: Positive = 64  # Conv2d(1 -> channels, 2x2)
    hidden: Annotated[tuple[Positive, ...], msgspec.Meta(min_length=1)] = (64, 64)
    policy_gain: PositiveFloat = 1e-2  # LeCun-normal gain of the policy head
    learning_rate: PositiveFloat = 2.5e-4
    adam_eps: PositiveFloat = 1e-5
    clip_eps: PositiveFloat = 0.1
    update_interval: Positive = 1024  # agent steps per light between updates
    minibatch_size: Positive = 256
    epochs: Positive = 4
    standardize_advantages: bool = True
    entropy_coef: NonNegative = 0.001
    value_coef: NonNegative = 1.0
    max_grad_norm: PositiveFloat = 0.5
    gamma: Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)] = 0.99
    lam: Unit = 0.95  # GAE's lambda


class IPPOConfig(_Fields, frozen=True):
    """IPPO hyperparameters; the defaults are RESCO's (RESCO.md 8). Hashable (static under jit)."""

    def __post_init__(self) -> None:
        decode(msgspec.structs.asdict(self), _Fields, "IPPOConfig")
        for name in self.__struct_fields__:
            value = getattr(self, name)
            if isinstance(value, float) and not math.isfinite(value):
                raise ConfigError(f"IPPOConfig: {name} must be finite, got {value!r}")
        if self.minibatch_size > self.update_interval:
            raise ConfigError(
                f"IPPOConfig: minibatch_size ({self.minibatch_size}) exceeds update_interval "
                f"({self.update_interval})"
            )

    def replace(self, **changes: Any) -> IPPOConfig:
        return msgspec.structs.replace(self, **changes)

    def rollout_ticks(self, n_sims: int) -> int:
        """T: lockstep ticks of W simulations that give each light `update_interval` steps."""
        return -(-self.update_interval // n_sims)


class _ModelFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    ippo: IPPOConfig = msgspec.field(default_factory=IPPOConfig)
    training: TrainingProtocol = msgspec.field(default_factory=TrainingProtocol)


def load_config(path: str | Path = DEFAULT_CONFIG) -> tuple[IPPOConfig, TrainingProtocol]:
    """(`[ippo]`, `[training]`) of an IPPO model TOML; errors name the file and the field."""
    spec = decode(read_toml(path, "IPPO model"), _ModelFile, str(path))
    return spec.ippo, spec.training


# ---------------------------------------------------------------------------------------------
# Network (one light)


def _lecun(gain: float = 1.0) -> Any:
    return nn.initializers.variance_scaling(gain * gain, "fan_in", "normal")


class ActorCritic(nn.Module):
    """RESCO's IPPO network on one (N, 5) state, or a batch (..., N, 5) -> logits (..., P),
    value (...)."""

    actions: int
    channels: int = 64
    hidden: tuple[int, ...] = (64, 64)
    policy_gain: float = 1e-2

    @nn.compact
    def __call__(self, drq: Array) -> tuple[Array, Array]:
        lead = drq.shape[:-2]
        x = jnp.asarray(drq, jnp.float32).reshape(-1, *drq.shape[-2:], 1)
        x = nn.Conv(self.channels, (2, 2), padding="VALID", kernel_init=_lecun())(x)
        x = nn.relu(x).reshape(x.shape[0], -1)
        for width in self.hidden:
            x = nn.relu(nn.Dense(width, kernel_init=_lecun())(x))
        logits = nn.Dense(self.actions, kernel_init=_lecun(self.policy_gain))(x)
        value = nn.Dense(1, kernel_init=_lecun())(x)
        return logits.reshape(*lead, self.actions), value.reshape(lead)


def _module(cfg: IPPOConfig, layout: Layout) -> ActorCritic:
    return ActorCritic(layout.actions, cfg.channels, tuple(cfg.hidden), cfg.policy_gain)


def network_init(key: Array, cfg: IPPOConfig, layout: Layout) -> Any:
    """Fresh variables of every light's network, stacked (leading L)."""
    drq = jnp.zeros((layout.lanes, 5), jnp.float32)
    keys = jax.random.split(key, layout.lights)
    return jax.vmap(lambda k: _module(cfg, layout).init(k, drq))(keys)


def policy_value(
    cfg: IPPOConfig, layout: Layout, params: Any, drq: Array, valid: Array
) -> tuple[Array, Array]:
    """One light's (log-probabilities (..., P), -inf on invalid greens; value (...))."""
    logits, value = _module(cfg, layout).apply(params, drq)
    logits = jnp.where(jnp.asarray(valid, bool), logits, -jnp.inf)
    return jax.nn.log_softmax(logits, axis=-1), value


# ---------------------------------------------------------------------------------------------
# PPO: state, acting, rollout, update


class TrainState(NamedTuple):
    """Every light's network and Adam state (leading L), and the count of updates."""

    params: Any
    opt_state: Any
    updates: Array  # () int32


class Rollout(NamedTuple):
    """T lockstep ticks of W simulations, every light; `stored` masks ticks that are no
    transition (a reset step of the autoreset, a finished simulation)."""

    drq: Array  # (T, W, L, N, 5)
    action: Array  # (T, W, L) int32
    logp: Array  # (T, W, L) log-probability at acting time
    reward: Array  # (T, W, L) for that action
    terminal: Array  # (T, W) bool: the episode ended with this step
    stored: Array  # (T, W) bool


class UpdateMetrics(NamedTuple):
    loss: Array  # () mean over lights, epochs and minibatches
    policy_loss: Array
    value_loss: Array
    entropy: Array
    approx_kl: Array


def optimizer(cfg: IPPOConfig) -> optax.GradientTransformation:
    clip = optax.clip_by_global_norm(cfg.max_grad_norm)
    return optax.chain(clip, optax.adam(cfg.learning_rate, eps=cfg.adam_eps))


def train_init(key: Array, cfg: IPPOConfig, layout: Layout) -> TrainState:
    params = network_init(key, cfg, layout)
    return TrainState(params, jax.vmap(optimizer(cfg).init)(params), jnp.zeros((), jnp.int32))


def act(
    cfg: IPPOConfig, layout: Layout, key: Array, params: Any, drq: Array, valid: Array
) -> tuple[Array, Array]:
    """Sampled actions (W, L) int32 and their log-probabilities (W, L) for states drq
    (W, L, N, 5) under every light's own network; `valid` (L, P)."""
    keys = jax.random.split(key, layout.lights)

    def one_light(k, p, x, v):  # x (W, N, 5)
        logp, _ = policy_value(cfg, layout, p, x, v)
        a = jax.random.categorical(k, logp, axis=-1)
        return a.astype(jnp.int32), jnp.take_along_axis(logp, a[:, None], -1)[:, 0]

    a, lp = jax.vmap(one_light, in_axes=(0, 0, 1, 0))(keys, params, drq, valid)
    return a.T, lp.T


def greedy(cfg: IPPOConfig, layout: Layout, params: Any, drq: Array, valid: Array) -> Array:
    """(W, L) int32: each light's most likely valid green (first on a tie)."""

    def one_light(p, x, v):
        logp, _ = policy_value(cfg, layout, p, x, v)
        return jax.vmap(first_best, in_axes=(0, None))(logp, jnp.asarray(v, bool))

    return jax.vmap(one_light, in_axes=(0, 1, 0))(params, drq, valid).T


def gae(
    reward: Array, value: Array, next_value: Array, terminal: Array, stored: Array,
    gamma: float, lam: float,
) -> Array:  # fmt: skip
    """Generalised advantage estimates (T, ...) of one trajectory per trailing index: value (T,
    ...) of each state, next_value (T, ...) of the state after it (not used where terminal).
    A tick that is not `stored` neither contributes nor carries the trace across it."""
    cont = jnp.where(terminal, 0.0, 1.0)

    def back(carry, x):
        r, v, nv, c, s = x
        delta = r + gamma * c * nv - v
        adv = delta + gamma * lam * c * carry
        adv = jnp.where(s, adv, 0.0)
        return adv, adv

    _, adv = jax.lax.scan(back, jnp.zeros_like(value[0]),
                          (reward, value, next_value, cont, stored), reverse=True)  # fmt: skip
    return adv


def _ppo_loss(cfg, layout, params, drq, valid, action, logp_old, adv, target, weight):
    logp_all, value = policy_value(cfg, layout, params, drq, valid)
    logp = jnp.take_along_axis(logp_all, action[:, None], -1)[:, 0]
    ratio = jnp.exp(logp - logp_old)
    clipped = jnp.clip(ratio, 1.0 - cfg.clip_eps, 1.0 + cfg.clip_eps)
    n = jnp.maximum(weight.sum(), 1.0)
    policy_loss = -(jnp.minimum(ratio * adv, clipped * adv) * weight).sum() / n
    value_loss = (jnp.square(value - target) * weight).sum() / n
    safe = jnp.where(jnp.asarray(valid, bool), logp_all, 0.0)  # no 0 * -inf in the gradient
    entropy = (-(jnp.exp(logp_all) * safe).sum(-1) * weight).sum() / n
    loss = policy_loss + cfg.value_coef * value_loss - cfg.entropy_coef * entropy
    kl = ((logp_old - logp) * weight).sum() / n
    return loss, (policy_loss, value_loss, entropy, kl)


def _update_light(cfg, layout, key, params, opt_state, valid, data):
    """PPO's epochs on one light's rollout: data = (drq (S, N, 5), action, logp, reward (S,),
    next_drq, terminal, stored), S = T W samples in trajectory-major order (W, T)."""
    drq, action, logp_old, reward, next_drq, terminal, stored, t = data
    _, value = policy_value(cfg, layout, params, drq, valid)
    _, next_value = policy_value(cfg, layout, params, next_drq, valid)
    shape = (-1, t)  # (W, T): one trajectory per simulation
    adv = jax.vmap(lambda *a: gae(*a, cfg.gamma, cfg.lam))(
        *(x.reshape(shape) for x in (reward, value, next_value, terminal, stored))
    ).reshape(-1)
    target = adv + value
    weight = stored.astype(jnp.float32)
    if cfg.standardize_advantages:
        n = jnp.maximum(weight.sum(), 1.0)
        mean = (adv * weight).sum() / n
        std = jnp.sqrt((jnp.square(adv - mean) * weight).sum() / n)
        adv = (adv - mean) / (std + 1e-8)
    samples = drq.shape[0]
    m = min(cfg.minibatch_size, samples)
    n_mb = samples // m
    tx = optimizer(cfg)
    grad_fn = jax.value_and_grad(functools.partial(_ppo_loss, cfg, layout), has_aux=True)

    def minibatch(carry, idx):
        params, opt_state = carry
        args = (drq[idx], valid, action[idx], logp_old[idx], adv[idx], target[idx], weight[idx])
        (loss, aux), grads = grad_fn(params, *args)
        updates, opt_state = tx.update(grads, opt_state, params)
        return (optax.apply_updates(params, updates), opt_state), (loss, *aux)

    def epoch(carry, k):
        perm = jax.random.permutation(k, samples)[: n_mb * m].reshape(n_mb, m)
        return jax.lax.scan(minibatch, carry, perm)

    (params, opt_state), stats = jax.lax.scan(epoch, (params, opt_state),
                                              jax.random.split(key, cfg.epochs))  # fmt: skip
    return params, opt_state, tuple(jnp.mean(s) for s in stats)


def update(
    cfg: IPPOConfig, layout: Layout, key: Array, state: TrainState, valid: Array,
    rollout: Rollout, last_drq: Array,
) -> tuple[TrainState, UpdateMetrics]:  # fmt: skip
    """One PPO update of every light on a full rollout; `last_drq` (W, L, N, 5) is the state
    after the rollout's last tick (its value bootstraps the unfinished trajectories)."""
    t, w = rollout.action.shape[:2]
    next_drq = jnp.concatenate([rollout.drq[1:], last_drq[None]], axis=0)

    def per_light(x):  # (T, W, L, ...) -> (L, W T, ...) trajectory-major
        x = jnp.moveaxis(x, 2, 0)
        x = jnp.swapaxes(x, 1, 2)
        return x.reshape(x.shape[0], t * w, *x.shape[3:])

    def per_sim(x):  # (T, W) -> (L, W T)
        return jnp.broadcast_to(x.T.reshape(-1), (layout.lights, t * w))

    data = (per_light(rollout.drq), per_light(rollout.action), per_light(rollout.logp),
            per_light(rollout.reward), per_light(next_drq), per_sim(rollout.terminal),
            per_sim(rollout.stored))  # fmt: skip
    keys = jax.random.split(key, layout.lights)
    params, opt_state, stats = jax.vmap(
        lambda k, p, o, v, *d: _update_light(cfg, layout, k, p, o, v, (*d, t))
    )(keys, state.params, state.opt_state, valid, *data)
    metrics = UpdateMetrics(*(jnp.mean(s) for s in stats))
    return TrainState(params, opt_state, state.updates + 1), metrics


def rollout_init(layout: Layout, ticks: int, n_sims: int) -> Rollout:
    """An empty rollout buffer of T ticks of W simulations."""
    tw, twl = (ticks, n_sims), (ticks, n_sims, layout.lights)
    return Rollout(
        drq=jnp.zeros((*twl, layout.lanes, 5), jnp.float32),
        action=jnp.zeros(twl, jnp.int32),
        logp=jnp.zeros(twl, jnp.float32),
        reward=jnp.zeros(twl, jnp.float32),
        terminal=jnp.zeros(tw, bool),
        stored=jnp.zeros(tw, bool),
    )


def drq_of(obs: LaneObs, plans: PhasePlan) -> Array:
    """(..., L, N, 5) every light's drq_norm state from lane arrays (..., L, N)."""
    lead = np.ndim(obs.queue) - 2
    f = jax.vmap(drq_norm)
    for _ in range(lead):
        f = jax.vmap(f, in_axes=(0, None))
    return f(obs, plans.lane_mask)


# ---------------------------------------------------------------------------------------------
# The greedy network controller and its params from a checkpoint


class IPPOParams(NamedTuple):
    """Per light (leading L when built by `ippo_params`): the light's own network and plan."""

    net: Any
    plan: PhasePlan


class IPPOState(NamedTuple):
    """No carried state."""


class IPPOTrace(NamedTuple):
    logp: Array  # (P,) the policy's log-probabilities, -inf on invalid greens
    value: Array  # () the critic's value


def make_ippo(cfg: IPPOConfig | None = None, greedy: bool = False) -> Controller:
    """The "ippo" network controller: each light's green drawn from its policy with the
    driver's key (as RESCO scores IPPO: its episodes act by sampling), or with `greedy` the most
    likely valid green (an under-trained, near-uniform policy's argmax barely switches)."""
    cfg = load_config()[0] if cfg is None else cfg

    def step(key: Array, params: IPPOParams, state: IPPOState, obs: LaneObs):
        plan = params.plan
        layout = Layout(lights=1, lanes=plan.lane_mask.shape[-1], actions=plan.valid.shape[-1])
        logp, value = policy_value(cfg, layout, params.net, drq_norm(obs, plan.lane_mask),
                                   plan.valid)  # fmt: skip
        if greedy:
            action = first_best(logp, jnp.asarray(plan.valid, bool))
        else:
            action = jax.random.categorical(key, logp).astype(jnp.int32)
        return state, action, IPPOTrace(logp=logp, value=value)

    return Controller(name="ippo", light_policy="every_tick", init=lambda _: IPPOState(),
                      step=step)  # fmt: skip


def load_network(
    path: str | Path, plans: PhasePlan, cfg: IPPOConfig | None = None
) -> tuple[Any, dict[str, Any]]:
    """(every light's network variables (leading L), meta) of a policy checkpoint for a map with
    these plans; another config is an error naming the fields, another layout one naming sizes."""
    cfg = load_config()[0] if cfg is None else cfg
    layout = Layout.of(plans)
    _, meta = dqn.checkpoint_config(Path(path).read_bytes())
    stored = meta.get("layout")
    if stored is not None and stored != layout_meta(layout):
        raise ValueError(
            f"{path}: trained for a map of layout {stored}, these plans are {layout_meta(layout)}"
        )
    return dqn.load_checkpoint(path, cfg, network_init(jax.random.key(0), cfg, layout))


def ippo_params(plans: PhasePlan, path: str | Path, cfg: IPPOConfig | None = None) -> IPPOParams:
    """The "ippo" controller's params for every light of a map (leading L) from a checkpoint."""
    net, _ = load_network(path, plans, cfg)
    return IPPOParams(net=net, plan=jax.tree.map(jnp.asarray, plans))
