"""Noise per action dimension, replay ring wrap-around and sampling, Polyak, termination vs truncation."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.agents.ddpg import losses, noise, replay
from gait_mjx.agents.ddpg.networks import init_stats, make_networks, normalize, update_stats


@pytest.mark.parametrize("kind", ["gaussian", "ou"])
def test_noise_is_drawn_per_action_dimension(kind):
    cfg = noise.NoiseConfig(kind=kind, sigma=0.3, theta=0.15)
    st = noise.init_noise(cfg, (64,), 4)
    keys = jax.random.split(jax.random.PRNGKey(0), 400)

    def f(s, k):
        s, e = noise.sample(cfg, s, k)
        return s, e

    _, eps = jax.lax.scan(f, st, keys)  # [T, 64, 4]
    eps = np.asarray(eps)
    # not one draw broadcast over dimensions: each dimension has its own values
    assert np.all(np.std(eps[..., 0] - eps[..., 1], axis=0) > 0.05)
    # and the dimensions are uncorrelated (across walkers and time)
    c = np.corrcoef(eps.reshape(-1, 4).T)
    assert np.max(np.abs(c - np.eye(4))) < 0.1
    # walkers differ too
    assert np.std(eps[-1, :, 0]) > 0.05


def test_ou_statistics_and_reset():
    cfg = noise.NoiseConfig(kind="ou", sigma=0.3, theta=0.15, mu=0.0, dt=1.0)
    st = noise.init_noise(cfg, (2000,), 1)
    keys = jax.random.split(jax.random.PRNGKey(1), 200)
    st, eps = jax.lax.scan(lambda s, k: noise.sample(cfg, s, k), st, keys)
    # stationary variance of x <- (1 - theta) x + sigma N: sigma^2 / (1 - (1 - theta)^2)
    var = 0.3**2 / (1 - 0.85**2)
    assert abs(float(jnp.var(eps[-1])) - var) / var < 0.1
    # successive draws are correlated (OU), unlike gaussian
    r = np.corrcoef(np.asarray(eps[-2, :, 0]), np.asarray(eps[-1, :, 0]))[0, 1]
    assert r > 0.7
    done = jnp.zeros(2000).at[:10].set(1.0)
    st2 = noise.reset_where(cfg, st, done)
    assert np.all(np.asarray(st2.x[:10]) == 0.0) and np.all(np.asarray(st2.x[10:]) == np.asarray(st.x[10:]))


def test_replay_wraps_around_and_samples_filled_part():
    ex = {"x": jnp.zeros((2,)), "i": jnp.zeros((), jnp.int32)}
    buf = replay.init(10, ex)
    buf = replay.insert(buf, {"x": jnp.ones((4, 2)), "i": jnp.arange(4, dtype=jnp.int32)})
    assert int(buf.size) == 4 and int(buf.insert_position) == 4
    s = replay.sample(buf, jax.random.PRNGKey(0), 1000)
    assert set(np.asarray(s["i"]).tolist()) == {0, 1, 2, 3}  # only filled slots
    buf = replay.insert(buf, {"x": jnp.ones((8, 2)), "i": jnp.arange(100, 108, dtype=jnp.int32)})
    # 12 items in 10 slots: slots 4..9 then 0..1 hold items 100..107; 2, 3 keep the old 2, 3
    assert int(buf.size) == 10 and int(buf.insert_position) == 2 and int(buf.total) == 12
    assert np.asarray(buf.data["i"]).tolist() == [106, 107, 2, 3, 100, 101, 102, 103, 104, 105]
    s = replay.sample(buf, jax.random.PRNGKey(1), 2000)
    assert set(np.asarray(s["i"]).tolist()) == {106, 107, 2, 3, 100, 101, 102, 103, 104, 105}
    with pytest.raises(ValueError):
        replay.insert(buf, {"x": jnp.ones((11, 2)), "i": jnp.arange(11, dtype=jnp.int32)})


def test_replay_insert_inside_jit():
    ex = {"x": jnp.zeros((3,))}
    buf = replay.init(7, ex)
    ins = jax.jit(replay.insert)
    for t in range(5):
        buf = ins(buf, {"x": jnp.full((3, 3), float(t))})
    assert int(buf.size) == 7 and int(buf.insert_position) == (5 * 3) % 7
    # newest batch (4) occupies the three slots before insert_position
    p = int(buf.insert_position)
    assert [float(buf.data["x"][(p - k) % 7, 0]) for k in (1, 2, 3)] == [4.0, 4.0, 4.0]


def test_polyak_update():
    t = {"w": jnp.zeros((3,)), "b": jnp.ones(())}
    o = {"w": jnp.ones((3,)), "b": jnp.zeros(())}
    new = losses.polyak(t, o, 0.1)
    np.testing.assert_allclose(new["w"], 0.1)
    np.testing.assert_allclose(new["b"], 0.9)
    # repeated: target -> online geometrically
    x = t
    for _ in range(50):
        x = losses.polyak(x, o, 0.1)
    np.testing.assert_allclose(x["w"], 1 - 0.9**50, rtol=1e-5)


def test_td_target_masks_termination_and_bootstraps_truncation():
    nets = make_networks(3, 2, (8,), (8,))
    ka, kc = jax.random.split(jax.random.PRNGKey(0))
    ap, cp = nets.actor_init(ka), nets.critic_init(kc)
    obs = jax.random.normal(jax.random.PRNGKey(1), (3, 3))
    nobs = jax.random.normal(jax.random.PRNGKey(2), (3, 3))
    # three transitions: running, terminated (fall), truncated (time limit: terminal stays 0)
    batch = replay.Transition(obs=obs, action=jnp.zeros((3, 2)), reward=jnp.array([1.0, 2.0, 3.0]),
                              next_obs=nobs, terminal=jnp.array([0.0, 1.0, 0.0]))
    y = losses.td_target(nets, None, ap, cp, batch, discount=0.9, reward_scale=1.0)
    q_next = nets.critic_apply(None, cp, nobs, nets.actor_apply(None, ap, nobs))
    np.testing.assert_allclose(y[0], 1.0 + 0.9 * q_next[0], rtol=1e-6)
    np.testing.assert_allclose(y[1], 2.0, rtol=1e-6)  # no bootstrap after a fall
    np.testing.assert_allclose(y[2], 3.0 + 0.9 * q_next[2], rtol=1e-6)  # truncation bootstraps from s'
    assert abs(float(q_next[1])) > 1e-4  # the mask is what removes it


def test_actor_output_in_bounds_and_tanh_once():
    nets = make_networks(3, 2, (8,), (8,), actor_last_layer_scale=100.0)
    p = nets.actor_init(jax.random.PRNGKey(0))
    obs = 10 * jax.random.normal(jax.random.PRNGKey(1), (256, 3))
    a = nets.actor_apply(None, p, obs)
    assert float(jnp.max(jnp.abs(a))) <= 1.0
    # saturates to ~1 (tanh once); tanh(tanh(x)) could never exceed tanh(1) = 0.76
    assert float(jnp.max(jnp.abs(a))) > 0.99


def test_running_stats_match_numpy():
    x = np.random.default_rng(0).normal(3.0, 2.0, size=(500, 4)).astype(np.float32)
    st = init_stats(4)
    for chunk in np.split(x, 5):
        st = update_stats(st, jnp.asarray(chunk))
    np.testing.assert_allclose(st.mean, x.mean(0), rtol=1e-4)
    np.testing.assert_allclose(st.m2 / st.count, x.var(0), rtol=1e-3)
    z = normalize(st, jnp.asarray(x))
    np.testing.assert_allclose(np.asarray(z).mean(0), 0.0, atol=1e-3)
    np.testing.assert_allclose(np.asarray(z).std(0), 1.0, atol=1e-2)


def test_make_losses_binds_the_hyper_parameters_and_one_update_fn_steps_them():
    """make_losses' losses are the pure losses with the hyper-parameters bound (smoothing only with its key);
    gradient_update_fn lowers the loss it is given."""
    import optax

    from gait_mjx.agents.ddpg.train import gradient_update_fn

    nets = make_networks(3, 2, (8,), (8,), twin_critic=True)
    ka, kc = jax.random.split(jax.random.PRNGKey(0))
    ap, cp = nets.actor_init(ka), nets.critic_init(kc)
    k = jax.random.PRNGKey(3)
    batch = replay.Transition(obs=jax.random.normal(k, (16, 3)), action=jnp.zeros((16, 2)), reward=jnp.ones(16),
                              next_obs=jax.random.normal(jax.random.PRNGKey(4), (16, 3)), terminal=jnp.zeros(16))
    critic, actor = losses.make_losses(nets, discount=0.9, reward_scale=2.0, smoothing=True, policy_noise=0.3, noise_clip=0.1)
    want, _ = losses.critic_loss(cp, nets, None, ap, cp, batch, 0.9, 2.0, k, 0.3, 0.1)
    assert float(critic(cp, None, ap, cp, batch, k)[0]) == float(want)
    plain, _ = losses.make_losses(nets, discount=0.9, reward_scale=2.0)  # no smoothing: the key is not drawn
    assert float(plain(cp, None, ap, cp, batch, k)[0]) == float(losses.critic_loss(cp, nets, None, ap, cp, batch, 0.9, 2.0)[0])
    assert float(actor(ap, None, cp, batch)[0]) == float(losses.actor_loss(ap, nets, None, cp, batch)[0])
    opt = optax.adam(1e-2)
    update = gradient_update_fn(critic, opt)
    p, s = cp, opt.init(cp)
    for _ in range(20):
        p, s, info, gnorm = update(p, s, None, ap, cp, batch, k)
    assert float(info["critic_loss"]) < float(want) and float(gnorm) > 0
