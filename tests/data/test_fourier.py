"""The Fourier fit over gait phase: plain least squares and the smoothing (derivative-weighted) fit."""

from __future__ import annotations

import numpy as np
import pytest

from gait_mjx.data.fourier import fit_fourier, fourier_eval_np


def _signal(phase):
    return 3.0 + 2.0 * np.cos(2 * np.pi * phase) + 0.5 * np.sin(2 * np.pi * 3 * phase)


def _mean_sq_derivative(coeffs, n=400):
    return float(np.mean([fourier_eval_np(coeffs, p)[1] ** 2 for p in np.arange(n) / n]))


def test_plain_fit_recovers_the_series():
    phase = np.arange(200) / 200
    c = fit_fourier(phase, _signal(phase), 4)
    assert c[0] == pytest.approx(3.0) and c[1] == pytest.approx(2.0) and c[4 + 3] == pytest.approx(0.5)
    np.testing.assert_allclose(c[[2, 3, 4, 5, 6, 8]], 0.0, atol=1e-12)


def test_zero_derivative_weight_is_the_plain_fit():
    rng = np.random.default_rng(0)
    phase = rng.uniform(0, 1, 300)
    y = np.stack([_signal(phase), rng.normal(size=300)], axis=1)
    np.testing.assert_allclose(fit_fourier(phase, y, 5, 0.0), fit_fourier(phase, y, 5), atol=1e-12)


def test_derivative_weight_shrinks_high_harmonics_more_and_keeps_the_mean():
    phase = np.arange(500) / 500
    plain = fit_fourier(phase, _signal(phase), 4)
    smooth = fit_fourier(phase, _signal(phase), 4, derivative_weight=0.01)
    # a uniform grid: harmonic k is shrunk by exactly 1 / (1 + w (2 pi k)^2), the mean not at all
    assert smooth[0] == pytest.approx(plain[0], abs=1e-12)
    assert smooth[1] / plain[1] == pytest.approx(1 / (1 + 0.01 * (2 * np.pi) ** 2))
    assert smooth[4 + 3] / plain[4 + 3] == pytest.approx(1 / (1 + 0.01 * (2 * np.pi * 3) ** 2))
    assert smooth[4 + 3] / plain[4 + 3] < smooth[1] / plain[1] < 1.0
    assert _mean_sq_derivative(smooth) < _mean_sq_derivative(plain)


def test_derivative_weight_minimises_its_objective():
    rng = np.random.default_rng(1)
    phase = rng.uniform(0, 1, 400)
    y = _signal(phase) + 0.3 * rng.normal(size=400)
    w = 0.003

    def objective(c):
        f = np.array([fourier_eval_np(c, p)[0] for p in phase])
        return np.mean((y - f) ** 2) + w * _mean_sq_derivative(c)

    best = fit_fourier(phase, y, 3, w)
    for _ in range(20):
        assert objective(best) <= objective(best + 0.01 * rng.normal(size=best.shape)) + 1e-12


@pytest.mark.parametrize("w", [-0.1, float("nan"), float("inf")])
def test_bad_derivative_weight(w):
    with pytest.raises(ValueError, match="derivative_weight"):
        fit_fourier(np.arange(50) / 50, np.zeros(50), 2, w)


@pytest.mark.parametrize("h", [1, 3, 8])
def test_numpy_eval_is_the_series_and_its_derivative(h):
    """fourier_eval_np (the C twin's hot path, its harmonic rates cached per H) against the series written out."""
    rng = np.random.default_rng(h)
    coeffs = rng.normal(size=(2, 3, 2 * h + 1))  # batch dims before the coefficients
    for phase in (0.0, 0.37, 0.999):
        k = np.arange(1, h + 1)
        ang = 2 * np.pi * k * phase
        a, b = coeffs[..., 1 : h + 1], coeffs[..., h + 1 :]
        f = coeffs[..., 0] + (a * np.cos(ang) + b * np.sin(ang)).sum(-1)
        df = (2 * np.pi * k * (b * np.cos(ang) - a * np.sin(ang))).sum(-1)
        got_f, got_df = fourier_eval_np(coeffs, phase)
        assert got_f.shape == (2, 3) and got_df.shape == (2, 3)
        np.testing.assert_allclose(got_f, f, rtol=0, atol=1e-12)
        np.testing.assert_allclose(got_df, df, rtol=0, atol=1e-10)
    # the other H's cached rates did not leak into this one's
    assert fourier_eval_np(np.r_[0.0, np.ones(2 * h)], 0.25)[0] == pytest.approx(sum(np.cos(np.pi / 2 * k) + np.sin(np.pi / 2 * k) for k in range(1, h + 1)))
