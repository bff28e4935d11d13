"""experiments/pd_delay.py: a C walker whose PD reads the state some physics steps late, and the pick per delay."""

import jax
import numpy as np

from experiments.pd_delay import best_per_delay, delayed_walker_class
from gait_mjx.envs.mujoco_c import CWalker


def test_no_delay_is_the_c_walker_to_the_bit(single_env, single_fns):
    reset, _ = single_fns
    s0 = reset(jax.random.PRNGKey(0))
    plain, late = CWalker(single_env), delayed_walker_class()(single_env, 0, 0)
    plain.set_state(s0)
    late.set_state(s0)
    for _ in range(20):
        assert np.array_equal(plain.control_step(np.zeros(4)), late.control_step(np.zeros(4)))
    assert np.array_equal(plain.data.qpos, late.data.qpos)


def test_a_delay_of_k_steps_reads_the_state_of_k_physics_steps_ago(single_env, single_fns):
    reset, _ = single_fns
    k = 3
    w = delayed_walker_class()(single_env, 0, k)
    w.set_state(reset(jax.random.PRNGKey(1)))
    start = w.data.qpos.copy(), w.data.qvel.copy()
    probe = CWalker(single_env)
    probe.set_state(reset(jax.random.PRNGKey(1)))
    assert np.array_equal(w.torque(0.3, np.zeros(4)), probe.torque(0.3, np.zeros(4)))  # before the start: the start
    history = []
    for _ in range(10):
        w.step_torque(np.zeros(4))
        history.append((w.data.qpos.copy(), w.data.qvel.copy()))
    probe.data.qpos[:], probe.data.qvel[:] = history[-1 - k]
    assert np.array_equal(w.torque(0.3, np.zeros(4)), probe.torque(0.3, np.zeros(4)))
    assert not np.array_equal(history[-1][0], history[-1 - k][0])  # the walker moved: the test can tell
    assert np.array_equal(w.data.qpos, history[-1][0]) and not np.array_equal(w.data.qpos, start[0])  # the state itself is now


def _r(delay, kp, kd, subject, err, rate, up=True):
    return {"delay_ms": delay, "kp_scale": kp, "kd_scale": kd, "subject": subject, "stayed_up": up,
            "hip_rmse_rad": err / 2 if up else None, "knee_rmse_rad": err / 2 if up else None,
            "torque_rate_rms_nm_per_s": rate if up else None}


def test_the_best_gain_per_delay_skips_falls_and_chatter():
    rows = [_r(0, 1, 1, "a", 0.04, 400), _r(0, 1, 1, "b", 0.04, 400),
            _r(0, 8, 1, "a", 0.01, 800), _r(0, 8, 1, "b", 0.01, 800),
            _r(4, 1, 1, "a", 0.05, 500), _r(4, 1, 1, "b", 0.05, 500),
            _r(4, 8, 1, "a", 0.005, 9000), _r(4, 8, 1, "b", 0.005, 9000),  # chatter: > 3 x 400
            _r(4, 4, 1, "a", 0.02, 600), _r(4, 4, 1, "b", 0.0, 0, up=False)]  # a fall
    best = best_per_delay(rows, 400.0)
    assert best[0]["kp_scale"] == 8 and best[4]["kp_scale"] == 1
