"""make_model: construction-time validation naming the field and shape."""

import jax
import numpy as np
import pytest

import aifjax as ax
from aifjax.model import num_actions
from tests.aifjax.randmodels import rand_spd, rand_stochastic


def _parts(rng, f=2, s=3, a=2):
    obs = [ax.gaussian_obs(rng.normal(size=(s, 2)), rand_spd(rng, (s,), 2)) for _ in range(f)]
    return (
        obs,
        rand_stochastic(rng, (f, a, s, s)),
        rng.normal(size=(f, s)),
        rand_stochastic(rng, (f, s)),
    )


def test_make_model__builds_stacked_pytree():
    obs, trans, lp, init = _parts(np.random.default_rng(0))
    m = ax.make_model(obs, trans, lp, init)
    assert m.obs.means.shape == (2, 3, 2) and m.obs.covs.shape == (2, 3, 2, 2)
    assert num_actions(m) == 2
    table = ax.mi_tables(m.obs)
    assert table.kernel.shape == (2, 3, 3)
    np.testing.assert_allclose(table.kernel, np.exp(-table.divergence))


def test_make_model__builds_under_jit_equal_to_eager():
    obs, trans, lp, init = _parts(np.random.default_rng(2))
    eager = ax.make_model(obs, trans, lp, init)
    jitted = jax.jit(ax.make_model)(obs, trans, lp, init)
    for e, j in zip(jax.tree.leaves(eager), jax.tree.leaves(jitted), strict=True):
        np.testing.assert_allclose(j, e, rtol=1e-12, atol=1e-12)


def test_make_model__rejects_bad_fields():
    rng = np.random.default_rng(1)
    obs, trans, lp, init = _parts(rng)
    bad = trans.copy()
    bad[1, 0, 2, 1] += 0.1
    with pytest.raises(
        ValueError, match=r"transitions .* must sum to 1 along axis -1.*\(1, 0, 2\)"
    ):
        ax.make_model(obs, bad, lp, init)
    with pytest.raises(ValueError, match=r"transitions must have shape \(F, A, S, S\)"):
        ax.make_model(obs, trans[:, :, :2], lp, init)
    with pytest.raises(ValueError, match=r"transitions must have shape \(F, A, S, S\) \(4 axes\)"):
        ax.make_model(obs, trans[0], lp, init)
    with pytest.raises(ValueError, match=r"log_preference must have shape \(F, S\)"):
        ax.make_model(obs, trans, lp[:1], init)
    with pytest.raises(ValueError, match=r"initial .* must sum to 1"):
        ax.make_model(obs, trans, lp, init * 2)
    with pytest.raises(ValueError, match=r"log_preference .* NaN"):
        ax.make_model(obs, trans, np.full_like(lp, np.nan), init)
    with pytest.raises(ValueError, match=r"must share leaf shapes"):
        ax.make_model(
            [obs[0], ax.gaussian_obs(np.zeros((4, 2)), rand_spd(rng, (4,), 2))], trans, lp, init
        )
    with pytest.raises(ValueError, match=r"transitions must be a floating-point"):
        ax.make_model(obs, trans.astype(int), lp, init)
