"""Online adaptation of the phase feedforward: the repetitive-control loop of the robot, per physics step.

The ILC (``gait_mjx.envs.feedforward``) learns each subject's feedforward offline, on the nominal walker.
A robot whose links are heavier or lighter than its model (the +-5 % mass test) then carries a
feedforward that is a few per cent short, and the PD makes up the difference with a tracking error.
Feedback-error learning closes that gap online: the PD's own torque is the error signal, and the
feedforward's Fourier coefficients move towards it at every physics step,

    c  <-  c + step * w * basis(phase) (x) tau_pd,        step = gain_per_cycle * dt_physics / stride_time_s
    basis(phase) = [1, cos(2 pi k phase)..., sin(2 pi k phase)...],   w = [1, 2, ..., 2]

so that over one stride the coefficients move ``gain_per_cycle`` of the way to the Fourier fit of the PD
torque (the same step the offline ILC makes per iteration, ``feedforward_gain``, done while walking). The
feedforward then takes the load the PD was carrying and the PD's error falls; at a fixed point the PD
torque has no component in the feedforward's ``H`` harmonics. Only the ``H`` harmonics adapt (a
low-pass "Q filter" by construction: no torque faster than harmonic H is learnt).

Written once for both engines (``xp`` = ``jax.numpy`` or ``numpy``), as ``gait_mjx.control.pd``.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp


def fourier_projection_weights(n_coeffs: int, xp: Any = jnp) -> Any:
    """[2H+1] weights that turn a mean of ``f * basis`` over a cycle into the Fourier coefficients of ``f``
    (layout ``[a0, a1..aH, b1..bH]`` of ``gait_mjx.data.fourier``): 1 for a0, 2 for every cos / sin term."""
    return xp.concatenate([xp.ones(1), 2.0 * xp.ones(n_coeffs - 1)])


def phase_basis(phase: Any, n_coeffs: int, xp: Any = jnp) -> Any:
    """[2H+1] basis ``[1, cos(2 pi k phase)..., sin(2 pi k phase)...]`` at a scalar ``phase``."""
    h = (n_coeffs - 1) // 2
    ang = 2.0 * xp.pi * xp.arange(1, h + 1) * phase
    return xp.concatenate([xp.ones(1), xp.cos(ang), xp.sin(ang)])


def adapt_step_size(gain_per_cycle: Any, physics_dt_s: Any, stride_time_s: Any) -> Any:
    """The per-physics-step factor ``gain_per_cycle * dt / stride_time`` (one stride = stride_time / dt steps)."""
    return gain_per_cycle * physics_dt_s / stride_time_s


def adapt_feedforward(coeffs: Any, pd_torque_nm: Any, phase: Any, step: Any, xp: Any = jnp) -> Any:
    """``coeffs`` [n_act, 2H+1] (N*m) after one physics step of feedback-error learning on the PD torque
    ``pd_torque_nm`` [n_act] (N*m) at ``phase``, with ``step`` from :func:`adapt_step_size`."""
    n = coeffs.shape[-1]
    direction = (fourier_projection_weights(n, xp) * phase_basis(phase, n, xp)).astype(coeffs.dtype)
    return coeffs + step * pd_torque_nm[:, None] * direction[None, :]
