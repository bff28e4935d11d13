"""The exported law (gait_mjx.export.controller) is the env's: observation layout, tick/hold, and the torque of
every physics step against the MuJoCo C twin's own law (CWalker.control_step), feedforward included."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.data.reference import JOINTS
from gait_mjx.export import controller as C
from tests.export.conftest import standing_c_walker

SUBSTEPS_TORQUE_TOL_NM = 1e-3  # float32 law against the twin's float64 one (Kp 300 N*m/rad x ~1e-7 rad)


def _law(env, policy, ff=None):
    spec = C.LawSpec.from_env_config(env.config)
    k = C.SubjectConstants.from_env(env, 0)
    if ff is not None:
        spec = dataclasses.replace(spec, feedforward=True)
        k = dataclasses.replace(k, ff_coeffs=np.asarray(ff, np.float32))
    fn = jax.jit(C.batched_law(spec, policy.act, k))
    names = C.input_names(False)

    def law(x):
        tau, a, _ = fn(*[jnp.asarray(x[n], jnp.float32).reshape(1, -1) for n in names])
        return np.asarray(tau)[0], np.asarray(a)[0]

    return spec, k, law


def test_law_per_physics_step_equals_the_c_twins_control_step(env, tiny):
    """The JAX law called once per physics step (policy_tick on the first) against CWalker.control_step with the
    action the law chose: the same torques and the same trajectory, with a feedforward torque in the law."""
    ff = np.random.default_rng(1).normal(size=(4, 2 * 3 + 1)) * 5.0
    spec, k, law = _law(env, tiny, ff)
    ours, twin = standing_c_walker(env), standing_c_walker(env)
    twin.set_feedforward(ff.astype(np.float32).astype(np.float64))
    stride = float(env.subjects[0].stride_time_s)
    held = np.zeros(4, np.float32)
    worst_tau = worst_q = 0.0
    for _ in range(20):  # 0.2 s
        phase0 = ours.phase
        for j in range(spec.substeps):
            x = C.c_walker_sensors(ours, env.config.model.contact_radius_m)
            x.update(gait_phase=np.array([C.phase_at(phase0, j, spec, stride)]), held_action=held,
                     policy_tick=np.array([float(j == 0)]))
            tau, held = law(x)
            ours.step_torque(tau.astype(np.float64))
        ours.phase = (phase0 + env.dt / stride) % 1.0
        tau_twin = twin.control_step(held.astype(np.float64))
        worst_tau = max(worst_tau, float(np.abs(tau_twin - tau).max()))
        worst_q = max(worst_q, float(np.abs(twin.data.qpos - ours.data.qpos).max()))
        assert ours.phase == twin.phase
    assert np.abs(held).max() > 0.05  # the actor's residual is in the torque, not ~0
    assert worst_tau < SUBSTEPS_TORQUE_TOL_NM, worst_tau
    assert worst_q < 1e-5, worst_q


def test_policy_tick_runs_the_actor_and_otherwise_holds(env, tiny):
    spec, k, law = _law(env, tiny)
    w = standing_c_walker(env)
    x = C.c_walker_sensors(w, 0.02)
    x.update(gait_phase=np.array([0.3]), held_action=np.array([0.5, -2.0, 0.1, 0.0]), policy_tick=np.array([0.0]))
    tau0, a0 = law(x)
    np.testing.assert_array_equal(a0, np.array([0.5, -1.0, 0.1, 0.0], np.float32))  # held, clipped to [-1, 1]
    x["policy_tick"] = np.array([1.0])
    tau1, a1 = law(x)
    assert not np.allclose(a1, a0)
    # the torques differ exactly by the residual (away from the limits)
    if np.all(np.abs(tau1) < np.asarray(spec.limit_nm) - 20) and np.all(np.abs(tau0) < np.asarray(spec.limit_nm) - 20):
        np.testing.assert_allclose(tau1 - tau0, spec.residual_scale_nm * (a1 - a0), atol=1e-3)


def test_observation_layout_follows_the_env_table():
    """Each sensor lands in the slice the WalkerEnv docstring's observation table gives it."""
    q = np.arange(7, dtype=np.float32) + 1.0  # JOINTS order: hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l, trunk
    dq = 10.0 * q
    qr, dqr = q + 100.0, dq + 1000.0
    prev = np.array([0.1, 0.2, 0.3, 0.4], np.float32)
    o = np.asarray(C.observation(q, dq, 0.9, np.array([1.2, -0.1]), np.array([1.0, 0.0]), 0.25, prev, qr, dqr, 0.9, 1.3))
    assert o.shape == (34,)
    np.testing.assert_allclose(o[0:4], q[[0, 1, 3, 4]])
    np.testing.assert_allclose(o[4:8], 0.1 * dq[[0, 1, 3, 4]])
    np.testing.assert_allclose(o[8:10], q[[2, 5]])
    np.testing.assert_allclose(o[10:12], 0.1 * dq[[2, 5]])
    np.testing.assert_allclose(o[12:14], [1.0, 0.0], atol=1e-6)  # sin, cos of 2 pi 0.25
    np.testing.assert_allclose(o[14:18], qr[[0, 1, 3, 4]])
    np.testing.assert_allclose(o[18:22], 0.1 * dqr[[0, 1, 3, 4]])
    np.testing.assert_allclose(o[22:24], [q[6], 0.1 * dq[6]])
    np.testing.assert_allclose(o[24:30], [1.0, 1.2, -0.1, 1.0, 0.0, 1.3])
    np.testing.assert_allclose(o[30:34], prev)


def test_gravity_compensation_is_refused(env_config):
    cfg = dataclasses.replace(env_config, control=dataclasses.replace(env_config.control, gravity_compensation=True))
    with pytest.raises(C.ExportError, match="gravity_compensation = true cannot be exported"):
        C.LawSpec.from_env_config(cfg, where="run/config.json")


def test_an_adapting_feedforward_is_refused(env_config):
    ctl = dataclasses.replace(env_config.control, feedforward_iterations=max(1, env_config.control.feedforward_iterations),
                              feedforward_adapt_per_cycle=0.25)
    with pytest.raises(C.ExportError, match="feedforward_adapt_per_cycle = 0.25 cannot be exported.*--hold-feedforward"):
        C.LawSpec.from_env_config(dataclasses.replace(env_config, control=ctl))


def test_under_a_sensing_delay_the_closed_loop_feeds_the_law_the_joints_as_the_pd_reads_them(env_config, subject):
    from gait_mjx.envs.mujoco_c import CWalker
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.export.closed_loop import drive_c_walker

    k = 2
    ctl = dataclasses.replace(env_config.control, sensing_delay_steps=k)
    cfg = dataclasses.replace(env_config, control=ctl)
    spec = C.LawSpec.from_env_config(cfg)
    assert spec.sensing_delay_steps == k
    env = WalkerEnv(cfg, [subject])
    start = jax.jit(env.reset)(jax.random.PRNGKey(0))
    seen = []

    def law(x):  # zero torque: the walker falls freely, so its joints move
        seen.append((x["joint_angle_rad"].astype(np.float64), x["joint_rate_radps"].astype(np.float64)))
        return np.zeros(spec.n_act), np.zeros(spec.n_act)

    drive_c_walker(env, 0, start, law, seconds=0.1)
    twin = CWalker(env)  # the same walker, stepped by hand: its state history
    twin.set_state(start)
    joints = C.qpos_indices(twin.model)["joints"]
    hist = [env.sensed_joints(twin.data.qpos, twin.data.qvel, xp=np)]
    angles = [twin.data.qpos[joints].copy()]
    for _ in range(len(seen)):
        twin.step_torque(np.zeros(spec.n_act))
        hist.append(env.sensed_joints(twin.data.qpos, twin.data.qvel, xp=np))
        angles.append(twin.data.qpos[joints].copy())
    act = [JOINTS.index(a) for a in spec.actuated]
    other = [i for i in range(len(JOINTS)) if i not in act]
    t = len(seen) - 1
    np.testing.assert_allclose(seen[t][0][act], hist[t - k][0], atol=1e-6)  # k physics steps late
    np.testing.assert_allclose(seen[t][1][act], hist[t - k][1], atol=1e-5)
    assert np.abs(hist[t][0] - hist[t - k][0]).max() > 1e-4  # and the walker did move in between
    np.testing.assert_allclose(seen[t][0][other], angles[t][other], atol=1e-6)  # the other joints as they are


