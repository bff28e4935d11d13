"""The drives' reflected inertia (model.joint_armature_kgm2) and what it does to the delayed PD loop.

A geared drive adds its rotor's inertia times the gear ratio squared to the joint it drives. With a nearly
massless drive (0.01 kg*m^2, the walker's default) the 2 ms-delayed PD at Kp 4800 / 3200, Kd 40 / 20 buzzes on
2014015: its torque rate at the physics rate is about twice what the 100 Hz tables sample. With 0.05 kg*m^2 (a
drive geared about 50:1) it does not (docs/envs.md, "The drives' inertia and a rate filter")."""

import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.data.reference import default_reference_path, load_references
from gait_mjx.envs.mujoco_c import CWalker
from gait_mjx.envs.walker_env import WalkerEnv
from gait_mjx.envs.walker_model import WalkerModelConfig
from gait_mjx.training.config import rehab_env_config

# plain PD at the gains and the 500 Hz servo where the buzz was found (the named configs' until 2026-12-22: docs/envs.md)
PD_ONLY = ["sim.timestep_s=0.002", "control.sensing_delay_steps=1", "control.feedforward_iterations=0",
           "control.feedforward_adapt_per_cycle=0", "control.kp_hip=4800", "control.kp_knee=3200", "control.kd_hip=40",
           "control.kd_knee=20"]


def _env(extra=()):
    cfg = apply_overrides(rehab_env_config(), PD_ONLY + list(extra))
    return WalkerEnv(cfg, load_references(default_reference_path(), ["2014015"]))


def _rates(env, seconds=4.0, skip_s=1.0):
    """Plain PD on the C twin from the ILC's start: torque-rate RMS (N*m/s) at the physics rate and at the tables'
    sampling (each control step's last torque, 100 Hz), over the time after ``skip_s``."""
    start = env.feedforward_start_states([0])[0]
    w = CWalker(env, 0)
    w.set_state(start)
    physics, last = [], []
    zero = np.zeros(env.action_size)
    for _ in range(int(round(seconds / env.dt))):
        last.append(w.control_step(zero, lambda: physics.append(w.data.ctrl.copy())).copy())
    k = int(round(skip_s / env.dt))
    p, c = np.asarray(physics)[k * env.substeps:], np.asarray(last)[k:]
    assert np.all(np.isfinite(p)) and w.data.qpos[1] > 0.5 * float(env.combination_sys(0).leg_length_m)
    rms = lambda x, dt: float(np.sqrt(np.mean(np.square(np.diff(x, axis=0) / dt))))
    return rms(p, env.physics_dt), rms(c, env.dt)


GEARED = ["model.joint_armature_kgm2=0.05"]


@pytest.fixture(scope="module")
def bare():
    """The named rig's plain PD at Kp 4800 / 3200, Kd 40 / 20 with the walker's own drive inertia (0.01 kg*m^2),
    on 2014015."""
    return _env()


def test_the_drive_inertia_reaches_the_hip_and_knee_dofs_only():
    env = _env(GEARED)
    m = env.mj_models[0]
    act = np.asarray(env.layout.act_qpos)  # hip_r, knee_r, hip_l, knee_l (hinge qpos index = dof index: a planar chain)
    np.testing.assert_allclose(m.dof_armature[act], 0.05)
    np.testing.assert_allclose(m.dof_armature[np.asarray(env.layout.ankle_qpos)], 0.2 * 0.05)  # the passive ankles' 1/5
    np.testing.assert_array_equal(m.dof_armature[:3], 0.0)  # the root's slides and pitch carry no drive


@pytest.mark.slow  # ~17 s: two 4 s C-twin rollouts and their envs
def test_the_delayed_pd_buzzes_with_nearly_massless_drives_and_not_with_geared_ones(bare):
    assert rehab_env_config().model.joint_armature_kgm2 == WalkerModelConfig().joint_armature_kgm2 == 0.01
    geared_physics, geared_tables = _rates(_env(GEARED))
    bare_physics, bare_tables = _rates(bare)
    assert bare_physics > 2.0 * bare_tables  # the buzz: most of the physics-rate rate is above the tables' band
    assert geared_physics < 1.5 * geared_tables
    assert geared_physics < 0.5 * bare_physics


@pytest.mark.slow  # ~10 s, most of it the env and its jitted reset
def test_the_buzz_studys_unfiltered_law_is_the_envs_own(bare):
    """experiments/pd_buzz.py writes its law out of the package's pieces (to filter inside it): with no filter its
    rates must be the C twin's control_step's, which runs ``WalkerEnv``'s law."""
    from experiments.pd_buzz import pd_rollout

    env = bare
    start = env.feedforward_start_states([0])[0]
    got = pd_rollout(env, 0, start, "none", 0.0, seconds=0.5, transient_s=0.1)
    physics, tables = _rates(env, seconds=0.5, skip_s=0.1)
    np.testing.assert_allclose([got["torque_rate_physics"], got["torque_rate_tables"]], [physics, tables], rtol=1e-6)
    filtered = pd_rollout(env, 0, start, "rate", 50.0, seconds=0.5, transient_s=0.1)
    assert filtered["torque_rate_physics"] != got["torque_rate_physics"]  # the filter is in the loop


@pytest.mark.parametrize("bad", ["rate", "rate:0", "torque:300", "notch:50", "rate:x"])
def test_the_buzz_study_refuses_a_filter_it_cannot_run(bad, tmp_path):
    from experiments import pd_buzz

    with pytest.raises(SystemExit, match="--filters"):
        pd_buzz.main(["--filters", bad, "--out", str(tmp_path / "o.json")])
    assert not (tmp_path / "o.json").exists()
