import mujoco
import numpy as np
import pytest

from gait_mjx.envs.anthropometry import AnthropometryError, body_segments
from gait_mjx.envs.walker_model import (
    ACTUATED, ACTUATED_WITH_ANKLES, SimOptions, WalkerModelConfig, WalkerModelError, build_model, site_ids,
)


@pytest.fixture(scope="module")
def seg():
    return body_segments(1.68, 67.5)


def _fwd(m, qpos):
    d = mujoco.MjData(m)
    d.qpos[:] = qpos
    mujoco.mj_forward(m, d)
    return d


def test_masses_lengths_follow_winter(seg):
    m = build_model(seg)
    assert m.nq == 9 and m.nv == 9 and m.nu == 4
    assert m.body_mass.sum() == pytest.approx(67.5, rel=1e-6)
    m95 = build_model(seg, mass_scale=0.95)
    assert m95.body_mass.sum() == pytest.approx(0.95 * 67.5, rel=1e-6)
    np.testing.assert_allclose(m95.body_inertia[1:], 0.95 * m.body_inertia[1:], rtol=1e-6)
    d = _fwd(m, np.r_[0.0, seg.leg_length_m, np.zeros(7)])
    s = site_ids(m)
    assert d.site_xpos[s["hip"], 2] == pytest.approx(seg.leg_length_m)
    assert d.site_xpos[s["hip"], 2] - d.site_xpos[s["knee_r"], 2] == pytest.approx(seg.thigh.length_m)
    assert d.site_xpos[s["knee_r"], 2] - d.site_xpos[s["ankle_r"], 2] == pytest.approx(seg.shank.length_m)
    # standing straight, the sole (bottom of the heel/toe spheres) is on the floor
    r = WalkerModelConfig().contact_radius_m
    assert d.site_xpos[s["heel_r"], 2] - r == pytest.approx(0.0, abs=1e-9)
    assert d.site_xpos[s["toe_l"], 2] - r == pytest.approx(0.0, abs=1e-9)


def test_joint_signs_follow_team_conventions(seg):
    m = build_model(seg)
    s = site_ids(m)
    base = np.r_[0.0, 1.0, np.zeros(7)]
    d0 = _fwd(m, base)
    hip = _fwd(m, base + np.eye(9)[3] * 0.3)  # hip_r flexion: knee forward
    assert hip.site_xpos[s["knee_r"], 0] > d0.site_xpos[s["knee_r"], 0] + 0.05
    knee = _fwd(m, base + np.eye(9)[4] * 0.5)  # knee_r flexion: ankle backward
    assert knee.site_xpos[s["ankle_r"], 0] < d0.site_xpos[s["ankle_r"], 0] - 0.05
    ankle = _fwd(m, base + np.eye(9)[5] * 0.3)  # dorsiflexion: toe up
    assert ankle.site_xpos[s["toe_r"], 2] > d0.site_xpos[s["toe_r"], 2] + 0.02
    pitch = _fwd(m, base + np.eye(9)[2] * 0.2)  # forward lean: head forward
    assert pitch.site_xpos[s["head"], 0] > 0.1
    # joint ranges are in radians (the MJCF default would read degrees)
    jr = m.jnt_range[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "knee_r")]
    assert jr[1] > 2.0


def test_only_heel_and_toe_spheres_touch_the_floor(seg):
    m = build_model(seg)
    colliding = [m.geom(i).name for i in range(m.ngeom) if m.geom_contype[i] or m.geom_conaffinity[i]]
    assert sorted(colliding) == ["floor", "heel_l", "heel_r", "toe_l", "toe_r"]
    for n in ("heel_l", "heel_r", "toe_l", "toe_r"):
        assert m.geom(n).type[0] == mujoco.mjtGeom.mjGEOM_SPHERE


def test_actuators_and_limits(seg):
    m = build_model(seg, torque_limits_nm=(70.0, 90.0, 40.0))
    names = [m.actuator(i).name for i in range(m.nu)]
    assert tuple(names) == ACTUATED
    np.testing.assert_allclose(m.actuator_ctrlrange, [[-70, 70], [-90, 90], [-70, 70], [-90, 90]])
    md = build_model(seg, WalkerModelConfig(ankle_driven=True), torque_limits_nm=(70.0, 90.0, 40.0))
    assert tuple(md.actuator(i).name for i in range(md.nu)) == ACTUATED_WITH_ANKLES
    assert md.actuator_ctrlrange[-1, 1] == 40.0
    # passive ankles: a spring, no motor
    assert m.jnt_stiffness[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_JOINT, "ankle_r")] > 0
    assert md.jnt_stiffness[mujoco.mj_name2id(md, mujoco.mjtObj.mjOBJ_JOINT, "ankle_r")] == 0


def test_bad_input_refused(seg):
    with pytest.raises(WalkerModelError, match="torque limit"):
        build_model(seg, torque_limits_nm=(0.0, 80.0, 60.0))
    with pytest.raises(WalkerModelError, match="not a whole multiple"):
        build_model(seg, sim=SimOptions(timestep_s=0.003, control_dt_s=0.01))
    with pytest.raises(WalkerModelError, match="mass_scale"):
        build_model(seg, mass_scale=3.0)
    with pytest.raises(AnthropometryError, match="height"):
        body_segments(168.0, 67.5)
