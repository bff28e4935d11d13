"""The jitted DDPG epoch on brax Envs: actions, truncation, independent trainings, learning."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.envs.base import Env, State

from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.agents.ddpg.noise import NoiseConfig
from gait_mjx.agents.ddpg.toy_env import PointMassEnv, gain_randomization
from gait_mjx.agents.ddpg.train import DDPGTrainer

SMALL = DDPGConfig(num_envs=4, steps_per_epoch=10, batch_size=16, buffer_size=500, learning_starts=16,
                   actor_hidden=(16,), critic_hidden=(16,), return_window=8)


class EchoEnv(Env):
    """obs = [t, last action received]; done at t == fall_at (a fall); reward 1 a step."""

    def __init__(self, fall_at: int = 1000):
        self.fall_at = fall_at

    def reset(self, rng):
        z = jnp.zeros(())
        return State(pipeline_state=z, obs=jnp.zeros(2), reward=z, done=z, metrics={}, info={})

    def step(self, state, action):
        t = state.pipeline_state + 1.0
        return state.replace(pipeline_state=t, obs=jnp.stack([t, action[0]]), reward=jnp.ones(()),
                             done=(t >= self.fall_at).astype(jnp.float32))

    @property
    def observation_size(self):
        return 2

    @property
    def action_size(self):
        return 1

    @property
    def backend(self):
        return "none"


def test_action_reaches_env_unscaled_and_is_stored_as_sent():
    cfg = dataclasses.replace(SMALL, noise=NoiseConfig(kind="none"), updates_per_step=0, actor_last_layer_scale=50.0,
                              normalize_observations=False, steps_per_epoch=3)
    t = DDPGTrainer(EchoEnv(), cfg, episode_length=100)
    ts = t.init()
    ts, _ = t.epoch(ts)
    buf = jax.device_get(ts.buffer.data)
    n = int(ts.buffer.size)
    # the action the env received (echoed in next_obs) is exactly the stored action: scaled once, clipped once
    np.testing.assert_allclose(buf.next_obs[:n, 1], buf.action[:n, 0], rtol=0, atol=0)
    # and equals the deterministic actor output (tanh once) on the stored observation
    a = t.networks.actor_apply(None, ts.actor_params, jnp.asarray(buf.obs[:n]))
    np.testing.assert_allclose(buf.action[:n, 0], np.asarray(a[:, 0]), rtol=1e-6)
    assert np.max(np.abs(buf.action[:n])) > 0.8  # large (saturating) outputs are passed unchanged, not re-squashed


def test_noise_added_per_dimension_and_clipped():
    cfg = dataclasses.replace(SMALL, noise=NoiseConfig(kind="gaussian", sigma=2.0), updates_per_step=0)
    t = DDPGTrainer(EchoEnv(), cfg, episode_length=100)
    ts, _ = t.epoch(t.init())
    a = np.asarray(ts.buffer.data.action[: int(ts.buffer.size)])
    assert np.all(np.abs(a) <= 1.0) and np.mean(np.abs(a) == 1.0) > 0.3 and np.std(a) > 0.5


def test_truncation_is_not_termination_and_keeps_last_observation():
    cfg = dataclasses.replace(SMALL, noise=NoiseConfig(kind="none"), updates_per_step=0, steps_per_epoch=12,
                              num_envs=2, buffer_size=100)
    # episode limit 5 steps, fall (termination) at step 7 never reached -> truncation only
    t = DDPGTrainer(EchoEnv(fall_at=7), cfg, episode_length=5)
    ts, m = t.epoch(t.init())
    d = jax.device_get(ts.buffer.data)
    n = int(ts.buffer.size)
    steps = d.next_obs[:n, 0]
    # the stored next observation at the time limit is the real last one (t = 5), not the reset one (t = 0)
    assert 5.0 in steps.tolist() and 0.0 not in steps.tolist()
    assert np.all(d.terminal[:n] == 0.0)
    assert float(m["truncations"]) > 0 and float(m["terminations"]) == 0
    # obs after a truncation starts a new episode: t runs 0..4, 0..4, ...
    assert sorted(set(d.obs[:n, 0].tolist())) == [0.0, 1.0, 2.0, 3.0, 4.0]
    # a fall before the limit is a termination
    t2 = DDPGTrainer(EchoEnv(fall_at=3), cfg, episode_length=5)
    ts2, m2 = t2.epoch(t2.init())
    d2 = jax.device_get(ts2.buffer.data)
    n2 = int(ts2.buffer.size)
    term = d2.terminal[:n2]
    np.testing.assert_array_equal(term, (d2.next_obs[:n2, 0] == 3.0).astype(np.float32))
    assert float(m2["truncations"]) == 0 and float(ts2.episodes.done_count) == float(np.sum(term))
    np.testing.assert_allclose(ts2.episodes.done_length[: int(ts2.episodes.done_count)], 3.0)


def test_updates_start_after_learning_starts_and_count():
    cfg = dataclasses.replace(SMALL, learning_starts=20, updates_per_step=3, num_envs=4, steps_per_epoch=10)
    t = DDPGTrainer(PointMassEnv(), cfg, episode_length=50)
    ts, m = t.epoch(t.init())
    # buffer reaches 20 after 5 steps; updates on steps 5..10 -> 6 steps x 3
    assert int(ts.updates) == 6 * 3
    assert np.isfinite(float(m["critic_loss"]))


def test_independent_trainings_match_single_runs():
    cfg = dataclasses.replace(SMALL, steps_per_epoch=8)
    fns = [gain_randomization(4, (1.0, 1.5)), gain_randomization(4, (3.0, 3.5))]
    tb = DDPGTrainer(PointMassEnv(), cfg, 50, randomization_fns=fns)
    ts = tb.init(seed=3)
    for _ in range(2):
        ts, mb = tb.epoch(ts)
    keys = jax.random.split(jax.random.PRNGKey(3), 2)
    t1 = DDPGTrainer(PointMassEnv(), cfg, 50, randomization_fns=fns[0])
    for i, fn in enumerate(fns):
        t1.sys_v = fn(PointMassEnv().sys)[0]  # same shapes: one compiled epoch serves both single runs
        s = t1._init(keys[i], t1.sys_v)
        for _ in range(2):
            s, m1 = t1.epoch(s)
        np.testing.assert_allclose(np.asarray(mb["reward"][i]), np.asarray(m1["reward"]), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(ts.env_state.obs[i], s.env_state.obs, rtol=1e-4, atol=1e-5)
    assert not np.allclose(ts.env_state.obs[0], ts.env_state.obs[1])


def eval_return(trainer, ts, episodes_key=0, n=64, steps=50):
    """Mean return of the deterministic actor over n fresh episodes (the toy env has no randomness else)."""
    from gait_mjx.agents.ddpg.train import BatchedEnv

    env = BatchedEnv(PointMassEnv(), n, steps + 1)
    act = trainer.policy(ts)

    @jax.jit
    def run(key):
        s = env.reset(env.sys_v, key)

        def f(s, _):
            n_ = env.step(env.sys_v, s, act(s.obs))
            return n_, n_.reward

        _, r = jax.lax.scan(f, s, None, length=steps)
        return jnp.mean(jnp.sum(r, 0))

    return float(run(jax.random.PRNGKey(episodes_key)))


def test_learning_on_point_mass_beats_untrained_actor():
    cfg = DDPGConfig(num_envs=16, steps_per_epoch=50, batch_size=128, buffer_size=20_000, learning_starts=500,
                     actor_lr=1e-3, critic_lr=1e-3, tau=5e-3, updates_per_step=2, actor_hidden=(64, 64),
                     critic_hidden=(64, 64), return_window=32, seed=0)
    t = DDPGTrainer(PointMassEnv(), cfg, episode_length=50)
    ts = t.init()
    before = eval_return(t, ts)
    for _ in range(15):
        ts, m = t.epoch(ts)
    after = eval_return(t, ts)
    # untrained (near-zero action) ~ -45; a controller that reaches the target ~ -8
    assert before < -30.0
    assert after > before + 20.0, (before, after)
    assert float(m["episode_return"]) > -25.0


def test_generic_brax_env_fast():
    """A standard brax PipelineEnv ('fast': no sys, ndarray obs) through the same epoch."""
    from brax import envs

    cfg = dataclasses.replace(SMALL, num_envs=8, steps_per_epoch=30, learning_starts=64, batch_size=64,
                              updates_per_step=2, noise=NoiseConfig(kind="gaussian", sigma=0.5))
    env = envs.get_environment("fast")
    t = DDPGTrainer(env, cfg, episode_length=20)
    ts = t.init()
    for _ in range(2):
        ts, m = t.epoch(ts)
    assert int(ts.step) == 60 and int(ts.buffer.size) == 8 * 60
    assert int(ts.updates) > 0 and np.isfinite(float(m["critic_loss"]))
    # 20-step episodes end by truncation only: 2 per walker in 60 steps, none terminal
    assert int(ts.episodes.done_count) == 8 * 3 and float(jnp.sum(ts.buffer.data.terminal)) == 0.0
    np.testing.assert_allclose(ts.episodes.done_length[:24], 20.0)


@pytest.mark.slow
def test_generic_brax_env_inverted_pendulum_runs():
    from brax import envs

    env = envs.get_environment("inverted_pendulum", backend="positional")
    t = DDPGTrainer(env, SMALL, episode_length=100)
    ts, m = t.epoch(t.init())
    assert np.isfinite(float(m["reward"])) and int(ts.step) == SMALL.steps_per_epoch



def test_epoch_compiles_once_from_init_and_from_a_restored_state():
    """The walker's systems hold arrays committed to a device (MJX models); a state placed differently
    from the epoch's own output (a fresh init's, a restored one's) would be a second cache key: a second
    compile of the epoch, minutes for MJX."""
    from gait_mjx.agents.ddpg.toy_env import ToySys

    env = PointMassEnv()
    env.sys = ToySys(gain=jax.device_put(jnp.asarray(2.0, jnp.float32), jax.devices()[0]))
    t = DDPGTrainer(env, SMALL, episode_length=50)
    ts = t.init()
    for _ in range(3):
        ts, _ = t.epoch(ts)
    assert t._epoch._cache_size() == 1
    host = jax.device_get(ts)  # as a checkpoint restore hands it back: not yet placed by the trainer
    ts, _ = t.epoch(t.place(jax.tree.map(jnp.asarray, host)))
    assert t._epoch._cache_size() == 1


def test_logged_return_averages_at_least_one_episode_per_walker():
    """With more walkers than return_window, the logged return (and the stopping rule) averages the last
    num_envs episodes: a burst of simultaneous truncations is not judged by its last 100 walkers."""
    from gait_mjx.agents.ddpg.train_state import last_episodes_mean

    cfg = dataclasses.replace(SMALL, num_envs=16, return_window=4, updates_per_step=0, steps_per_epoch=5,
                              noise=NoiseConfig(kind="none"))
    assert cfg.episode_window == 16
    t = DDPGTrainer(PointMassEnv(), cfg, episode_length=5, randomization_fns=gain_randomization(16, (0.5, 3.0)))
    ts, m = t.epoch(t.init())
    ep = jax.device_get(ts.episodes)
    assert int(ep.done_count) == 16  # every walker truncated once, at the same step
    newest = np.sort(ep.done_return[:16])
    np.testing.assert_allclose(float(m["episode_return"]), float(np.mean(newest)), rtol=1e-6)
    last4 = float(last_episodes_mean(ts.episodes, 4)["episode_return"])
    assert abs(last4 - float(m["episode_return"])) > 1e-3  # the two windows do differ here
