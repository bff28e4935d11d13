"""The rehabilitation rig (gait_mjx.envs.rig): treadmill carriage, foot lifters, harness; and its options.

Physics is checked on the MuJoCo C twin (fast, no MJX compilation) with the env's own law, on a shipped
subject in the named configs' rig (``rehab_env_config``), and the MJX env's rig forces are checked against
the twin's for the same state."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.data.reference import default_reference_path, load_references
from gait_mjx.envs import rig
from gait_mjx.envs.mujoco_c import CWalker
from gait_mjx.envs.walker_env import EnvConfigError, WalkerEnv, default_env_config
from gait_mjx.envs.walker_model import site_ids
from gait_mjx.training.config import rehab_env_config


def test_lifter_torque_sign_and_size():
    k, rest = 140.0, 0.3
    ankle = np.array([-0.4, 0.0, 0.3, 0.45])
    tau = rig.lifter_torque_nm(ankle, k, rest, np)
    np.testing.assert_allclose(tau, [k * 0.7, k * 0.3, 0.0, 0.0])  # pulls to dorsiflexion (+), never pushes
    assert np.all(tau >= 0)
    np.testing.assert_allclose(np.asarray(rig.lifter_torque_nm(jnp.asarray(ankle), k, rest, jnp)), tau, rtol=1e-6)


def test_carriage_force_holds_the_pelvis_at_belt_speed():
    k, c, v = 2e4, 2e3, 1.2
    assert rig.carriage_force_n(v * 3.0, v, 3.0, v, k, c) == 0.0  # on the moving target: no force
    assert rig.carriage_force_n(v * 3.0 + 0.01, v, 3.0, v, k, c) == pytest.approx(-200.0)  # ahead: pulled back
    assert rig.carriage_force_n(v * 3.0, v - 0.1, 3.0, v, k, c) == pytest.approx(200.0)  # too slow: pushed on
    assert rig.harness_pitch_torque_nm(0.1, -1.0, 300.0, 30.0) == pytest.approx(0.0)


def test_support_damper_opposes_vertical_motion():
    assert rig.support_damping_force_n(0.3, 350.0) == pytest.approx(-105.0)  # rising: pushed down
    assert rig.support_damping_force_n(-0.2, 350.0) == pytest.approx(70.0)  # falling: held up
    assert rig.support_damping_force_n(0.0, 350.0) == 0.0  # at rest the constant unloading force alone


def test_support_damper_is_what_both_engines_apply_on_root_z(rig_env):
    """With the damper on, qfrc_applied[root_z] = -c * body mass * v_z, the same in MJX and in the C twin."""
    c_per_kg = 5.0
    env = WalkerEnv(apply_overrides(rig_env.config, [f"support.vertical_damping_ns_per_m_per_kg={c_per_kg}", "control.feedforward_iterations=0"]),
                   rig_env.subjects)
    s = jax.jit(env.reset)(jax.random.PRNGKey(1))
    d = s.pipeline_state.replace(qvel=s.pipeline_state.qvel.at[1].set(0.4))
    mjx_f = np.asarray(env.apply_rig(env.sys, d).qfrc_applied)
    mass = float(env.sys.body_mass_kg)
    assert mjx_f[1] == pytest.approx(-c_per_kg * mass * 0.4, rel=1e-5)
    np_f = env.applied_joint_forces(jax.tree_util.tree_map(np.asarray, env.sys), np.asarray(d.qpos, np.float64),
                                    np.asarray(d.qvel, np.float64), float(d.time), xp=np)
    np.testing.assert_allclose(mjx_f, np_f, rtol=1e-4, atol=1e-3)
    w = CWalker(env)
    w.set_state(s.replace(pipeline_state=d))
    w.apply_rig()
    assert w.data.qfrc_applied[1] == pytest.approx(-c_per_kg * mass * 0.4, rel=1e-5)


@pytest.fixture(scope="module")
def rig_env():
    cfg = rehab_env_config()
    assert cfg.treadmill.enabled and cfg.lifter.stiffness_nm_per_rad_per_kg > 0  # the named configs' default
    # plain PD: no residual and no feedforward (learning the ILC here would cost ~50 s and test nothing of the rig)
    return WalkerEnv(apply_overrides(cfg, ["control.residual_scale_nm=0", "control.feedforward_iterations=0"]),
                     load_references(default_reference_path(), ["2014015"]))


@pytest.fixture(scope="module")
def rig_reset(rig_env):
    """The rig env's jitted reset: one wrapper, so one compile, for the file's tests."""
    return jax.jit(rig_env.reset)


@pytest.fixture(scope="module")
def pd_run(rig_env, rig_reset):
    """2 s of plain PD on the treadmill rig in MuJoCo C from the env's (jitted) reset."""
    s0 = rig_reset(jax.random.PRNGKey(0))
    w = CWalker(rig_env)
    w.set_state(s0)
    m, d = w.model, w.data
    ids = site_ids(m)
    toe = [ids[n] for n in ("heel_r", "toe_r", "heel_l", "toe_l")]
    rec = {"t": [], "x": [], "vx": [], "z": [], "ankle": [], "qfrc": [], "contact": [], "heel_vx": []}
    heel_r = toe[0]
    prev_heel = d.site_xpos[heel_r, 0]
    for _ in range(200):
        w.control_step(np.zeros(rig_env.action_size))
        z = d.site_xpos[toe, 2] - rig_env.config.model.contact_radius_m
        rec["t"].append(d.time)
        rec["x"].append(d.qpos[0])
        rec["vx"].append(d.qvel[0])
        rec["z"].append(d.qpos[1])
        rec["ankle"].append(d.qpos[[5, 8]].copy())
        rec["qfrc"].append(d.qfrc_applied.copy())
        rec["contact"].append([min(z[0], z[1]) < 0.005, min(z[2], z[3]) < 0.005])
        rec["heel_vx"].append((d.site_xpos[heel_r, 0] - prev_heel) / rig_env.dt)
        prev_heel = d.site_xpos[heel_r, 0]
    return {k: np.asarray(v) for k, v in rec.items()}


def test_pelvis_is_held_fore_aft_at_the_belt_speed_and_free_vertically(rig_env, pd_run):
    v_belt = float(rig_env.belt_speed_mps(rig_env.sys))
    assert v_belt == pytest.approx(rig_env.subjects[0].speed_mps, rel=1e-6)
    belt_frame_x = pd_run["x"] - v_belt * pd_run["t"]
    assert np.max(np.abs(belt_frame_x[50:])) < 0.02  # held within 2 cm (measured: a few mm)
    assert np.mean(pd_run["vx"][50:]) == pytest.approx(v_belt, rel=0.02)
    assert np.ptp(pd_run["z"][50:]) > 0.005  # the pelvis moves vertically (gait), it is not held there


def test_stance_foot_moves_with_the_belt(rig_env, pd_run):
    """In the belt's frame the planted foot goes backwards at the belt speed; in the simulated frame it rests."""
    v_belt = float(rig_env.belt_speed_mps(rig_env.sys))
    c = pd_run["contact"][:, 0]
    planted = c & np.roll(c, 1) & np.roll(c, -1)
    planted[:50] = False
    assert planted.sum() > 20
    foot_in_belt_frame = np.median(pd_run["heel_vx"][planted]) - v_belt
    assert foot_in_belt_frame == pytest.approx(-v_belt, abs=0.15 * v_belt)


def test_lifter_torque_is_what_the_rig_applies_and_dorsiflexes_the_swing_foot(rig_env, pd_run):
    k = rig_env.config.lifter.stiffness_nm_per_rad_per_kg * float(rig_env.sys.body_mass_kg)
    rest = rig_env.config.lifter.rest_angle_rad
    # the ankle torque applied after the last physics step, for the ankle angle of that step, is the law
    expected = k * np.maximum(rest - pd_run["ankle"], 0.0)
    applied = pd_run["qfrc"][:, [5, 8]]
    assert np.max(applied) > 1.0
    np.testing.assert_allclose(applied, expected, atol=0.05 * k)  # the angle moved within one physics step
    swing = ~pd_run["contact"][:, 0]
    swing[:50] = False
    assert swing.sum() > 10 and np.mean(pd_run["ankle"][swing, 0]) > 0.02  # held dorsiflexed in swing


def test_mjx_rig_forces_equal_the_c_twin(rig_env, rig_reset):
    s = rig_reset(jax.random.PRNGKey(1))
    d = s.pipeline_state.replace(time=jnp.asarray(0.37, jnp.float32))
    mjx_f = np.asarray(rig_env.apply_rig(rig_env.sys, d).qfrc_applied)
    np_f = rig_env.applied_joint_forces(jax.tree_util.tree_map(np.asarray, rig_env.sys), np.asarray(d.qpos, np.float64),
                                        np.asarray(d.qvel, np.float64), 0.37, xp=np)
    np.testing.assert_allclose(mjx_f, np_f, rtol=1e-4, atol=1e-3)
    assert np.abs(np_f[0]) > 0  # the carriage acts (the reset is not on the target at t = 0.37 s)


@pytest.mark.parametrize("override, key", [
    ("treadmill.belt_speed_scale=-1", "treadmill.belt_speed_scale"),
    ("treadmill.belt_speed_scale=nan", "treadmill.belt_speed_scale"),
    ("lifter.stiffness_nm_per_rad_per_kg=-2", "lifter.stiffness_nm_per_rad_per_kg"),
    ("lifter.stiffness_nm_per_rad_per_kg=inf", "lifter.stiffness_nm_per_rad_per_kg"),
    ("lifter.rest_angle_rad=1.0", "lifter.rest_angle_rad"),
    ("treadmill.pelvis_stiffness_n_per_m_per_kg=0", "treadmill.pelvis_stiffness_n_per_m_per_kg"),
    ("support.vertical_damping_ns_per_m_per_kg=-1", "support.vertical_damping_ns_per_m_per_kg"),
    ("support.vertical_damping_ns_per_m_per_kg=nan", "support.vertical_damping_ns_per_m_per_kg"),
])
def test_bad_rig_settings_name_the_key(override, key):
    cfg = apply_overrides(default_env_config(), ["treadmill.enabled=true", "reward.r_speed=0", override])
    with pytest.raises(EnvConfigError, match=key.replace(".", r"\.")):
        cfg.validate()


def test_treadmill_refuses_the_overground_speed_reward():
    cfg = apply_overrides(default_env_config(), ["treadmill.enabled=true"])
    with pytest.raises(EnvConfigError, match=r"reward\.r_speed"):
        cfg.validate()
    dataclasses.replace(cfg, treadmill=dataclasses.replace(cfg.treadmill, enabled=False)).validate()
