"""Shared pieces of the export tests: a synthetic subject, the default env (no feedforward, so no ILC), a tiny
untrained actor standing in for a trained run, and its converted graph. Nothing here compiles an MJX step."""

from __future__ import annotations

import types

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.agents.ddpg.networks import RunningStats, make_networks
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import WalkerEnv, default_env_config
from gait_mjx.evaluation.rollouts import eval_env_config


def tiny_policy(env_config, subjects, hidden=(8,), seed=0):
    """A TrainedPolicy-like object: an untrained actor with a big last layer (actions far from 0) and
    observation statistics, so normalisation, actor and residual scaling all matter."""
    obs, act = 30 + 4, 4
    nets = make_networks(obs, act, hidden, (8,), actor_last_layer_scale=1.0)
    params = nets.actor_init(jax.random.PRNGKey(seed))
    rng = np.random.default_rng(seed)
    stats = RunningStats(count=jnp.asarray(100.0), mean=jnp.asarray(rng.normal(size=obs) * 0.1, jnp.float32),
                         m2=jnp.asarray(100.0 * (0.5 + rng.uniform(size=obs)), jnp.float32))
    return types.SimpleNamespace(
        act=lambda o: nets.actor_apply(stats, params, o), env_config=env_config, subjects=list(subjects),
        observation_size=obs, action_size=act, per_subject=False, run_dir="tiny-run", epoch=0, config=None)


@pytest.fixture(scope="session")
def subject():
    return synthetic_reference("s0")


@pytest.fixture(scope="session")
def env_config():
    return eval_env_config(default_env_config())


@pytest.fixture(scope="session")
def env(env_config, subject):
    return WalkerEnv(env_config, [subject])


@pytest.fixture(scope="session")
def tiny(env_config, subject):
    return tiny_policy(env_config, [subject])


@pytest.fixture(scope="session")
def prepared(tiny):
    """(baked graph, graph with the reference as inputs) of the tiny policy."""
    from gait_mjx.export.onnx_export import prepare

    return prepare(tiny, "s0", log=lambda _t: None), prepare(tiny, None, log=lambda _t: None)


def standing_c_walker(env, combination=0):
    """A MuJoCo C walker of ``env`` in the reference pose at phase 0, pelvis at leg length (no MJX reset)."""
    import mujoco

    from gait_mjx.envs.mujoco_c import CWalker
    from gait_mjx.export.controller import qpos_indices

    w = CWalker(env, combination)
    mujoco.mj_resetData(w.model, w.data)
    ix = qpos_indices(w.model)
    w.data.qpos[ix["joints"]] = w.reference_q()
    w.data.qpos[ix["pelvis"][1]] = float(np.asarray(env.combination_sys(combination).leg_length_m)) + 0.01
    w.phase = 0.0
    mujoco.mj_forward(w.model, w.data)
    return w
