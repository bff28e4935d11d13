"""Shared fixtures: synthetic subjects, one env of 3 subjects x 2 mass scales, jitted batched functions.

Compiled functions are session-scoped so that every test reuses one compilation."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.envs.synthetic import synthetic_subjects
from gait_mjx.envs.walker_env import WalkerEnv, default_env_config, wrap_for_training

BATCH = 8
EPISODE = 30  # short, so that truncation happens inside the tests' rollouts


@pytest.fixture(scope="session")
def subjects():
    return synthetic_subjects(3)


SUPPORT = 0.3  # the batched env carries 30 % body-weight support (tested there; default is off)
TRATE, TRATE_PHYSICS = 1e-6, 2e-6  # and both torque-rate penalties (default off)


@pytest.fixture(scope="session")
def env(subjects):
    cfg = apply_overrides(default_env_config(), [f"support.fraction={SUPPORT}", f"reward.p_trate={TRATE}",
                                                 f"reward.p_trate_physics={TRATE_PHYSICS}"])
    return WalkerEnv(cfg, subjects, mass_scales=(0.95, 1.05))


@pytest.fixture(scope="session")
def single_env(subjects):
    return WalkerEnv(default_env_config(), subjects[:1])


@pytest.fixture(scope="session")
def single_fns(single_env):
    return jax.jit(single_env.reset), jax.jit(single_env.step)


@pytest.fixture(scope="session")
def batched(env):
    """(wrapped env, jitted reset, jitted step) for BATCH walkers; episodes truncated at EPISODE steps."""
    venv = wrap_for_training(env, BATCH, episode_length=EPISODE)
    return venv, jax.jit(venv.reset), jax.jit(venv.step)


@pytest.fixture(scope="session")
def batched_state(batched):
    _, reset, _ = batched
    return reset(jax.random.split(jax.random.PRNGKey(0), BATCH))
