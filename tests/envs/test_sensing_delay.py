"""control.sensing_delay_steps: the PD reads the joint state of k physics steps ago, in MJX and in the C twin alike."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.control.pd import ControlConfig, ControlConfigError
from gait_mjx.envs.mujoco_c import CWalker
from gait_mjx.envs.walker_env import WalkerEnv, default_env_config

K = 2


@pytest.fixture(scope="module")
def delayed(subjects):
    env = WalkerEnv(apply_overrides(default_env_config(), [f"control.sensing_delay_steps={K}"]), subjects[:1])
    return env, jax.jit(env.reset), jax.jit(env.step)


def test_the_delay_is_refused_unless_a_whole_number_of_steps():
    for bad in (-1, 2.5, 51):
        with pytest.raises(ControlConfigError, match="control.sensing_delay_steps"):
            ControlConfig(sensing_delay_steps=bad).validate()


def test_the_c_walker_reads_the_state_of_k_physics_steps_ago(delayed, single_env, single_fns):
    env, reset, _ = delayed
    s0 = reset(jax.random.PRNGKey(1))
    w, probe = CWalker(env), CWalker(single_env)  # probe: the same walker without delay, set by hand
    w.set_state(s0)
    probe.set_state(single_fns[0](jax.random.PRNGKey(1)))
    assert np.array_equal(w.torque(0.3, np.zeros(4)), probe.torque(0.3, np.zeros(4)))  # before the start: the start
    history = []
    for _ in range(10):
        history.append((w.data.qpos.copy(), w.data.qvel.copy()))
        w.step_torque(np.zeros(4))
    history.append((w.data.qpos.copy(), w.data.qvel.copy()))  # now
    probe.data.qpos[:], probe.data.qvel[:] = history[-1 - K]
    assert np.array_equal(w.torque(0.3, np.zeros(4)), probe.torque(0.3, np.zeros(4)))
    probe.data.qpos[:], probe.data.qvel[:] = history[-1]
    assert not np.array_equal(w.torque(0.3, np.zeros(4)), probe.torque(0.3, np.zeros(4)))  # the test can tell


def test_the_env_starts_its_sensors_at_the_start_and_the_delay_changes_the_step(delayed, single_fns):
    env, reset, step = delayed
    s0 = reset(jax.random.PRNGKey(0))
    L = env.layout
    assert s0.info["sensed"].shape == (K, 2, 4)
    assert np.array_equal(np.asarray(s0.info["sensed"][0, 0]), np.asarray(s0.pipeline_state.qpos[L.act_qpos]))
    assert "sensed" not in single_fns[0](jax.random.PRNGKey(0)).info  # no delay: the state tree is as before
    s1 = step(s0, jnp.zeros(4))
    s1_now = single_fns[1](single_fns[0](jax.random.PRNGKey(0)), jnp.zeros(4))
    assert not np.array_equal(np.asarray(s1.pipeline_state.qpos), np.asarray(s1_now.pipeline_state.qpos))


def test_mjx_and_the_c_twin_agree_with_the_delay_over_half_a_second(delayed):
    env, reset, step = delayed
    s = reset(jax.random.PRNGKey(0))
    cw = CWalker(env)
    cw.set_state(s)
    worst = 0.0
    for _ in range(int(round(0.5 / env.dt))):
        s = step(s, jnp.zeros(4))
        cw.control_step(np.zeros(4))
        if float(s.done):
            break
        worst = max(worst, float(np.abs(np.asarray(s.pipeline_state.qpos, np.float64) - cw.data.qpos)[[3, 4, 6, 7]].max()))
    assert worst < 0.05, worst  # measured 0.02 rad without the delay (tests/envs/test_mujoco_c.py's tolerance 0.05)


def test_the_c_walker_takes_the_sensors_pipeline_over_from_an_mjx_state(delayed, single_env):
    env, reset, step = delayed
    s = reset(jax.random.PRNGKey(0))
    for _ in range(3):
        s = step(s, jnp.zeros(4))
    cw = CWalker(env)
    cw.set_state(s)
    probe = CWalker(single_env)  # no delay: its law reads its own data, set to what the pipeline's oldest entry holds
    probe.data.qpos[:], probe.data.qvel[:] = cw.data.qpos, cw.data.qvel
    L = env.layout
    oldest = np.asarray(s.info["sensed"][0], np.float64)
    probe.data.qpos[L.act_qpos], probe.data.qvel[L.act_qpos] = oldest[0], oldest[1]
    ph = float(s.info["phase"])
    assert np.array_equal(cw.torque(ph, np.zeros(4)), probe.torque(ph, np.zeros(4)))
    assert not np.allclose(oldest[0], cw.data.qpos[L.act_qpos])  # the pipeline lags the state: the test can tell
