import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.envs import rewards as R


def test_each_term_on_known_values():
    assert float(R.r_speed(jnp.float32(1.2), jnp.float32(1.2), 0.3)) == pytest.approx(1.0)
    assert float(R.r_speed(jnp.float32(1.5), jnp.float32(1.2), 0.3)) == pytest.approx(np.exp(-1.0), rel=1e-5)
    assert float(R.p_trunk(jnp.float32(0.2))) == pytest.approx(0.04, rel=1e-5)
    assert float(R.r_survival(jnp.float32(0.0))) == 1.0 and float(R.r_survival(jnp.float32(1.0))) == 0.0
    assert float(R.p_zhip(jnp.float32(0.85), jnp.float32(0.90))) == pytest.approx(0.0025, rel=1e-4)
    # clearance: only a foot below its reference counts
    assert float(R.p_za(jnp.array([0.10, 0.05]), jnp.array([0.06, 0.08]))) == pytest.approx(0.03**2, rel=1e-4)
    assert float(R.p_za(jnp.array([0.10, 0.10]), jnp.array([0.06, 0.08]))) == 0.0
    assert float(R.p_pd(jnp.array([0.1, 0.2, 0.3, 0.4]), jnp.array([0.0, 0.2, 0.1, 0.4]))) == pytest.approx(0.05, rel=1e-5)
    assert float(R.p_effort(jnp.array([10.0, -20.0, 0.0, 30.0]))) == pytest.approx(1400.0)


def test_combine_signs_scales_and_sum():
    cfg = R.RewardConfig()
    raw = {t: jnp.float32(1.0) for t in R.TERMS}
    total, parts = R.combine(raw, cfg, dt=0.01)
    for t in R.TERMS:
        assert float(parts[t]) == pytest.approx(R.SIGNS[t] * getattr(cfg, t) * 0.01, rel=1e-6)
    assert float(total) == pytest.approx(sum(float(v) for v in parts.values()), rel=1e-6)
    assert {t for t in R.TERMS if R.SIGNS[t] > 0} == {"r_speed", "r_survival", "r_track"}


def test_perfect_tracker_episode_scale():
    """A walker exactly on the reference at the subject's speed for 10 s at 100 Hz, with ~30 N*m rms torques."""
    cfg = R.RewardConfig()
    raw = {"r_speed": 1.0, "p_trunk": 0.0, "r_survival": 1.0, "p_zhip": 0.0, "p_za": 0.0, "p_pd": 0.0,
           "p_effort": 4 * 30.0**2, "r_track": 1.0, "p_smooth": 0.0, "p_residual": 0.0, "p_trate": 0.0,
           "p_trate_physics": 0.0}
    per_step, _ = R.combine({k: jnp.float32(v) for k, v in raw.items()}, cfg, dt=0.01)
    episode = 1000 * float(per_step)
    assert 380 < episode < 400  # well above the method's stopping threshold of 250


def test_r_track_is_bounded_and_p_smooth_is_the_action_rate():
    q_ref = jnp.zeros(4)
    assert float(R.r_track(q_ref, q_ref, 0.05)) == pytest.approx(1.0)
    assert float(R.r_track(q_ref + 0.05, q_ref, 0.05)) == pytest.approx(float(jnp.exp(-1.0)), rel=1e-5)
    assert 0.0 <= float(R.r_track(q_ref + 10.0, q_ref, 0.05)) < 1e-6  # bounded: a huge error costs at most the bonus
    a, prev = jnp.array([0.5, -0.5, 0.0, 1.0]), jnp.array([0.0, 0.0, 0.0, 0.0])
    assert float(R.p_smooth(a, prev)) == pytest.approx(1.5)
    assert float(R.p_smooth(a, a)) == 0.0
    assert float(R.p_residual(a)) == pytest.approx(1.5) and float(R.p_residual(prev)) == 0.0


def test_p_trate_is_the_applied_torque_rate():
    tau, prev = jnp.array([10.0, -5.0, 0.0, 2.0]), jnp.array([9.0, -5.0, 1.0, 2.0])
    assert float(R.p_trate(tau, prev, 0.01)) == pytest.approx(2 * 100.0**2, rel=1e-5)  # two joints at 100 N*m/s
    assert float(R.p_trate(tau, tau, 0.01)) == 0.0
    rate_sq = jnp.array([[4.0, 0.0, 1.0, 5.0], [1.0, 1.0, 1.0, 1.0]])  # [batch, joints]: each joint's mean squared rate
    np.testing.assert_allclose(np.asarray(R.p_trate_physics(rate_sq)), [10.0, 4.0])
