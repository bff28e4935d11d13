"""MJX against MuJoCo C (float64) on the same walker, 1 s from the same reset state.

Stated tolerance: with the same control law evaluated on each engine's own
state (closed loop, PD at 500 Hz), hip/knee angles agree within 0.05 rad, the passive (light,
contact-driven) ankles within 0.1 rad, and the root (x, z, pitch) within 0.02 (m, m, rad) over 1 s or
until the walker falls (the env termination; measured: joints 0.02, ankles 0.035, root 0.016). With one
open-loop torque sequence the walker has no feedback
and falls, so differences (float32 vs float64, solver iterations) grow chaotically - there the
tolerance is 0.03 rad over the first 0.1 s (measured 0.013).
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.envs.mujoco_c import CWalker, mjx_rollout_torques

JOINT_TOL_RAD = 0.05  # hip and knee (driven)
ANKLE_TOL_RAD = 0.1  # passive ankles: light, contact-driven, the most sensitive coordinates
ROOT_TOL = 0.02
OPEN_LOOP_TOL_RAD = 0.03  # measured 0.013 rad (knee) at 0.1 s


@pytest.mark.parametrize("seed", [0, 2])
def test_closed_loop_agreement_over_1s(single_env, single_fns, seed):
    reset, step = single_fns
    s = reset(jax.random.PRNGKey(seed))
    cw = CWalker(single_env)
    cw.set_state(s)
    worst_j, worst_a, worst_r, steps = 0.0, 0.0, 0.0, 0
    for _ in range(int(round(1.0 / single_env.dt))):
        s = step(s, jnp.zeros(4))
        cw.control_step(np.zeros(4))
        if float(s.done):  # a fall (PD alone falls within ~0.4-2 s): chaotic from here on
            break
        steps += 1
        e = np.abs(np.asarray(s.pipeline_state.qpos, np.float64) - cw.data.qpos)
        worst_j, worst_r = max(worst_j, e[[3, 4, 6, 7]].max()), max(worst_r, e[:3].max())
        worst_a = max(worst_a, e[[5, 8]].max())
    assert steps >= 30
    assert worst_a < ANKLE_TOL_RAD, worst_a
    assert worst_j < JOINT_TOL_RAD, worst_j
    assert worst_r < ROOT_TOL, worst_r


def test_open_loop_same_torques(single_env, single_fns):
    reset, _ = single_fns
    s0 = reset(jax.random.PRNGKey(0))
    cw = CWalker(single_env)
    cw.set_state(s0)
    taus = []
    for _ in range(10):  # 0.1 s of the PD law's torques, recorded on the C walker
        for j in range(single_env.substeps):
            tau = cw.torque((cw.phase + j * single_env.physics_dt / cw.stride_time_s) % 1.0, np.zeros(4))
            taus.append(tau)
            cw.step_torque(tau)
        cw.phase = (cw.phase + single_env.dt / cw.stride_time_s) % 1.0
    taus = np.array(taus)
    cw.set_state(s0)
    qc, _ = cw.rollout_torques(taus)
    qm, _ = jax.jit(lambda st, t: mjx_rollout_torques(single_env, st, t))(s0, jnp.asarray(taus))
    err = np.abs(np.asarray(qm, np.float64) - qc)
    assert err[:, 3:].max() < OPEN_LOOP_TOL_RAD, err[:, 3:].max()
    assert err[:, :3].max() < OPEN_LOOP_TOL_RAD
