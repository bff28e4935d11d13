"""What the ILC learns from (control.feedforward_signal, control.feedforward_lead_s, control.feedforward_lead_shifts;
gait_mjx.envs.feedforward)."""

import jax
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.control.pd import ControlConfigError
from gait_mjx.data.reference import default_reference_path, load_references
from gait_mjx.data.fourier import design_matrix, fit_fourier
from gait_mjx.envs.feedforward import lead_error_only, learn_feedforward, rollout_pd_ff
from gait_mjx.envs.mujoco_c import CWalker
from gait_mjx.envs.walker_env import WalkerEnv
from gait_mjx.training.config import rehab_env_config

# the rig without its delay and with the ILC's previous signal; each test sets what it measures
PLAIN = ["control.feedforward_iterations=0", "reset.random_phase=false", "reset.noise_q_rad=0", "reset.noise_dq_radps=0",
         "control.sensing_delay_steps=0", "control.feedforward_signal=applied", "control.feedforward_lead_s=0"]


def _env(extra=()):
    cfg = apply_overrides(rehab_env_config(), PLAIN + list(extra))
    return WalkerEnv(cfg, load_references(default_reference_path(), ["2014015"]))


@pytest.fixture(scope="module")
def plain():
    env = _env()
    return env, jax.jit(env.reset)(jax.random.PRNGKey(0))


@pytest.fixture(scope="module")
def delayed():
    env = _env(["control.sensing_delay_steps=1", "control.kp_hip=4800", "control.kp_knee=3200"])
    return env, jax.jit(env.reset)(jax.random.PRNGKey(0))


def test_without_delay_the_undelayed_signal_is_the_applied_torque_at_its_own_phase(plain):
    env, s0 = plain
    steps, skip = 60, 10
    ph_a, tau_a, err_a, _ = rollout_pd_ff(env, 0, s0, None, steps, skip, "applied")
    ph_u, tau_u, err_u, _ = rollout_pd_ff(env, 0, s0, None, steps, skip, "undelayed")
    n = env.substeps
    assert tau_a.shape == (steps - skip, 4) and tau_u.shape == ((steps - skip) * n, 4)
    assert err_a == err_u  # the same rollout: the signal only changes what is recorded
    # a control step's applied torque is its last physics step's, computed on the state after physics step
    # n - 1 at phase0 + (n - 1) physics steps: the undelayed sample taken there, not the step's starting phase
    np.testing.assert_allclose(tau_u[n - 2::n], tau_a, atol=1e-9)
    shift = (n - 1) * env.physics_dt / float(env.subjects[0].stride_time_s)
    np.testing.assert_allclose(np.mod(ph_u[n - 2::n] - ph_a - shift + 0.5, 1.0) - 0.5, 0.0, atol=1e-9)


def test_the_lead_moves_every_label_earlier_by_the_lead(plain):
    env, s0 = plain
    ph0, tau0, _, _ = rollout_pd_ff(env, 0, s0, None, 30, 5, "undelayed", 0.0)
    ph1, tau1, _, _ = rollout_pd_ff(env, 0, s0, None, 30, 5, "undelayed", 0.02)
    np.testing.assert_array_equal(tau0, tau1)
    lead = 0.02 / float(env.subjects[0].stride_time_s)
    np.testing.assert_allclose(np.mod(ph0 - ph1 - lead + 0.5, 1.0) - 0.5, 0.0, atol=1e-12)


def test_with_a_delay_the_undelayed_torque_reads_the_present_state(delayed):
    env, s0 = delayed
    w = CWalker(env)
    w.set_state(s0)
    for _ in range(20):
        w.control_step(np.zeros(4))
    present = env.sensed_joints(w.data.qpos, w.data.qvel, xp=np)
    assert np.abs(present - w.sensed_by_pd()).max() > 1e-4  # the walker moves: the sensors lag
    probe = CWalker(_env(["control.kp_hip=4800", "control.kp_knee=3200"]))  # the same law without the delay
    probe.data.qpos[:], probe.data.qvel[:] = w.data.qpos, w.data.qvel
    np.testing.assert_allclose(w.undelayed_torque(w.phase, np.zeros(4)), probe.torque(w.phase, np.zeros(4)), atol=1e-9)
    assert np.abs(w.undelayed_torque(w.phase, np.zeros(4)) - w.torque(w.phase, np.zeros(4))).max() > 1e-3


@pytest.mark.slow
def test_under_a_delay_ilc_on_the_undelayed_signal_tracks_the_knee_closer(delayed):
    # the applied signal drives the *sensed* error to zero and leaves about the delay times the joint rate;
    # measured with 8 iterations of 10 s (experiments/feedforward_choice.py): knee 0.0056 -> 0.0019 rad
    env, s0 = delayed
    env_u = _env(["control.sensing_delay_steps=1", "control.kp_hip=4800", "control.kp_knee=3200",
                  "control.feedforward_signal=undelayed"])
    a = learn_feedforward(env, 0, s0, 4, 4, 0.5, seconds=4.0, transient_s=1.5)
    u = learn_feedforward(env_u, 0, s0, 4, 4, 0.5, seconds=4.0, transient_s=1.5)
    assert a.rmse_rad[0] == u.rmse_rad[0]  # iteration 0 is the same plain PD
    assert u.rmse_rad[-1][1] < 0.8 * a.rmse_rad[-1][1]


def test_an_error_lead_moves_only_the_pd_part_and_a_torque_lead_moves_the_feedforward_too():
    """Torques sampled at phase + lead and labelled phase: a pure feedforward (no PD torque) fits back to itself
    with the error lead and to its own advanced copy with the torque lead; the PD part is moved either way."""
    h, lead = 3, 0.05
    rng = np.random.default_rng(0)
    ff = rng.normal(0.0, 5.0, (2, 2 * h + 1))
    labels = np.linspace(0.0, 1.0, 400, endpoint=False)
    sampled_ff = design_matrix(labels + lead, h) @ ff.T  # [N, 2]: what the law applied at the sampled phases
    np.testing.assert_allclose(fit_fourier(labels, lead_error_only(sampled_ff, labels, ff, lead), h), ff, atol=1e-9)
    advanced = fit_fourier(labels, sampled_ff, h)
    assert np.abs(advanced - ff).max() > 0.1  # "torque": the feedforward moved by the lead
    pd = 2.0 * np.cos(2 * np.pi * (labels + lead))[:, None] * np.ones(2)
    np.testing.assert_allclose(lead_error_only(sampled_ff + pd, labels, ff, lead) - lead_error_only(sampled_ff, labels, ff, lead), pd, atol=1e-9)
    np.testing.assert_array_equal(lead_error_only(sampled_ff, labels, ff, 0.0), sampled_ff)


@pytest.mark.parametrize("override", ["control.feedforward_signal=sensed", "control.feedforward_lead_s=-0.01",
                                      "control.feedforward_lead_s=0.2", "control.feedforward_lead_shifts=phase"])
def test_bad_signal_settings_name_the_key(override):
    key = override.split("=")[0]
    with pytest.raises(ControlConfigError, match=key.replace(".", r"\.")):
        apply_overrides(rehab_env_config(), [override]).validate()
