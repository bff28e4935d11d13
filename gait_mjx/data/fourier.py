"""Periodic Fourier series over gait phase: least-squares fit (NumPy) and evaluation (pure JAX).

A series of ``H`` harmonics has ``2H + 1`` coefficients laid out as ``[a0, a1..aH, b1..bH]``:

    f(phase) = a0 + sum_k a_k cos(2 pi k phase) + b_k sin(2 pi k phase),   phase in [0, 1)

Derivatives are analytic. ``fourier_eval`` returns derivatives with respect to *phase*; divide by the
stride time (s) once for d/dt and by its square for d^2/dt^2 (phase advances at 1 / stride_time).
"""

from __future__ import annotations

import functools

import jax.numpy as jnp
import numpy as np

MIN_HARMONICS = 1


def n_harmonics(n_coeffs: int) -> int:
    """Number of harmonics H of a coefficient vector of length 2H + 1."""
    if n_coeffs < 3 or n_coeffs % 2 != 1:
        raise ValueError(f"a Fourier coefficient vector has length 2H+1 >= 3, got {n_coeffs}")
    return (n_coeffs - 1) // 2


def design_matrix(phase: np.ndarray, harmonics: int) -> np.ndarray:
    """[N, 2H+1] matrix of [1, cos(2 pi k phase)..., sin(2 pi k phase)...]."""
    phase = np.asarray(phase, dtype=np.float64)
    k = np.arange(1, harmonics + 1)
    ang = 2.0 * np.pi * phase[:, None] * k[None, :]
    return np.concatenate([np.ones((phase.size, 1)), np.cos(ang), np.sin(ang)], axis=1)


def fit_fourier(phase: np.ndarray, values: np.ndarray, harmonics: int, derivative_weight: float = 0.0) -> np.ndarray:
    """Least-squares Fourier coefficients [..., 2H+1] of ``values`` [N] or [N, C] sampled at ``phase`` [N].

    ``derivative_weight`` w >= 0 (phase^2) makes it a smoothing fit: it minimises
    mean((values - f)^2) + w * mean((df/dphase)^2), the second mean over one cycle, i.e. a ridge penalty of
    w * (2 pi k)^2 / 2 on harmonic k's a_k^2 + b_k^2 (the mean a0 is not penalised). w = 0: plain least squares."""
    if harmonics < MIN_HARMONICS:
        raise ValueError(f"harmonics must be >= {MIN_HARMONICS}, got {harmonics}")
    if not (np.isfinite(derivative_weight) and derivative_weight >= 0.0):
        raise ValueError(f"derivative_weight must be finite and >= 0, got {derivative_weight}")
    values = np.asarray(values, dtype=np.float64)
    a = design_matrix(phase, harmonics)
    if a.shape[0] < a.shape[1]:
        raise ValueError(f"{a.shape[0]} samples cannot determine {a.shape[1]} Fourier coefficients")
    if derivative_weight == 0.0:
        coeffs, *_ = np.linalg.lstsq(a, values, rcond=None)
        return coeffs.T  # [C, 2H+1] or [2H+1]
    k = np.arange(1, harmonics + 1, dtype=np.float64)
    penalty = derivative_weight * np.concatenate([[0.0], (2 * np.pi * k) ** 2 / 2, (2 * np.pi * k) ** 2 / 2])
    n = a.shape[0]
    coeffs = np.linalg.solve(a.T @ a / n + np.diag(penalty), a.T @ values / n)
    return coeffs.T


def fourier_eval(coeffs: jnp.ndarray, phase: jnp.ndarray):
    """Value and first two phase-derivatives of the series ``coeffs`` [..., 2H+1] at scalar ``phase``.

    Returns ``(f, df/dphase, d2f/dphase2)``, each of shape ``coeffs.shape[:-1]``. Pure JAX: jit/vmap safe.
    """
    h = (coeffs.shape[-1] - 1) // 2
    a0 = coeffs[..., 0]
    a = coeffs[..., 1 : h + 1]
    b = coeffs[..., h + 1 :]
    w = 2.0 * jnp.pi * jnp.arange(1, h + 1, dtype=coeffs.dtype)
    ang = w * phase
    c, s = jnp.cos(ang), jnp.sin(ang)
    f = a0 + jnp.sum(a * c + b * s, axis=-1)
    df = jnp.sum(w * (-a * s + b * c), axis=-1)
    ddf = jnp.sum(-(w**2) * (a * c + b * s), axis=-1)
    return f, df, ddf


def fourier_eval_np(coeffs: np.ndarray, phase: float) -> tuple[np.ndarray, np.ndarray]:
    """NumPy twin of :func:`fourier_eval` for one phase: (f, df/dphase) (the MuJoCo C walker and the
    feedforward's learning loop use it; float64)."""
    h = (coeffs.shape[-1] - 1) // 2
    w = _harmonic_rates(h)
    ang = w * phase
    c, s = np.cos(ang), np.sin(ang)
    a, b = coeffs[..., 1 : h + 1], coeffs[..., h + 1 :]
    # np.add.reduce is what np.sum runs, without its Python wrapper: this is called twice per physics step of
    # the C twin (the ILC's inner loop), where the wrapper was a third of the time
    return coeffs[..., 0] + np.add.reduce(a * c + b * s, -1), np.add.reduce(w * (-a * s + b * c), -1)


@functools.lru_cache(maxsize=None)
def _harmonic_rates(h: int) -> np.ndarray:
    """2 pi k for k = 1..h (read-only: shared by every call of ``fourier_eval_np``)."""
    w = 2.0 * np.pi * np.arange(1, h + 1)
    w.flags.writeable = False
    return w
