"""TD3 options of the DDPG agent: twin critics take the min, target smoothing, the delayed actor; defaults = DDPG."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.agents.ddpg import losses
from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.agents.ddpg.networks import make_networks
from gait_mjx.agents.ddpg.replay import Transition
from gait_mjx.agents.ddpg.toy_env import PointMassEnv
from gait_mjx.agents.ddpg.train import DDPGTrainer
from gait_mjx.config import ConfigError


def _batch(n=32, obs=3, act=2, seed=0):
    k = jax.random.split(jax.random.PRNGKey(seed), 4)
    return Transition(obs=jax.random.normal(k[0], (n, obs)), action=jnp.tanh(jax.random.normal(k[1], (n, act))),
                      reward=jax.random.normal(k[2], (n,)), next_obs=jax.random.normal(k[3], (n, obs)),
                      terminal=(jnp.arange(n) % 5 == 0).astype(jnp.float32))


def test_twin_critic_target_is_the_min_of_the_two_heads_and_loss_sums_them():
    nets = make_networks(3, 2, (16,), (16,), 1.0, twin_critic=True)
    single = make_networks(3, 2, (16,), (16,), 1.0)
    ap, cp = nets.actor_init(jax.random.PRNGKey(1)), nets.critic_init(jax.random.PRNGKey(2))
    b = _batch()
    heads = [jax.tree.map(lambda x: x[i], cp) for i in range(2)]
    assert not np.allclose(single.critic_apply(None, heads[0], b.obs, b.action), single.critic_apply(None, heads[1], b.obs, b.action))
    a2 = single.actor_apply(None, ap, b.next_obs)
    q_next = [single.critic_apply(None, h, b.next_obs, a2) for h in heads]
    want = b.reward + 0.9 * (1 - b.terminal) * jnp.minimum(q_next[0], q_next[1])
    np.testing.assert_allclose(losses.td_target(nets, None, ap, cp, b, 0.9), want, rtol=1e-6)
    # the critic loss is the sum of both heads' losses against that target; the actor uses Q1
    loss, _ = losses.critic_loss(cp, nets, None, ap, cp, b, 0.9)
    per = [0.5 * jnp.mean((single.critic_apply(None, h, b.obs, b.action) - want) ** 2) for h in heads]
    np.testing.assert_allclose(loss, per[0] + per[1], rtol=1e-5)
    al, _ = losses.actor_loss(ap, nets, None, cp, b)
    np.testing.assert_allclose(al, -jnp.mean(single.critic_apply(None, heads[0], b.obs, single.actor_apply(None, ap, b.obs))), rtol=1e-6)


def test_target_policy_smoothing_is_clipped_noise_within_the_action_bounds():
    nets = make_networks(3, 2, (16,), (16,), 1.0)
    ap, cp = nets.actor_init(jax.random.PRNGKey(1)), nets.critic_init(jax.random.PRNGKey(2))
    b = _batch(n=256)
    key = jax.random.PRNGKey(7)
    a = nets.actor_apply(None, ap, b.next_obs)
    eps = jnp.clip(0.3 * jax.random.normal(key, a.shape), -0.1, 0.1)
    a_s = jnp.clip(a + eps, -1.0, 1.0)
    want = b.reward + 0.9 * (1 - b.terminal) * nets.critic_apply(None, cp, b.next_obs, a_s)
    got = losses.td_target(nets, None, ap, cp, b, 0.9, key=key, policy_noise=0.3, noise_clip=0.1)
    np.testing.assert_allclose(got, want, rtol=1e-6)
    assert not np.allclose(got, losses.td_target(nets, None, ap, cp, b, 0.9))
    assert float(jnp.max(jnp.abs(a_s - a))) <= 0.1 + 1e-6


CFG = DDPGConfig(num_envs=4, steps_per_epoch=1, batch_size=16, buffer_size=300, learning_starts=4, updates_per_step=1,
                 actor_hidden=(8,), critic_hidden=(8,), return_window=8)


@pytest.mark.parametrize("delay", [3])  # delay 1 (DDPG) is every other test's path
def test_policy_delay_updates_actor_and_targets_every_d_critic_updates(delay):
    cfg = dataclasses.replace(CFG, policy_delay=delay, twin_critic=True, policy_noise=0.2)
    t = DDPGTrainer(PointMassEnv(), cfg, episode_length=50)
    ts = t.init()
    changed = []
    for _ in range(11):  # updates start once the buffer holds a batch (16 = 4 agent steps)
        prev = jax.device_get((ts.actor_params, ts.critic_params, ts.target_actor_params, ts.target_critic_params, ts.updates))
        ts, _ = t.epoch(ts)
        now = jax.device_get((ts.actor_params, ts.critic_params, ts.target_actor_params, ts.target_critic_params))
        diff = [not all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(p), jax.tree.leaves(n))) for p, n in zip(prev[:4], now)]
        if int(ts.updates) > int(prev[4]):  # this epoch's one update, number prev.updates
            changed.append((int(prev[4]), diff))
    assert len(changed) >= 6
    for u, (actor, critic, t_actor, t_critic) in changed:
        assert critic  # the critic learns at every update
        assert actor == t_actor == t_critic == (u % delay == 0), (u, actor, t_actor, t_critic)


def test_td3_options_refuse_bad_values():
    for over in ({"policy_delay": 0}, {"policy_noise": -0.1}, {"noise_clip": -1.0}):
        with pytest.raises((ValueError, ConfigError), match=next(iter(over))):
            DDPGTrainer(PointMassEnv(), dataclasses.replace(CFG, **over), episode_length=50)


@pytest.mark.slow
def test_td3_learns_on_point_mass():
    """The same learning check as DDPG's (tests/agents/test_train.py), with all three TD3 options on."""
    from tests.agents.test_train import eval_return

    cfg = DDPGConfig(num_envs=16, steps_per_epoch=50, batch_size=128, buffer_size=20_000, learning_starts=500,
                     actor_lr=1e-3, critic_lr=1e-3, tau=5e-3, updates_per_step=2, actor_hidden=(64, 64),
                     critic_hidden=(64, 64), return_window=32, seed=0, twin_critic=True, policy_noise=0.2,
                     noise_clip=0.5, policy_delay=2)
    t = DDPGTrainer(PointMassEnv(), cfg, episode_length=50)
    ts = t.init()
    before = eval_return(t, ts)
    for _ in range(15):
        ts, m = t.epoch(ts)
    after = eval_return(t, ts)
    assert before < -30.0
    assert after > before + 20.0, (before, after)
