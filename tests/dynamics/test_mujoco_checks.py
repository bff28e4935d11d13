"""The analytic two-link model against MuJoCo C (float64) on the two-link leg model."""

import mujoco
import numpy as np
import pytest

from gait_mjx.dynamics import two_link as tl
from gait_mjx.dynamics import two_link_leg as leg
from gait_mjx.envs.anthropometry import body_segments

ATOL = 1e-8  # the target; measured agreement is ~1e-14


@pytest.fixture(scope="module")
def seg():
    return body_segments(1.68, 67.5)


def _states(n=100, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 2)), rng.normal(0, 5, (n, 2))


@pytest.mark.parametrize("foot_body", [False, True])
def test_mass_matrix_and_bias_match_mujoco(seg, foot_body):
    p = tl.leg_params(seg, fv1=0.5, fv2=0.3)
    model = leg.build_model(p, segments=seg, foot_body=foot_body)
    assert np.all(model.dof_armature == 0)
    data = mujoco.MjData(model)
    m_err = b_err = f_err = 0.0
    for q, dq in zip(*_states()):
        leg.set_state(model, data, q, dq)
        m_err = max(m_err, np.abs(leg.full_mass_matrix(model, data) - np.asarray(tl.mass_matrix(p, q))).max())
        b_err = max(b_err, np.abs(data.qfrc_bias - np.asarray(tl.bias(p, q, dq))).max())
        # joint damping is MuJoCo's passive force -Fv dq
        f_err = max(f_err, np.abs(data.qfrc_passive + np.asarray(tl.friction(p, dq))).max())
    assert m_err < ATOL and b_err < ATOL and f_err < ATOL, (m_err, b_err, f_err)


def test_forward_dynamics_match_mujoco(seg):
    p = tl.leg_params(seg, fv1=0.5, fv2=0.3)
    model = leg.build_model(p)
    data = mujoco.MjData(model)
    rng = np.random.default_rng(7)
    for q, dq in zip(*_states(30, seed=1)):
        tau = rng.normal(0, 20, 2)
        data.ctrl[:] = tau
        leg.set_state(model, data, q, dq)
        np.testing.assert_allclose(data.qacc, tl.forward_dynamics(p, q, dq, tau), atol=1e-8)


def test_qpos_maps_one_to_one(seg):
    """qpos = [q_hip, q_knee] puts knee and ankle where the analytic kinematics put them."""
    p = tl.leg_params(seg)
    model = leg.build_model(p)
    data = mujoco.MjData(model)
    # hip flexed 30 deg forward, knee flexed 60 deg: knee ahead of the hip, shank 30 deg behind vertical
    leg.set_state(model, data, [np.pi / 6, np.pi / 3])
    knee, ankle = data.site("knee").xpos, data.site("ankle").xpos
    assert knee[0] > 0 and ankle[0] < knee[0]
    np.testing.assert_allclose(knee[[0, 2]], p.l1 * np.array([np.sin(np.pi / 6), -np.cos(np.pi / 6)]), atol=1e-12)
    for q, _ in zip(*_states(20, seed=2)):
        leg.set_state(model, data, q)
        np.testing.assert_allclose(data.site("knee").xpos[[0, 2]], tl.knee_position(p, q), atol=1e-12)
        np.testing.assert_allclose(data.site("ankle").xpos[[0, 2]], tl.ankle_position(p, q), atol=1e-12)
        np.testing.assert_allclose(data.site("knee").xpos[1], 0, atol=1e-12)


def test_energies_match_mujoco(seg):
    p = tl.leg_params(seg)
    model = leg.build_model(p)
    data = mujoco.MjData(model)
    for q, dq in zip(*_states(30, seed=3)):
        leg.set_state(model, data, q, dq)
        ke, pe = leg.mujoco_energy(model, data)
        assert ke == pytest.approx(float(tl.kinetic_energy(p, q, dq)), abs=1e-10)
        assert pe == pytest.approx(float(tl.potential_energy(p, q)), abs=1e-10)


ENERGY_DRIFT_TOL = 1e-6  # relative to the swing's energy scale, RK4 at 1 ms over 3 s; measured ~1e-9


def test_energy_conserved_without_torque_and_friction(seg):
    p = tl.leg_params(seg, fv1=0.5, fv2=0.5)
    model = leg.build_model(p, damping=False, timestep_s=0.001, integrator="rk4")
    data = mujoco.MjData(model)
    rng = np.random.default_rng(11)
    for _ in range(3):
        q0, dq0 = rng.uniform(-1.5, 1.5, 2), rng.normal(0, 3, 2)
        leg.set_state(model, data, q0, dq0)
        qs, dqs = np.zeros((3000, 2)), np.zeros((3000, 2))
        for k in range(3000):
            mujoco.mj_step(model, data)
            qs[k], dqs[k] = data.qpos, data.qvel
        e = tl.total_energy(p, qs, dqs)
        e0 = float(tl.total_energy(p, q0, dq0))
        scale = float(tl.kinetic_energy(p, q0, dq0)) + abs(float(tl.potential_energy(p, np.zeros(2))))
        drift = np.max(np.abs(np.asarray(e) - e0)) / scale
        print(f"energy drift {drift:.2e}")
        assert drift < ENERGY_DRIFT_TOL, drift
    # with friction back on, energy only decreases
    model_f = leg.build_model(p, damping=True)
    data_f = mujoco.MjData(model_f)
    leg.set_state(model_f, data_f, [1.0, 0.5], [2.0, -3.0])
    qs, dqs = np.zeros((2001, 2)), np.zeros((2001, 2))
    qs[0], dqs[0] = data_f.qpos, data_f.qvel
    for k in range(1, 2001):
        mujoco.mj_step(model_f, data_f)
        qs[k], dqs[k] = data_f.qpos, data_f.qvel
    e = np.asarray(tl.total_energy(p, qs, dqs))
    assert np.all(np.diff(e) <= 1e-9) and e[-1] < e[0] - 1.0


def test_bad_model_input(seg):
    with pytest.raises(ValueError, match="params"):
        leg.build_spec()
    with pytest.raises(ValueError, match="foot_body"):
        leg.build_spec(tl.leg_params(seg), foot_body=True)
    with pytest.raises(ValueError, match="torque_limits"):
        leg.build_spec(tl.leg_params(seg), torque_limits_nm=(50.0, 0.0))
    with pytest.raises(ValueError, match="integrator"):
        leg.build_spec(tl.leg_params(seg), integrator="leapfrog")


def test_controller_gravity_compensation_equals_two_link_g(seg):
    """The walker controller's subtree gravity torque (gait_mjx.control.pd) on the two-link leg is G(q)."""
    pd = pytest.importorskip("gait_mjx.control.pd")
    p = tl.leg_params(seg)
    model = leg.build_model(p, segments=seg, foot_body=True)
    data = mujoco.MjData(model)
    jnt_body = model.jnt_bodyid
    for q, _ in zip(*_states(20, seed=5)):
        leg.set_state(model, data, q)
        g = pd.leg_gravity_torque(
            data.subtree_com[jnt_body], model.body_subtreemass[jnt_body], data.xanchor, data.xaxis, model.opt.gravity,
        )
        np.testing.assert_allclose(np.asarray(g), tl.gravity(p, q), atol=1e-9)
