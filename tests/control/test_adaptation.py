"""The online adaptation of the feedforward (gait_mjx.control.adaptation): one stride moves the coefficients
``gain_per_cycle`` of the way to the Fourier fit of the PD torque; NumPy and JAX agree; the env and its C
twin adapt alike; bad settings name the key."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.control.adaptation import adapt_feedforward, adapt_step_size, aligned_phases, aligned_signal, phase_basis
from gait_mjx.control.pd import pd_torque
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


def test_a_narrower_adaptation_leaves_the_harmonics_above_it_as_they_were():
    def tau(ph):
        return np.array([1.0 + np.cos(2 * np.pi * ph) + np.cos(2 * np.pi * 3 * ph), 0.0])

    c0 = np.random.default_rng(2).normal(size=(2, 2 * H + 1))
    full = _one_stride(tau, 1.0, c0)
    n = int(round(STRIDE_S / DT_S))
    c, step = c0.copy(), adapt_step_size(1.0, DT_S, STRIDE_S)
    for i in range(n):
        c = adapt_feedforward(c, tau(i / n), i / n, step, xp=np, harmonics=2)
    moved = c - c0
    np.testing.assert_allclose(moved[:, [0, 1, 2, 1 + H, 2 + H]], (full - c0)[:, [0, 1, 2, 1 + H, 2 + H]], atol=1e-9)
    np.testing.assert_array_equal(moved[:, [3, 4, 3 + H, 4 + H]], 0.0)  # harmonic 3's cos stayed the ILC's
    assert abs((full - c0)[0, 3]) > 0.5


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


def test_the_aligned_phases_go_back_by_the_delay_and_then_the_lead_and_wrap():
    measured, learn = aligned_phases(0.5, 2, DT_S, 0.02, 1.0, xp=np)
    np.testing.assert_allclose([measured, learn], [0.5 - 2 * DT_S, 0.5 - 2 * DT_S - 0.02])
    measured, learn = aligned_phases(0.001, 1, DT_S, 0.0, 1.0, xp=np)
    np.testing.assert_allclose([measured, learn], [0.999, 0.999])
    jm, jl = aligned_phases(jnp.float32(0.3), 1, DT_S, 0.01, STRIDE_S)
    np.testing.assert_allclose([float(jm), float(jl)], aligned_phases(0.3, 1, DT_S, 0.01, STRIDE_S, xp=np), atol=1e-6)


def test_a_walker_that_tracks_exactly_teaches_nothing_on_the_aligned_error_but_does_on_the_loops():
    """A joint that follows its reference exactly, read by sensors k physics steps late: the loop's PD (sensed
    against the present reference) sees delay x rate and would teach it; the delay-aligned PD sees zero."""
    q_ref = lambda ph: 0.4 * np.sin(2 * np.pi * ph)  # rad
    dq_ref = lambda ph: 0.4 * 2 * np.pi * np.cos(2 * np.pi * ph) / STRIDE_S  # rad/s
    k, kp, kd = 3, 4800.0, 40.0
    for ph in np.linspace(0.0, 1.0, 17, endpoint=False):
        delivered = ph - k * DT_S / STRIDE_S  # the phase of the state the sensors deliver now
        q, dq = q_ref(delivered), dq_ref(delivered)
        loop = pd_torque(q, dq, q_ref(ph), dq_ref(ph), kp, kd)
        measured, _ = aligned_phases(ph, k, DT_S, 0.02, STRIDE_S, xp=np)
        aligned = pd_torque(q, dq, q_ref(measured), dq_ref(measured), kp, kd)
        assert abs(aligned) < 1e-6
        if abs(np.cos(2 * np.pi * ph)) > 0.5:  # where the joint moves: Kp x delay x rate
            assert abs(loop) > 0.5 * kp * k * DT_S * abs(dq_ref(ph))


def test_the_torque_limit_stops_the_adaptation_pushing_past_it():
    lim = np.array([80.0, 80.0])
    ff = np.array([70.0, -10.0])
    np.testing.assert_allclose(aligned_signal(np.array([20.0, 5.0]), ff, ff, lim, xp=np), [10.0, 5.0])
    ff = np.array([85.0, -60.0])
    np.testing.assert_allclose(aligned_signal(np.array([30.0, -30.0]), ff, ff, lim, xp=np), [-5.0, -20.0])
    np.testing.assert_allclose(np.asarray(aligned_signal(jnp.array([20.0]), jnp.array([70.0]), jnp.array([70.0]), jnp.array([80.0]))), [10.0])


def test_a_torque_lead_teaches_the_feedforwards_own_advance_and_an_error_lead_does_not():
    """With no PD torque left, "error" (the feedforward at its own phase) teaches nothing; "torque" teaches
    ff(measured) - ff(learnt), the feedforward moving towards its own time-advanced copy (the offline ILC's fit)."""
    lim = np.array([80.0])
    ff_m, ff_l = np.array([12.0]), np.array([10.0])
    np.testing.assert_allclose(aligned_signal(np.zeros(1), ff_m, ff_m, lim, xp=np), [0.0])
    np.testing.assert_allclose(aligned_signal(np.zeros(1), ff_m, ff_l, lim, xp=np), [2.0])


@pytest.mark.parametrize("override", ["control.feedforward_adapt_per_cycle=-0.1", "control.feedforward_adapt_per_cycle=1.5",
                                      "control.feedforward_adapt_per_cycle=nan", "control.feedforward_adapt_harmonics=-1",
                                      "control.feedforward_adapt_harmonics=99", "control.feedforward_adapt_after_s=-1",
                                      "control.feedforward_adapt_after_s=61", "control.feedforward_adapt_after_s=inf"])
def test_bad_adaptation_settings_name_the_key(override):
    with pytest.raises(ValueError, match=override.split("=")[0].replace(".", r"\.")):  # a one-line error naming the key
        apply_overrides(rehab_env_config(), [override]).validate()


def test_without_a_learnt_feedforward_the_adaptation_gain_is_ignored():
    """The named configs adapt; turning the ILC off (one key) turns the adaptation off with it."""
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv

    cfg = apply_overrides(rehab_env_config(), ["control.feedforward_iterations=0"])
    cfg.validate()
    assert cfg.control.feedforward_adapt_per_cycle > 0 and not cfg.control.adapts_feedforward
    env = WalkerEnv(cfg, load_references(default_reference_path(), ["2014015"]))
    assert not env.uses_feedforward_adaptation
    assert "ff_adapt" not in jax.eval_shape(env.reset, jax.random.PRNGKey(0)).info  # the state's tree: traced, not compiled


ADAPT_AFTER_S = 0.1


@pytest.fixture(scope="module")
def adapting():
    """An env that adapts a known feedforward after ``ADAPT_AFTER_S`` from a deterministic reset, with its jitted
    reset and step: one compile of each shared by the two tests below (each env step program costs ~15 s)."""
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv

    cfg = apply_overrides(rehab_env_config(), ["control.feedforward_iterations=1", "control.feedforward_check_s=0",
                                               "control.feedforward_adapt_per_cycle=0.5",
                                               f"control.feedforward_adapt_after_s={ADAPT_AFTER_S}",
                                               "reset.random_phase=false", "reset.noise_q_rad=0", "reset.noise_dq_radps=0"])
    subj = load_references(default_reference_path(), ["2014015"])
    learnt = {"2014015": np.random.default_rng(1).normal(0.0, 3.0, (4, 2 * cfg.control.feedforward_harmonics + 1))}
    env = WalkerEnv(cfg, subj, feedforward=learnt)
    return env, learnt, jax.jit(env.reset), jax.jit(env.step)


def test_the_env_and_its_c_twin_adapt_alike_and_a_reset_starts_from_the_ilcs_feedforward(adapting):
    from gait_mjx.envs.mujoco_c import CWalker

    env, learnt, reset, step = adapting
    assert env.uses_feedforward_adaptation
    s = reset(jax.random.PRNGKey(0))
    np.testing.assert_allclose(np.asarray(s.info["ff_adapt"]), learnt["2014015"], rtol=1e-6)
    cw = CWalker(env)
    cw.set_state(s)
    for _ in range(round(ADAPT_AFTER_S / env.dt) + 20):  # the start delay (next test), then 20 adapting steps
        s = step(s, jnp.zeros(4))
        cw.control_step(np.zeros(4))
    moved = np.asarray(s.info["ff_adapt"]) - learnt["2014015"]
    assert np.abs(moved).max() > 1e-3  # it adapted
    # the same law on each engine's own (nearly equal) state: the same adaptation within 2 %
    np.testing.assert_allclose(cw.feedforward - learnt["2014015"], moved, rtol=0.02, atol=0.02 * np.abs(moved).max())


def test_the_adaptation_waits_its_start_delay_on_both_engines(adapting):
    """control.feedforward_adapt_after_s: the feedforward is held for the control steps that begin before it
    (the ILC's, exactly), then adapts on the env and on its C twin alike."""
    from gait_mjx.envs.mujoco_c import CWalker

    env, learnt, reset, step = adapting
    s = reset(jax.random.PRNGKey(0))
    ff0 = np.asarray(s.info["ff_adapt"])
    cw = CWalker(env)
    cw.set_state(s)
    cff0 = cw.feedforward.copy()
    held = round(ADAPT_AFTER_S / env.dt)  # control steps that begin before 0.1 s
    for _ in range(held):
        s = step(s, jnp.zeros(4))
        cw.control_step(np.zeros(4))
    np.testing.assert_array_equal(np.asarray(s.info["ff_adapt"]), ff0)  # held, to the bit
    np.testing.assert_array_equal(cw.feedforward, cff0)
    for _ in range(20):
        s = step(s, jnp.zeros(4))
        cw.control_step(np.zeros(4))
    moved = np.asarray(s.info["ff_adapt"]) - learnt["2014015"]
    assert np.abs(moved).max() > 1e-3  # it adapts once the delay is over
    np.testing.assert_allclose(cw.feedforward - learnt["2014015"], moved, rtol=0.02, atol=0.02 * np.abs(moved).max())
