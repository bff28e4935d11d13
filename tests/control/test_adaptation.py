"""The online adaptation of the feedforward (gait_mjx.control.adaptation): one stride moves the coefficients
``gain_per_cycle`` of the way to the Fourier fit of the PD torque; NumPy and JAX agree; the env and its C
twin adapt alike; bad settings name the key."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.control.adaptation import adapt_feedforward, adapt_step_size, phase_basis
from gait_mjx.control.pd import ControlConfigError
from gait_mjx.data.fourier import fit_fourier
from gait_mjx.training.config import rehab_env_config

H = 4
STRIDE_S, DT_S = 1.1, 0.002


def _one_stride(torque_of_phase, gain, coeffs=None, xp=np):
    n = int(round(STRIDE_S / DT_S))
    c = np.zeros((2, 2 * H + 1)) if coeffs is None else coeffs
    c = xp.asarray(c)
    step = adapt_step_size(gain, DT_S, STRIDE_S)
    for i in range(n):
        ph = i / n
        c = adapt_feedforward(c, xp.asarray(torque_of_phase(ph)), ph, step, xp=xp)
    return np.asarray(c)


def test_one_stride_moves_the_coefficients_gain_of_the_way_to_the_pd_torques_fit():
    def tau(ph):  # two joints: a constant + harmonics 1 and 3
        return np.array([3.0 + 2.0 * np.cos(2 * np.pi * ph), -1.5 * np.sin(2 * np.pi * 3 * ph) + 0.5])

    fit = fit_fourier(np.arange(550) / 550, np.stack([tau(p) for p in np.arange(550) / 550]), H)
    for gain in (0.25, 1.0):
        np.testing.assert_allclose(_one_stride(tau, gain), gain * fit, atol=1e-9)


def test_a_torque_above_the_feedforwards_harmonics_is_not_learnt():
    moved = _one_stride(lambda ph: np.array([np.cos(2 * np.pi * (H + 1) * ph), 0.0]), 1.0)
    assert np.abs(moved).max() < 1e-9  # the Fourier basis is the loop's low-pass filter


def test_numpy_and_jax_are_one_law():
    rng = np.random.default_rng(0)
    c0 = rng.normal(size=(2, 2 * H + 1))
    taus = rng.normal(size=(20, 2))
    step = adapt_step_size(0.3, DT_S, STRIDE_S)
    c_np, c_jx = c0.copy(), jnp.asarray(c0, jnp.float32)
    for i, t in enumerate(taus):
        c_np = adapt_feedforward(c_np, t, i / 20, step, xp=np)
        c_jx = adapt_feedforward(c_jx, jnp.asarray(t, jnp.float32), i / 20, step)
    np.testing.assert_allclose(np.asarray(c_jx), c_np, rtol=1e-5, atol=1e-6)
    assert phase_basis(0.25, 2 * H + 1, np).shape == (2 * H + 1,)


@pytest.mark.parametrize("override", ["control.feedforward_adapt_per_cycle=-0.1", "control.feedforward_adapt_per_cycle=1.5",
                                      "control.feedforward_adapt_per_cycle=nan"])
def test_bad_adaptation_settings_name_the_key(override):
    with pytest.raises(ValueError, match="control.feedforward_adapt_per_cycle"):  # a one-line error naming the key
        apply_overrides(rehab_env_config(), [override]).validate()


def test_adapting_without_a_learnt_feedforward_says_what_to_set():
    with pytest.raises(ControlConfigError, match="feedforward_iterations > 0"):
        apply_overrides(rehab_env_config(), ["control.feedforward_iterations=0",
                                             "control.feedforward_adapt_per_cycle=0.2"]).validate()


def test_the_env_and_its_c_twin_adapt_alike_and_a_reset_starts_from_the_ilcs_feedforward():
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.mujoco_c import CWalker
    from gait_mjx.envs.walker_env import WalkerEnv

    cfg = apply_overrides(rehab_env_config(), ["control.feedforward_iterations=1", "control.feedforward_check_s=0",
                                               "control.feedforward_adapt_per_cycle=0.5", "reset.random_phase=false",
                                               "reset.noise_q_rad=0", "reset.noise_dq_radps=0"])
    subj = load_references(default_reference_path(), ["2014015"])
    learnt = {"2014015": np.random.default_rng(1).normal(0.0, 3.0, (4, 2 * cfg.control.feedforward_harmonics + 1))}
    env = WalkerEnv(cfg, subj, feedforward=learnt)
    assert env.uses_feedforward_adaptation
    s = jax.jit(env.reset)(jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(s.info["ff_adapt"]), learnt["2014015"], rtol=1e-6)
    cw = CWalker(env)
    cw.set_state(s)
    step = jax.jit(env.step)
    for _ in range(20):
        s = step(s, jnp.zeros(4))
        cw.control_step(np.zeros(4))
    moved = np.asarray(s.info["ff_adapt"]) - learnt["2014015"]
    assert np.abs(moved).max() > 1e-3  # it adapted
    # the same law on each engine's own (nearly equal) state: the same adaptation within 2 %
    np.testing.assert_allclose(cw.feedforward - learnt["2014015"], moved, rtol=0.02, atol=0.02 * np.abs(moved).max())
