"""The README's public-API example runs as written and does what it says."""

import jax
import jax.numpy as jnp
import numpy as np

import aifjax as ax


def test_readme_example__two_factor_agent_init_step_and_batch():
    S, O = 3, 2
    rng = np.random.default_rng(0)
    means = np.array([[0.0, 0.0], [3.0, 1.0], [6.0, 2.0]])
    covs = np.broadcast_to(np.eye(O), (S, O, O)).copy()
    obs = ax.gaussian_obs(means, covs)
    log_pref = ax.gaussian_log_preference(obs, np.zeros(O), np.eye(O))
    stay = np.array([[0.9, 0.1, 0.0], [0.1, 0.8, 0.1], [0.0, 0.1, 0.9]])
    drain = np.array([[1.0, 0.0, 0.0], [0.6, 0.4, 0.0], [0.1, 0.5, 0.4]])
    transitions = np.stack([np.stack([drain, stay]), np.stack([stay, drain])])
    model = ax.make_model(
        [obs, obs], transitions, np.stack([log_pref, log_pref]), np.full((2, S), 1.0 / S)
    )
    agent = ax.make_agent(ax.AgentConfig(planner="greedy", horizon=50, gamma=0.99, lam=0.5))
    state = agent.init(model)
    step = jax.jit(agent.step)
    state, action, trace = step(
        jax.random.key(0), model, state, jnp.array([[5.5, 2.0], [0.5, 0.1]])
    )
    # factor 0 observed near the congested state, factor 1 near the empty one: action 0 drains
    # factor 0 and is preferred
    assert int(action) == 0 and trace.policy_efe.g[0] < trace.policy_efe.g[1]
    assert int(np.argmax(trace.posterior[0])) == 2 and int(np.argmax(trace.posterior[1])) == 0

    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (16, *x.shape)), agent.init(model))
    batch_obs = jnp.asarray(rng.normal(3.0, 2.0, size=(16, 2, O)))
    keys = jax.random.split(jax.random.key(1), 16)
    states, actions, traces = jax.jit(jax.vmap(agent.step, in_axes=(0, None, 0, 0)))(
        keys, model, states, batch_obs
    )
    assert actions.shape == (16,) and traces.policy_efe.g.shape == (16, 2)
    np.testing.assert_allclose(states.prior.sum(-1), 1.0)
