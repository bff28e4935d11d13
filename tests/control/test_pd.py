import mujoco
import numpy as np
import pytest

import jax.numpy as jnp

from gait_mjx.control.pd import ControlConfig, ControlConfigError, compose_torque, leg_gravity_torque, pd_torque
from gait_mjx.envs.anthropometry import body_segments
from gait_mjx.envs.walker_model import ACTUATED, build_model


def test_pd_torque_is_kp_e_plus_kd_de():
    q, dq = jnp.array([0.1, 0.5]), jnp.array([1.0, -2.0])
    qr, dqr = jnp.array([0.3, 0.4]), jnp.array([0.0, 0.0])
    tau = pd_torque(q, dq, qr, dqr, jnp.array([100.0, 50.0]), jnp.array([10.0, 5.0]))
    np.testing.assert_allclose(tau, [100 * 0.2 - 10 * 1.0, 50 * -0.1 + 5 * 2.0], rtol=1e-6)


def test_compose_adds_scaled_residual_and_clips():
    pd = jnp.array([10.0, -10.0, 70.0, -70.0])
    lim = jnp.array([80.0, 80.0, 80.0, 80.0])
    a = jnp.array([1.0, -0.5, 2.0, -3.0])  # out-of-range actions are clipped to [-1, 1] first
    tau = compose_torque(pd, a, 20.0, lim)
    np.testing.assert_allclose(tau, [30.0, -20.0, 80.0, -80.0])
    # residual_scale = 0 is the plain PD (clipped)
    np.testing.assert_allclose(compose_torque(pd, a, 0.0, lim), pd)
    g = jnp.array([1.0, 2.0, 3.0, 4.0])
    np.testing.assert_allclose(compose_torque(pd, a * 0, 0.0, lim, g), pd + g)


def test_zero_torque_limit_refused():
    with pytest.raises(ControlConfigError, match="knee_torque_limit_nm"):
        ControlConfig(knee_torque_limit_nm=0.0).validate()
    with pytest.raises(ControlConfigError, match="kp_hip"):
        ControlConfig(kp_hip=-1.0).validate()


def test_default_limits_admit_method_torque_ranges():
    c = ControlConfig()
    assert c.hip_torque_limit_nm >= 50 and c.knee_torque_limit_nm >= 60 and c.knee_torque_limit_nm >= 10


@pytest.mark.parametrize("pose", [(0.4, 0.9, 0.1, -0.3, 0.2, -0.1, 0.15), (-0.2, 0.1, 0.0, 0.6, 1.2, 0.2, -0.1)])
def test_gravity_compensation_equals_mujoco_generalised_gravity(pose):
    """At rest, MuJoCo's qfrc_bias of a hip/knee dof is the gravity torque of its subtree: the
    compensation must cancel it exactly (any trunk pitch, both legs)."""
    m = build_model(body_segments(1.75, 72.0))
    d = mujoco.MjData(m)
    d.qpos[1] = 1.5
    d.qpos[[3, 4, 5, 6, 7, 8, 2]] = pose
    mujoco.mj_forward(m, d)
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ACTUATED]
    bid = [m.jnt_bodyid[j] for j in jid]
    tau = leg_gravity_torque(
        jnp.asarray(d.subtree_com[bid]), jnp.asarray(m.body_subtreemass[bid]), jnp.asarray(d.xanchor[jid]),
        jnp.asarray(d.xaxis[jid]), jnp.asarray(m.opt.gravity),
    )
    dofs = [m.jnt_dofadr[j] for j in jid]
    np.testing.assert_allclose(np.asarray(tau), d.qfrc_bias[dofs], rtol=1e-4, atol=1e-3)


@pytest.mark.parametrize("q", [(0.3, 0.6), (-0.2, 0.1), (0.5, 1.1)])
def test_gravity_compensation_matches_two_link_model(q):
    """Trunk upright, one leg: the MJX-state compensation equals the dynamics helper's two-link G(q)
    up to the foot's forward CoM offset (the two-link model keeps the foot on the shank axis): < 1 N*m."""
    from gait_mjx.dynamics.two_link import gravity, leg_params

    seg = body_segments(1.70, 70.0)
    m = build_model(seg)
    d = mujoco.MjData(m)
    d.qpos[1] = 1.5
    d.qpos[3], d.qpos[4] = q
    mujoco.mj_forward(m, d)
    jid = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, j) for j in ("hip_r", "knee_r")]
    bid = [m.jnt_bodyid[j] for j in jid]
    tau = leg_gravity_torque(
        jnp.asarray(d.subtree_com[bid]), jnp.asarray(m.body_subtreemass[bid]), jnp.asarray(d.xanchor[jid]),
        jnp.asarray(d.xaxis[jid]), jnp.asarray(m.opt.gravity),
    )
    g = gravity(leg_params(seg, include_foot=True), jnp.asarray(q))
    np.testing.assert_allclose(np.asarray(tau), np.asarray(g), atol=1.0)
