import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.data.reference import ReferenceError
from gait_mjx.envs import rewards as R
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import (
    EnvConfigError, WalkerEnv, default_env_config, physics_rate_sq, walker_signals,
)
from gait_mjx.envs.walker_model import WalkerModelError

from .conftest import BATCH, EPISODE, SUPPORT, TRATE, TRATE_PHYSICS


def test_shapes_and_sizes(env, batched, batched_state):
    s = batched_state
    assert env.observation_size == 34 and env.action_size == 4
    assert s.obs.shape == (BATCH, env.observation_size)
    assert s.reward.shape == (BATCH,) and s.done.shape == (BATCH,)
    assert set(s.metrics) == {f"reward/{t}" for t in R.TERMS}
    assert s.info["phase"].shape == (BATCH,) and s.info["prev_action"].shape == (BATCH, 4)
    _, _, step = batched
    s2 = step(s, jnp.zeros((BATCH, 4)))
    assert s2.obs.shape == s.obs.shape and s2.obs.dtype == jnp.float32


def test_slots_cycle_through_subjects_and_mass_scales(env, batched_state):
    n = env.n_combinations
    assert n == 6
    combo = env.combination_of_slot(BATCH)
    subj = np.array([env.combinations[c][0] for c in combo])
    scale = np.array([env.combinations[c][1] for c in combo])
    np.testing.assert_array_equal(np.asarray(batched_state.info["subject_index"]), subj)
    np.testing.assert_allclose(np.asarray(batched_state.info["mass_scale"]), scale, rtol=1e-6)
    # each slot really carries its own model: total mass = subject mass x scale
    d = batched_state.pipeline_state
    assert d.qpos.shape == (BATCH, 9)
    sys_v, in_axes = env.randomization_fn(BATCH)(env.sys)
    masses = np.asarray(sys_v.model.body_mass).sum(-1)
    expect = np.array([env.subjects[i].mass_kg * k for i, k in zip(subj, scale)])
    np.testing.assert_allclose(masses, expect, rtol=1e-5)
    assert in_axes.model.body_mass == 0 and in_axes.model.opt.timestep is None


def test_single_combination_has_no_randomization(single_env):
    assert single_env.randomization_fn(16) is None


def test_reset_is_the_reference_state(single_env, single_fns):
    reset, _ = single_fns
    cfg = single_env.config
    s = reset(jax.random.PRNGKey(1))
    d = s.pipeline_state
    sig = walker_signals(single_env, s)
    # joint angles = reference +- noise
    err = np.abs(np.asarray(sig["q"]) - np.asarray(sig["q_ref"]))
    assert err.max() <= cfg.reset.noise_q_rad + 1e-6
    # lowest heel/toe sphere touches the floor, none below it
    z = np.asarray(d.site_xpos[single_env.layout.contact_sites, 2]) - single_env.config.model.contact_radius_m
    assert z.min() == pytest.approx(0.0, abs=1e-5)
    # the stance point is at rest: its velocity from the Jacobian is ~0
    from mujoco import mjx
    site = int(np.argmin(z))
    jacp, _ = mjx.jac(single_env.sys.model, d, d.site_xpos[single_env.layout.contact_sites[site]], single_env.mj_models[0].site_bodyid[single_env.layout.contact_sites[site]])
    v = np.asarray(jacp.T @ d.qvel)
    assert np.abs(v[[0, 2]]).max() < 1e-4
    assert 0.0 <= float(s.info["phase"]) < 1.0


def test_phase_advances_with_stride_time(single_env, single_fns, subjects):
    reset, step = single_fns
    s = reset(jax.random.PRNGKey(2))
    p0 = float(s.info["phase"])
    s = step(s, jnp.zeros(4))
    expect = (p0 + single_env.dt / subjects[0].stride_time_s) % 1.0
    assert float(s.info["phase"]) == pytest.approx(expect, abs=1e-6)
    np.testing.assert_allclose(np.asarray(s.info["prev_action"]), 0.0)


def test_no_nan_over_2s_and_no_recompilation(env, batched, batched_state):
    _, reset, step = batched
    key = jax.random.PRNGKey(3)
    actions = jax.random.uniform(key, (200, BATCH, 4), minval=-1, maxval=1)
    s = batched_state
    trunc, done, surv = [], [], []
    for a in actions:  # 2 s at 100 Hz
        s = step(s, a)
        assert np.all(np.isfinite(np.asarray(s.obs))) and np.all(np.isfinite(np.asarray(s.reward)))
        assert np.all(np.isfinite(np.asarray(s.pipeline_state.qpos)))
        trunc.append(np.asarray(s.info["truncation"]))
        done.append(np.asarray(s.done))
        surv.append(np.asarray(s.metrics["reward/r_survival"]))
    trunc, done, surv = map(np.array, (trunc, done, surv))
    # truncation (EpisodeWrapper, at EPISODE steps) is kept apart from termination (falls):
    # a truncated step is done, but the walker had not fallen (its survival bonus was paid)
    assert trunc[EPISODE - 1].sum() > 0
    assert np.all(done[trunc > 0] == 1) and np.all(surv[trunc > 0] > 0)
    # falls are done without truncation
    assert np.all(trunc[surv == 0] == 0)
    # one compilation for all those steps (and for another action pattern)
    s = step(s, jnp.ones((BATCH, 4)))
    assert step._cache_size() == 1
    assert reset._cache_size() == 1


def test_metrics_sum_to_reward_and_survival_zero_on_fall(env, batched, batched_state):
    _, _, step = batched
    s = step(batched_state, jnp.zeros((BATCH, 4)))
    total = sum(np.asarray(v) for v in s.metrics.values())
    np.testing.assert_allclose(total, np.asarray(s.reward), rtol=1e-5, atol=1e-6)
    assert np.all(np.asarray(s.metrics["reward/r_survival"]) >= 0)
    assert np.all(np.asarray(s.metrics["reward/p_pd"]) <= 0)
    # the torque-rate penalties (on in this env, conftest's TRATE) charge exactly the signals the evaluation reads:
    # p_trate_physics the physics-rate one (info torque_rate_sq_physics summed over joints), p_trate the last torques'
    # control-rate difference, 0 on an episode's first step (no previous control step)
    s2 = step(s, jnp.full((BATCH, 4), 0.5, jnp.float32))  # float32 as the other tests' actions: the same compiled step
    for st in (s, s2):
        want = -TRATE_PHYSICS * env.dt * np.sum(np.asarray(st.info["torque_rate_sq_physics"], np.float64), axis=-1)
        assert np.all(want < 0)
        np.testing.assert_allclose(np.asarray(st.metrics["reward/p_trate_physics"]), want, rtol=1e-5)
    rate = (np.asarray(s2.info["torque"], np.float64) - np.asarray(s.info["torque"], np.float64)) / env.dt
    np.testing.assert_allclose(np.asarray(s2.metrics["reward/p_trate"]), -TRATE * env.dt * np.sum(rate ** 2, axis=-1), rtol=1e-4)
    assert np.all(np.asarray(s.metrics["reward/p_trate"]) == 0.0)


def test_termination_on_fall(single_env, single_fns):
    reset, step = single_fns
    s = reset(jax.random.PRNGKey(4))
    d = s.pipeline_state
    low = s.replace(pipeline_state=d.replace(qpos=d.qpos.at[1].set(0.3)))
    s2 = step(low, jnp.zeros(4))
    assert float(s2.done) == 1.0 and float(s2.metrics["reward/r_survival"]) == 0.0
    tilted = s.replace(pipeline_state=d.replace(qpos=d.qpos.at[2].set(1.2)))
    assert float(step(tilted, jnp.zeros(4)).done) == 1.0
    bad = s.replace(pipeline_state=d.replace(qvel=d.qvel.at[3].set(jnp.nan)))
    s3 = step(bad, jnp.zeros(4))
    assert float(s3.done) == 1.0 and np.all(np.isfinite(np.asarray(s3.obs))) and np.isfinite(float(s3.reward))


def test_body_weight_support_force(env, batched_state, single_fns, single_env):
    """support.fraction * m * g upward at the HAT (pelvis body) only; none in the default config."""
    f = np.asarray(batched_state.pipeline_state.xfrc_applied)  # [B, nbody, 6]
    combo = env.combination_of_slot(BATCH)
    expect = np.array([SUPPORT * env.mj_models[c].body_mass.sum() * 9.81 for c in combo])
    np.testing.assert_allclose(f[:, env.layout.pelvis_body, 2], expect, rtol=1e-5)
    assert np.count_nonzero(f) == BATCH
    reset, _ = single_fns
    assert single_env.config.support.fraction == 0.0
    assert np.count_nonzero(np.asarray(reset(jax.random.PRNGKey(0)).pipeline_state.xfrc_applied)) == 0


def test_walker_signals(single_env, single_fns):
    reset, step = single_fns
    s = step(reset(jax.random.PRNGKey(5)), jnp.zeros(4))
    sig = walker_signals(single_env, s)
    shapes = {k: np.shape(v) for k, v in sig.items()}
    assert shapes == {
        "q": (7,), "dq": (7,), "q_ref": (7,), "dq_ref": (7,), "torque_nm": (4,), "torque_mean_nm": (4,),
        "torque_rate_sq_physics": (4,), "foot_contact": (2,),
        "hip_height_m": (), "ankle_heights_m": (2,), "forward_velocity_mps": (), "carriage_force_n": (), "phase": (),
    }
    assert np.all(np.abs(np.asarray(sig["torque_nm"])) <= 80.0 + 1e-4)
    assert np.all(np.abs(np.asarray(sig["torque_mean_nm"])) <= 80.0 + 1e-4) and np.all(np.asarray(sig["torque_rate_sq_physics"]) >= 0)
    # the PD runs at the physics rate: the step's mean is not its last torque, and its torque changes within the step
    assert not np.allclose(sig["torque_mean_nm"], sig["torque_nm"]) and float(np.max(sig["torque_rate_sq_physics"])) > 0
    assert float(sig["carriage_force_n"]) == 0.0  # no treadmill in the default env


def test_physics_rate_sq_known_answer():
    dt = 0.002
    taus = jnp.asarray([[1.0, 0.0], [3.0, 0.0], [6.0, 4.0]])
    np.testing.assert_allclose(physics_rate_sq(taus, jnp.asarray([2.0, 0.0]), dt), [(1 + 4 + 9) / 3 / dt**2, 16 / 3 / dt**2], rtol=1e-6)
    # an episode's first step (the previous torque all zero): counts from its own first torque
    np.testing.assert_allclose(physics_rate_sq(taus, jnp.zeros(2), dt), [(0 + 4 + 9) / 3 / dt**2, 16 / 3 / dt**2], rtol=1e-6)


def test_bad_input_refused_before_compiling(subjects):
    cfg = default_env_config()
    bad = synthetic_reference()
    bad.joint_coeffs = bad.joint_coeffs.copy()
    bad.joint_coeffs[0, 1] = np.nan
    with pytest.raises(ReferenceError, match="NaN"):
        WalkerEnv(cfg, [bad])
    with pytest.raises(ReferenceError, match="harmonics"):
        WalkerEnv(cfg, [synthetic_reference(harmonics=2)])
    with pytest.raises(WalkerModelError, match="whole multiple"):
        WalkerEnv(dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, control_dt_s=0.005, timestep_s=0.002)), subjects[:1])
    with pytest.raises(ValueError, match="torque limits"):
        WalkerEnv(dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, hip_torque_limit_nm=-1.0)), subjects[:1])
    with pytest.raises(ValueError, match="height"):
        WalkerEnv(cfg, [dataclasses.replace(subjects[0], height_m=3.0)])
    with pytest.raises(EnvConfigError, match="mass_scales"):
        WalkerEnv(cfg, subjects[:1], mass_scales=(2.0,))


def test_config_round_trip_and_overrides():
    from gait_mjx.config import apply_overrides, from_dict, to_dict
    from gait_mjx.envs.walker_env import WalkerEnvConfig

    cfg = apply_overrides(default_env_config(), ["reward.p_pd=2.5", "support.fraction=0.2", "control.residual_scale_nm=0"])
    assert cfg.reward.p_pd == 2.5 and cfg.support.fraction == 0.2 and cfg.control.residual_scale_nm == 0
    assert from_dict(WalkerEnvConfig, to_dict(cfg)) == cfg
    assert cfg.episode_length_steps == 1000


def test_reward_heights_follow_the_model_in_the_reference_pose(single_env, single_fns):
    """height_reference='model': at reset (reference pose, lowest heel/toe on the floor) the hip is at
    its reward reference height, so a perfect tracker pays no p_zhip."""
    from gait_mjx.data.fourier import fourier_eval

    reset, _ = single_fns
    for k in range(3):
        s = reset(jax.random.PRNGKey(10 + k))
        z_ref, _, _ = fourier_eval(single_env.sys.height_coeffs, s.info["phase"])
        assert abs(float(s.pipeline_state.qpos[1]) - float(z_ref[0])) < 0.02  # reset noise +-0.02 rad


def test_randomization_fn_accepts_brax_trainer_rng(env):
    """brax's trainers call randomization_fn(sys, rng=keys): the keys' count sets the batch."""
    fn = env.randomization_fn(BATCH)
    sys_v, axes = fn(env.sys, rng=jax.random.split(jax.random.PRNGKey(0), 12))
    assert np.asarray(sys_v.mass_scale).shape == (12,)
    sys_8, _ = fn(env.sys)
    assert np.asarray(sys_8.mass_scale).shape == (BATCH,)

