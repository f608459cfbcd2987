"""The DQN baseline (SPEC 7): config, Q-network, replay buffer, learner, checkpoints, controller.

Everything is pure apart from `load_config` and `load_policy`, which read a file: keys come in,
new states go out. closedloop.training runs the learner against the SUMO worker pool and writes
the checkpoints; the registry builds the "dqn" controller with `make_dqn` and `load_policy`.

    config      DQNConfig, TrainingProtocol, load_config (configs/models/dqn.toml)
    network     QNetwork, q_values, act, obs_vector, reward
    replay      Transition, ReplayBuffer, buffer_init / buffer_add / buffer_sample
    learner     TrainState, td_loss, td_loss_with, apply_update, update, epsilon, LearnerState,
                train_tick; q_learning_tick, the tick IDQN shares (traffic_control.idqn)
    checkpoint  checkpoint_to_bytes / checkpoint_from_bytes, load_policy
    controller  make_dqn (greedy, key-first step)
"""

from traffic_control.dqn.checkpoint import (
    CHECKPOINT_FORMAT,
    checkpoint_config,
    checkpoint_from_bytes,
    checkpoint_to_bytes,
    load_checkpoint,
    load_policy,
    load_policy_with_meta,
)
from traffic_control.dqn.config import (
    DEFAULT_CONFIG,
    SCENARIOS,
    DQNConfig,
    DQNConfigError,
    Episodes,
    TrainingProtocol,
    config_from_dict,
    config_to_dict,
    load_config,
)
from traffic_control.dqn.controller import (
    DQNControllerState,
    DQNTrace,
    controller_init,
    controller_step,
    make_dqn,
)
from traffic_control.dqn.learner import (
    LearnerState,
    TickMetrics,
    TrainState,
    UpdateMetrics,
    apply_update,
    decay_episodes,
    episode_reset,
    epsilon,
    learner_init,
    learner_state,
    optimizer,
    q_learning_tick,
    td_loss,
    td_loss_with,
    train_init,
    train_state,
    train_tick,
    update,
)
from traffic_control.dqn.network import (
    FEATURES,
    OBS_DIM,
    QNetwork,
    act,
    network_init,
    obs_vector,
    q_values,
    reward,
)
from traffic_control.dqn.replay import (
    ReplayBuffer,
    Transition,
    buffer_add,
    buffer_init,
    buffer_sample,
)

__all__ = [
    "CHECKPOINT_FORMAT",
    "DEFAULT_CONFIG",
    "FEATURES",
    "OBS_DIM",
    "SCENARIOS",
    "DQNConfig",
    "DQNConfigError",
    "DQNControllerState",
    "DQNTrace",
    "Episodes",
    "LearnerState",
    "QNetwork",
    "ReplayBuffer",
    "TickMetrics",
    "TrainState",
    "TrainingProtocol",
    "Transition",
    "UpdateMetrics",
    "act",
    "apply_update",
    "buffer_add",
    "buffer_init",
    "buffer_sample",
    "checkpoint_config",
    "checkpoint_from_bytes",
    "checkpoint_to_bytes",
    "config_from_dict",
    "config_to_dict",
    "controller_init",
    "controller_step",
    "decay_episodes",
    "episode_reset",
    "epsilon",
    "learner_init",
    "learner_state",
    "load_checkpoint",
    "load_config",
    "load_policy",
    "load_policy_with_meta",
    "make_dqn",
    "network_init",
    "obs_vector",
    "optimizer",
    "q_learning_tick",
    "q_values",
    "reward",
    "td_loss",
    "td_loss_with",
    "train_init",
    "train_state",
    "train_tick",
    "update",
]
