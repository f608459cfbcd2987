"""IDQN on any RESCO network (RESCO.md 8) with one Q-network shared by every light of the map.

Shapes: L lights, N observed lanes, P actions (greens), padded to the map's largest light by the
`PhasePlan` (lane_mask, valid); O = 5 N + P + L the stored vector; W simulations in lockstep;
B minibatch.

- Observation `drq_norm` per lane row n of a light (RESCO.md 8): [1 if n equals the current green's
  index else 0, approach / 28, wait / 28, queue / 28, sum speed / 20 / 28]; padded rows are 0 (a
  green index past the light's lanes puts the one-hot on no row, as in RESCO).
- Reward `wait_norm` per light: clip(-sum_lanes wait / 224, -4, 4), float32.
- Network (RESCO's trunk): Conv2d(1 -> 64, 2x2, valid) -> ReLU -> flatten -> Dense 64 -> ReLU ->
  Dense 64 -> ReLU -> Dense P, PyTorch's default initialisation (U(+-1/sqrt(fan_in)) for weights
  and biases). One set of weights for all lights; with `light_input` the light's one-hot (L,) is
  appended to the flattened conv features, so the shared network can tell lights apart.
- The stored vector per light is [drq (5 N), valid (P), one-hot (L)]: the replay buffer of
  `traffic_control.dqn` holds it unchanged, and the TD target's max over a' reads the valid mask.
- Learning (RESCO's hyperparameters, configs/models/idqn.toml): Adam 1e-3 (eps 1e-8), Huber TD
  loss, gamma 0.99, no double DQN, hard target copy every 500 updates, uniform replay. A shared
  network sees L transitions per tick: with `per_light` the capacity (10,000), the minibatch (32)
  and the learning start (32) are per light, i.e. x L, and there is one update per simulation and
  tick; so each tick's gradient is the mean over the 32 L samples RESCO's L agents would draw, and
  the network takes one step per tick, as each RESCO agent does (the target copy every 500 steps
  and the epsilon horizon then count agent steps as RESCO does).
- Exploration: epsilon linear from 1 to 0 over 80 % of the episodes' agent steps, uniform over the
  light's valid greens; the last decision of an episode is stored as terminal.
"""

from __future__ import annotations

import dataclasses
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
from traffic_control.dqn.replay import Transition
from traffic_control.network import LaneObs, PhasePlan, first_best

Array = jax.Array

DEFAULT_CONFIG = config_dir("models", "idqn.toml")
FEATURES: tuple[str, ...] = ("phase", "approach", "wait", "queue", "speed")
NORM = 28.0  # RESCO's drq_norm divisor
SPEED_NORM = 20.0
REWARD_NORM = 224.0
REWARD_CLIP = 4.0

Positive = Annotated[int, msgspec.Meta(ge=1)]
Unit = Annotated[float, msgspec.Meta(ge=0.0, le=1.0)]


IDQNConfigError = ConfigError  # the old name


class _Fields(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    channels: Positive = 64  # Conv2d(1 -> channels, 2x2)
    hidden: Annotated[tuple[Positive, ...], msgspec.Meta(min_length=1)] = (64, 64)
    light_input: bool = True  # append the light's one-hot to the conv features
    buffer_capacity: Positive = 10_000
    batch_size: Positive = 32
    learning_starts: Positive = 32
    per_light: bool = True  # capacity, batch and learning start are per light (x L)
    learning_rate: Annotated[float, msgspec.Meta(gt=0.0)] = 1e-3
    adam_eps: Annotated[float, msgspec.Meta(gt=0.0)] = 1e-8
    gamma: Annotated[float, msgspec.Meta(ge=0.0, lt=1.0)] = 0.99
    huber: bool = True
    target_sync: Positive = 500  # updates between hard copies online -> target
    eps_start: Unit = 1.0
    eps_end: Unit = 0.0
    eps_decay_fraction: Unit = 0.8  # of the episodes' agent steps


class IDQNConfig(_Fields, frozen=True):
    """IDQN hyperparameters; the defaults are RESCO's (RESCO.md 8). Hashable (static under jit)."""

    def __post_init__(self) -> None:
        decode(msgspec.structs.asdict(self), _Fields, "IDQNConfig")
        for name in self.__struct_fields__:
            value = getattr(self, name)
            if isinstance(value, float) and not math.isfinite(value):
                raise IDQNConfigError(f"IDQNConfig: {name} must be finite, got {value!r}")
        if self.learning_starts > self.buffer_capacity:
            raise IDQNConfigError(
                f"IDQNConfig: learning_starts ({self.learning_starts}) exceeds buffer_capacity "
                f"({self.buffer_capacity})"
            )

    def replace(self, **changes: Any) -> IDQNConfig:
        return msgspec.structs.replace(self, **changes)

    def scaled(self, lights: int) -> tuple[int, int, int]:
        """(buffer capacity, minibatch, learning start) for a map of ``lights`` lights."""
        k = lights if self.per_light else 1
        return self.buffer_capacity * k, self.batch_size * k, self.learning_starts * k


class TrainingProtocol(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """The `[training]` table of closedloop.training.train_network."""

    scenario: Annotated[int, msgspec.Meta(ge=0, le=4)] = 0  # S0: RESCO's clean detectors
    seed_base: int = 42000  # episode e uses SUMO seed seed_base + e (not an evaluation seed)
    init_seed: int = 0
    checkpoint_every: Positive = 5
    workers: Positive = 2
    default_episodes: Positive = 100  # RESCO's
    episodes: dict[str, Positive] = msgspec.field(default_factory=dict)  # per map

    def episodes_for(self, map_name: str) -> int:
        return self.episodes.get(map_name, self.default_episodes)

    def replace(self, **changes: Any) -> TrainingProtocol:
        return msgspec.structs.replace(self, **changes)


class _ModelFile(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    idqn: IDQNConfig = msgspec.field(default_factory=IDQNConfig)
    training: TrainingProtocol = msgspec.field(default_factory=TrainingProtocol)


def load_config(path: str | Path = DEFAULT_CONFIG) -> tuple[IDQNConfig, TrainingProtocol]:
    """(`[idqn]`, `[training]`) of an IDQN model TOML; errors name the file and the field."""
    spec = decode(read_toml(path, "IDQN model"), _ModelFile, str(path))
    return spec.idqn, spec.training


# ---------------------------------------------------------------------------------------------
# Observation, reward, stored vector


@dataclasses.dataclass(frozen=True)
class Layout:
    """A map's padded sizes (static)."""

    lights: int  # L
    lanes: int  # N
    actions: int  # P

    @property
    def obs_dim(self) -> int:
        return 5 * self.lanes + self.actions + self.lights

    @classmethod
    def of(cls, plans: PhasePlan) -> Layout:
        lights, actions = np.shape(plans.valid)
        return cls(
            lights=int(lights), lanes=int(np.shape(plans.lane_mask)[1]), actions=int(actions)
        )


def drq_norm(obs: LaneObs, lane_mask: Array) -> Array:
    """(N, 5) RESCO's drq_norm state of one light (RESCO.md 8), float32; padded rows 0."""
    mask = jnp.asarray(lane_mask, bool)
    n = mask.shape[0]
    phase = (jnp.arange(n) == jnp.asarray(obs.phase)) & mask
    f = functools.partial(jnp.asarray, dtype=jnp.float32)
    cols = (
        phase.astype(jnp.float32),
        f(obs.approach) / NORM,
        f(obs.wait) / NORM,
        f(obs.queue) / NORM,
        f(obs.speed) / SPEED_NORM / NORM,
    )
    return jnp.where(mask[:, None], jnp.stack(cols, axis=-1), 0.0)


def wait_norm(obs: LaneObs, lane_mask: Array) -> Array:
    """() RESCO's wait_norm reward of one light: clip(-sum_lanes wait / 224, -4, 4), float32."""
    wait = jnp.where(jnp.asarray(lane_mask, bool), jnp.asarray(obs.wait, jnp.float32), 0.0)
    return jnp.clip(-wait.sum() / REWARD_NORM, -REWARD_CLIP, REWARD_CLIP).astype(jnp.float32)


def obs_vector(obs: LaneObs, plan: PhasePlan, light: Array) -> Array:
    """(O,) the stored vector of one light: [drq_norm (5 N), valid (P), light one-hot (L)]."""
    return jnp.concatenate(
        [
            drq_norm(obs, plan.lane_mask).reshape(-1),
            jnp.asarray(plan.valid, jnp.float32),
            jnp.asarray(light, jnp.float32),
        ]
    )


def split_vector(vec: Array, layout: Layout) -> tuple[Array, Array, Array]:
    """(drq (..., N, 5), valid (..., P) bool, one-hot (..., L)) of stored vectors (..., O)."""
    n5 = 5 * layout.lanes
    drq = vec[..., :n5].reshape(*vec.shape[:-1], layout.lanes, 5)
    valid = vec[..., n5 : n5 + layout.actions] > 0.5
    return drq, valid, vec[..., n5 + layout.actions :]


# ---------------------------------------------------------------------------------------------
# Network


def _torch_init(key: Array, shape: tuple[int, ...], dtype: Any, fan_in: int) -> Array:
    bound = 1.0 / math.sqrt(fan_in)
    return jax.random.uniform(key, shape, dtype, -bound, bound)


def _torch_kernel(key: Array, shape: tuple[int, ...], dtype: Any = jnp.float32) -> Array:
    return _torch_init(key, shape, dtype, int(np.prod(shape[:-1])))  # fan_in: all but out


class _Dense(nn.Module):
    features: int

    @nn.compact
    def __call__(self, x: Array) -> Array:
        fan_in = x.shape[-1]
        bias = functools.partial(_torch_init, fan_in=fan_in)
        return nn.Dense(self.features, kernel_init=_torch_kernel, bias_init=bias)(x)


class ConvQNetwork(nn.Module):
    """RESCO's IDQN network on one (N, 5) state, or a batch (..., N, 5) -> (..., P)."""

    actions: int
    channels: int = 64
    hidden: tuple[int, ...] = (64, 64)
    light_input: bool = True

    @nn.compact
    def __call__(self, drq: Array, light: Array) -> Array:
        lead = drq.shape[:-2]
        x = jnp.asarray(drq, jnp.float32).reshape(-1, *drq.shape[-2:], 1)
        bias = functools.partial(_torch_init, fan_in=4)  # 1 channel x 2 x 2
        x = nn.Conv(self.channels, (2, 2), padding="VALID", kernel_init=_torch_kernel,
                    bias_init=bias)(x)  # fmt: skip
        x = nn.relu(x).reshape(x.shape[0], -1)
        if self.light_input:
            x = jnp.concatenate([x, jnp.asarray(light, jnp.float32).reshape(x.shape[0], -1)], -1)
        for width in self.hidden:
            x = nn.relu(_Dense(width)(x))
        return _Dense(self.actions)(x).reshape(*lead, self.actions)


def _module(cfg: IDQNConfig, layout: Layout) -> ConvQNetwork:
    return ConvQNetwork(layout.actions, cfg.channels, tuple(cfg.hidden), cfg.light_input)


def network_init(key: Array, cfg: IDQNConfig, layout: Layout) -> Any:
    """Fresh shared network variables for a map of this layout."""
    drq = jnp.zeros((layout.lanes, 5), jnp.float32)
    return _module(cfg, layout).init(key, drq, jnp.zeros((layout.lights,), jnp.float32))


def q_values(cfg: IDQNConfig, layout: Layout, params: Any, vec: Array) -> Array:
    """(..., P) Q-values of stored vectors (..., O), -inf on a light's invalid actions."""
    drq, valid, light = split_vector(vec, layout)
    q = _module(cfg, layout).apply(params, drq, light)
    return jnp.where(valid, q, -jnp.inf)


def act(key: Array, q: Array, valid: Array, eps: Array | float) -> Array:
    """() int32 epsilon-greedy action of one light: uniform over the valid actions w.p. eps, else
    the first valid argmax of q."""
    k_explore, k_action = jax.random.split(key)
    greedy = first_best(q, valid)
    random_action = jax.random.categorical(k_action, jnp.where(valid, 0.0, -jnp.inf))
    explore = jax.random.uniform(k_explore, ()) < eps
    return jnp.where(explore, random_action.astype(jnp.int32), greedy)


def epsilon(cfg: IDQNConfig, agent_step: Array | int, episodes: int, steps_per_episode: int):
    """Linear from eps_start to eps_end over round(0.8 episodes) x steps agent steps, then flat
    (RESCO.md 8: 28,800 agent steps for 100 episodes of 360 decisions). `dqn.epsilon` with the
    episode counted in fractions of an episode."""
    return dqn.epsilon(cfg, jnp.asarray(agent_step, jnp.float32) / steps_per_episode, episodes)


# ---------------------------------------------------------------------------------------------
# Learner: one lockstep tick of W simulations of L lights


def optimizer(cfg: IDQNConfig) -> optax.GradientTransformation:
    return optax.adam(cfg.learning_rate, eps=cfg.adam_eps)


def train_init(key: Array, cfg: IDQNConfig, layout: Layout) -> dqn.TrainState:
    return dqn.train_state(network_init(key, cfg, layout), optimizer(cfg))


Learner = dqn.LearnerState  # prev_obs (W, L, O), prev_action (W, L)


def learner_init(key: Array, cfg: IDQNConfig, layout: Layout, n_sims: int) -> Learner:
    capacity = cfg.scaled(layout.lights)[0]
    buffer = dqn.buffer_init(capacity, layout.obs_dim)
    return dqn.learner_state(train_init(key, cfg, layout), buffer, (n_sims, layout.lights))


def update(
    cfg: IDQNConfig, layout: Layout, state: dqn.TrainState, batch: Transition
) -> tuple[dqn.TrainState, dqn.UpdateMetrics]:
    """One Adam step on the Huber TD loss, the max over the next state's valid actions."""
    q_fn = functools.partial(q_values, cfg, layout)

    def loss_fn(params, target_params, batch):
        mask = split_vector(batch.next_obs, layout)[1]
        return dqn.td_loss_with(q_fn, params, target_params, batch, cfg.gamma, huber=cfg.huber,
                                next_mask=mask)  # fmt: skip

    return dqn.apply_update(loss_fn, optimizer(cfg), cfg.target_sync, state, batch)


def train_tick(
    cfg: IDQNConfig,
    layout: Layout,
    key: Array,
    learner: Learner,
    vec: Array,  # (W, L, O)
    rewards: Array,  # (W, L) for the previous action
    terminal: Array,  # (W,) bool: this is the episode's last decision
    active: Array,  # (W,) bool: a fresh tick
    eps: Array,  # (W,)
) -> tuple[Learner, Array, dqn.TickMetrics]:
    """`dqn.q_learning_tick` on the W x L lights: their transitions (s_prev, a_prev, r, s,
    terminal) stored, one update per simulation and stored tick (minibatch 32 L) once the buffer
    holds the learning start, then every light's epsilon-greedy action over its valid greens.
    Returns (learner, actions (W, L) int32, dqn.TickMetrics)."""
    _, batch_size, starts = cfg.scaled(layout.lights)

    def policy(k_act: Array, params: Any, vec: Array, eps: Array) -> Array:
        w, lights = vec.shape[:2]
        q = q_values(cfg, layout, params, vec)  # (W, L, P)
        valid = split_vector(vec, layout)[1]
        keys = jax.random.split(k_act, w * lights).reshape(w, lights)
        eps_wl = jnp.broadcast_to(jnp.asarray(eps, jnp.float32)[:, None], (w, lights))
        return jax.vmap(jax.vmap(act))(keys, q, valid, eps_wl)

    return dqn.q_learning_tick(
        functools.partial(update, cfg, layout), policy, key, learner, vec, rewards, terminal,
        active, eps, batch_size=batch_size, learning_starts=starts, per_decision=False,
    )  # fmt: skip


# ---------------------------------------------------------------------------------------------
# The greedy network controller and its params from a checkpoint


class IDQNParams(NamedTuple):
    """Per light (leading L when built by `idqn_params`): the shared network's variables
    (broadcast over the lights, as the driver vmaps params with in_axes 0), the light's plan and
    its one-hot."""

    net: Any
    plan: PhasePlan
    light: Array  # (L,) one-hot of the light


class IDQNState(NamedTuple):
    """No carried state (the greedy policy reads the current green from the observation)."""


class IDQNTrace(NamedTuple):
    q: Array  # (P,) Q-values, -inf on invalid actions


def make_idqn(cfg: IDQNConfig | None = None) -> Controller:
    """The "idqn" network controller: greedy in the shared Q-network, one light per call."""
    cfg = load_config()[0] if cfg is None else cfg

    def step(key: Array, params: IDQNParams, state: IDQNState, obs: LaneObs):
        del key
        plan = params.plan
        layout = Layout(lights=params.light.shape[-1], lanes=plan.lane_mask.shape[-1],
                        actions=plan.valid.shape[-1])  # fmt: skip
        vec = obs_vector(obs, plan, params.light)
        q = q_values(cfg, layout, params.net, vec)
        return state, first_best(q, jnp.asarray(plan.valid, bool)), IDQNTrace(q=q)

    return Controller(name="idqn", light_policy="every_tick", init=lambda _: IDQNState(),
                      step=step)  # fmt: skip


def layout_meta(layout: Layout) -> dict[str, int]:
    return dataclasses.asdict(layout)


def load_network(
    path: str | Path, plans: PhasePlan, cfg: IDQNConfig | None = None
) -> tuple[Any, dict[str, Any]]:
    """(shared network variables, meta) of a policy checkpoint for a map with these plans; a
    different config is an error naming the fields, a different map layout one naming the sizes."""
    cfg = load_config()[0] if cfg is None else cfg
    layout = Layout.of(plans)
    _, meta = dqn.checkpoint_config(Path(path).read_bytes())
    stored = meta.get("layout")
    if stored is not None and stored != layout_meta(layout):
        raise ValueError(
            f"{path}: trained for a map of layout {stored}, these plans are {layout_meta(layout)}"
        )
    return dqn.load_checkpoint(path, cfg, network_init(jax.random.key(0), cfg, layout))


def idqn_params(plans: PhasePlan, path: str | Path, cfg: IDQNConfig | None = None) -> IDQNParams:
    """The "idqn" controller's params for every light of a map (leading L) from a checkpoint."""
    net, _ = load_network(path, plans, cfg)
    lights = int(np.shape(plans.valid)[0])
    net = jax.tree.map(lambda x: jnp.broadcast_to(x, (lights, *x.shape)), net)
    plan = jax.tree.map(jnp.asarray, plans)
    return IDQNParams(net=net, plan=plan, light=jnp.eye(lights, dtype=jnp.float32))
