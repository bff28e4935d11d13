"""BatchedEnv: per-walker systems, the episode limit's truncation flag, and auto-reset of the done walkers only."""

import jax
import jax.numpy as jnp
import numpy as np

from gait_mjx.agents.ddpg.batched_env import BatchedEnv, with_sys
from gait_mjx.agents.ddpg.toy_env import PointMassEnv, gain_randomization


def test_each_walker_steps_with_its_own_system():
    env = PointMassEnv(dt=0.1)
    b = BatchedEnv(env, num_envs=4, episode_length=10, randomization_fn=gain_randomization(4, gains=(1.0, 3.0)))
    s = b.reset(b.sys_v, jax.random.PRNGKey(0))
    v = np.asarray(b.step(b.sys_v, s, jnp.ones((4, 1))).pipeline_state[:, 1])
    np.testing.assert_allclose(v, [0.1, 0.3, 0.1, 0.3], rtol=1e-6)  # v = gain * a * dt from rest
    assert float(env.sys.gain) == 2.0  # the env's own system is back after tracing


def test_episode_limit_truncates_and_auto_reset_replaces_only_done_walkers():
    env = PointMassEnv(dt=0.1, limit=100.0)
    b = BatchedEnv(env, num_envs=3, episode_length=4, action_repeat=2)
    s = b.reset(b.sys_v, jax.random.PRNGKey(1))
    s = b.step(b.sys_v, s, jnp.zeros((3, 1)))
    np.testing.assert_array_equal(np.asarray(s.info["steps"]), [2, 2, 2])  # action_repeat physics steps each
    assert not np.any(np.asarray(s.done))
    s = b.step(b.sys_v, s, jnp.zeros((3, 1)))
    np.testing.assert_array_equal(np.asarray(s.done), [1, 1, 1])  # the limit: done, and truncation, not termination
    np.testing.assert_array_equal(np.asarray(s.info["truncation"]), [1, 1, 1])
    # one walker done, the others not: only it is replaced by a fresh reset
    s = s.replace(done=jnp.asarray([0.0, 1.0, 0.0]), pipeline_state=s.pipeline_state.at[:, 0].set(50.0))
    r = b.auto_reset(b.sys_v, s, jax.random.PRNGKey(2))
    x = np.asarray(r.pipeline_state[:, 0])
    assert x[0] == 50.0 and x[2] == 50.0 and abs(x[1]) <= 0.2
    assert float(r.info["steps"][1]) == 0.0 and float(r.info["steps"][0]) == 4.0


def test_termination_is_not_truncation():
    env = PointMassEnv(dt=1.0, limit=0.5)
    b = BatchedEnv(env, num_envs=2, episode_length=100)
    s = b.reset(b.sys_v, jax.random.PRNGKey(3))
    s = b.step(b.sys_v, s, jnp.ones((2, 1)))  # x jumps by gain * dt^2 = 2 > limit
    np.testing.assert_array_equal(np.asarray(s.done), [1, 1])
    np.testing.assert_array_equal(np.asarray(s.info["truncation"]), [0, 0])


def test_with_sys_restores_the_system_on_error():
    env = PointMassEnv()
    try:
        with with_sys(env, env.sys.replace(gain=jnp.asarray(9.0))):
            assert float(env.sys.gain) == 9.0
            raise RuntimeError("inside")
    except RuntimeError:
        pass
    assert float(env.sys.gain) == 2.0
