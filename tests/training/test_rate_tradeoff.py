"""experiments/rate_tradeoff.py: its offline first-order low-pass (the --filter-hz rows)."""

import numpy as np
import pytest

from experiments.rate_tradeoff import lowpass_first_order, rate_rms


def test_the_lowpass_passes_a_constant_and_steps_towards_a_step_by_its_cutoff():
    dt, fc = 0.01, 10.0
    assert np.allclose(lowpass_first_order(np.full((50, 2), 3.0), dt, fc), 3.0)
    y = lowpass_first_order(np.r_[0.0, np.ones(200)], dt, fc)
    b = 1 - np.exp(-dt * 2 * np.pi * fc)
    assert y[1] == pytest.approx(b) and y[2] == pytest.approx(b + (1 - b) * b)  # causal: one step of the ODE per sample
    assert np.all(np.diff(y) >= 0) and y[-1] == pytest.approx(1.0, abs=1e-6)


def test_the_lowpass_lowers_the_rate_of_a_fast_signal_more_than_of_a_slow_one():
    dt = 0.01
    t = np.arange(0, 10, dt)
    slow, fast = np.sin(2 * np.pi * 1.0 * t), np.sin(2 * np.pi * 20.0 * t)
    keep = lambda x: rate_rms(lowpass_first_order(x, dt, 8.0)[200:], dt) / rate_rms(x[200:], dt)
    assert keep(slow) > 0.95 and keep(fast) < 0.6
