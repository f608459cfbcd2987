"""The README's core example runs as written and does what it says."""

import contextlib
import io
import re
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

README = Path(__file__).resolve().parents[2] / "README.md"


def _core_block() -> str:
    """The first python block of the README's "The core library" section."""
    section = README.read_text().split("## The core library", 1)[1]
    return re.search(r"```python\n(.*?)```", section, re.S)[1]


def test_readme_example__runs_as_written_and_drains_the_congested_factor():
    scope: dict = {}
    printed = io.StringIO()
    with contextlib.redirect_stdout(printed):
        exec(compile(_core_block(), str(README), "exec"), scope)
    action, trace = scope["action"], scope["trace"]
    # factor 0 observed near its congested state, factor 1 near its empty one: action 0 drains
    # factor 0 and has the lower G
    assert int(action) == 0 and trace.policy_efe.g[0] < trace.policy_efe.g[1]
    assert int(np.argmax(trace.posterior[0])) == 2 and int(np.argmax(trace.posterior[1])) == 0
    assert printed.getvalue().startswith("0 ")


def test_readme_example__batched_over_16_simulations_with_the_model_shared():
    scope: dict = {}
    with contextlib.redirect_stdout(io.StringIO()):
        exec(compile(_core_block(), str(README), "exec"), scope)
    agent, model = scope["agent"], scope["model"]
    states = jax.tree.map(lambda x: jnp.broadcast_to(x, (16, *x.shape)), agent.init(model))
    batch_obs = jnp.asarray(np.random.default_rng(0).normal(3.0, 2.0, size=(16, 2, 2)))
    keys = jax.random.split(jax.random.key(1), 16)
    states, actions, traces = jax.jit(jax.vmap(agent.step, in_axes=(0, None, 0, 0)))(
        keys, model, states, batch_obs
    )
    assert actions.shape == (16,) and traces.policy_efe.g.shape == (16, 2)
    np.testing.assert_allclose(states.prior.sum(-1), 1.0)
