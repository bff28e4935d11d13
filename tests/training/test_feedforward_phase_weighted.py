"""experiments/feedforward_phase_weighted.py: its phase weight, its touchdown detection, and that its unweighted ILC
is the package's (``learn_feedforward``), so its held-ILC comparisons (docs/envs.md "How many harmonics the
feedforward needs") compare the ILC the env runs."""

import numpy as np
import pytest

from experiments import feedforward_phase_weighted as fpw


def test_phase_weight_is_one_outside_the_windows_and_zero_at_their_centre():
    phase = np.arange(1000) / 1000.0
    w = fpw.phase_weight(phase, [0.1, 0.6], before=0.05, after=0.05, depth=1.0)
    assert w.min() >= 0.0 and w.max() <= 1.0
    assert np.all(w[(np.abs(phase - 0.1) >= 0.05) & (np.abs(phase - 0.6) >= 0.05)] == 1.0)
    assert w[100] == pytest.approx(0.0) and w[600] == pytest.approx(0.0)  # the bump's top at each touchdown
    half = fpw.phase_weight(phase, [0.1], before=0.05, after=0.05, depth=0.5)
    assert half[100] == pytest.approx(0.5)
    # a window across phase 0 wraps: touchdown at 0.98, 0.04 after it is phase 0.02
    wrap = fpw.phase_weight(np.array([0.98, 0.0, 0.5]), [0.98], before=0.04, after=0.04, depth=1.0)
    assert wrap[0] == pytest.approx(0.0) and 0.0 < wrap[1] < 1.0 and wrap[2] == 1.0


def test_touchdowns_are_first_contacts_after_a_flight():
    dt = 0.002
    n = 2000
    phase = (np.arange(n) * dt / 1.0) % 1.0  # a 1 s stride
    force = np.zeros(n)
    for start in (300, 800, 1300, 1800):  # contact 0.6 s of each 1 s, starting at phase 0.6 (and a bounce)
        force[start:start + 300] = 500.0
    force[1310] = 0.0  # a one-step bounce right after a touchdown: not a new touchdown
    mean, all_phases = fpw.touchdown_phases(force, phase, dt, skip=100)
    assert len(all_phases) == 4
    assert mean == pytest.approx(0.6, abs=1e-9)


def test_the_unweighted_ilc_is_the_packages(tmp_path):
    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.feedforward import learn_feedforward
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.config import rehab_env_config

    short = ["control.feedforward_window_s=1.5", "control.feedforward_transient_s=0.5", "control.feedforward_harmonics=4",
             "control.feedforward_iterations=0", "control.feedforward_adapt_per_cycle=0"]
    env = WalkerEnv(apply_overrides(rehab_env_config(), short), load_references(default_reference_path(), ["2014004"]),
                    mass_scales=(1.0,))
    comb = env.nominal_combination(0)
    start = env.feedforward_start_states([comb])[0]
    ff, best, history = fpw.weighted_ilc(env, comb, start, None, iterations=2)
    c = env.config.control
    ref = learn_feedforward(env, comb, start, 2, c.feedforward_harmonics, c.feedforward_gain,
                            seconds=c.feedforward_window_s, transient_s=c.feedforward_transient_s)
    assert best == ref.best_iteration
    np.testing.assert_allclose(ff, ref.coeffs, rtol=1e-9, atol=1e-9)
    assert np.allclose(history, ref.rmse_rad, rtol=1e-9, atol=0)  # the same ILC: equal but for the last digits
    #   (ff + g * fit(tau - ff) here, (1 - g) * ff + g * fit(tau) there)
    assert np.abs(ref.candidates[-1]).max() > 1.0  # it learnt something, so the comparison is not of zeros
