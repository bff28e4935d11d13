"""The env on the shipped reference file (assets/references/default.json), when it exists."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.data.reference import default_reference_path, load_references
from gait_mjx.envs.walker_env import WalkerEnv, default_env_config

pytestmark = pytest.mark.skipif(not default_reference_path().is_file(), reason="no shipped reference file yet")


@pytest.fixture(scope="module")
def shipped_env():
    return WalkerEnv(default_env_config(), load_references(default_reference_path()), mass_scales=(0.95, 1.0, 1.05))


def test_every_shipped_subject_gets_its_own_model(shipped_env):
    subs = shipped_env.subjects
    assert shipped_env.n_combinations == 3 * len(subs)
    for (i, k), m in zip(shipped_env.combinations, shipped_env.mj_models):
        assert m.body_mass.sum() == pytest.approx(subs[i].mass_kg * k, rel=1e-6)
    sys_v, axes = shipped_env.randomization_fn(2 * shipped_env.n_combinations)(shipped_env.sys)
    assert np.asarray(sys_v.ref.speed_mps).shape == (2 * shipped_env.n_combinations,)
    np.testing.assert_allclose(np.asarray(sys_v.ref.speed_mps)[: len(subs) * 3 : 3], [s.speed_mps for s in subs], rtol=1e-6)


@pytest.mark.slow
def test_shipped_subjects_step_batched(shipped_env):
    from gait_mjx.envs.walker_env import wrap_for_training

    n = shipped_env.n_combinations
    venv = wrap_for_training(shipped_env, n)
    s = jax.jit(venv.reset)(jax.random.split(jax.random.PRNGKey(0), n))
    step = jax.jit(venv.step)
    for _ in range(50):
        s = step(s, jnp.zeros((n, 4)))
    assert np.all(np.isfinite(np.asarray(s.obs)))
