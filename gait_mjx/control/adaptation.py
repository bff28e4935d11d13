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

What it learns from (``control.feedforward_signal``, as the offline ILC): "applied" = the PD torque in the loop
at the step's phase. Under a sensing delay of k physics steps that PD reads the joints of k steps ago against
the present reference, so its fixed point is q(t - k dt) = q_ref(t), a true error of the delay times the joint
rate. "undelayed" = the PD on the *delay-aligned* error, the sensed joints against the reference of the phase
they were measured at (:func:`aligned_phases`), attributed ``control.feedforward_lead_s`` earlier (classic ILC's
learning lead), with the torque limit's anti-windup and the lead applied as ``control.feedforward_lead_shifts``
says (:func:`aligned_signal`): the online twin of the offline ILC's undelayed signal, with the same fixed point.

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


def adaptation_started(time_s: Any, after_s: float, physics_dt_s: float, xp: Any = jnp) -> Any:
    """1.0 once a control step starting at ``time_s`` (s since the reset) is at least ``after_s`` in
    (``control.feedforward_adapt_after_s``), else 0.0: half a physics step of slack, so that float32 (MJX) and
    float64 (the C twin) clocks agree at the threshold."""
    return (xp.asarray(time_s) >= after_s - 0.5 * physics_dt_s).astype(xp.float32)


def harmonics_mask(n_coeffs: int, harmonics: int, xp: Any = jnp) -> Any:
    """[2H+1] ones on a0 and on the cos / sin terms of harmonics 1..``harmonics``, zeros above (0 = all H)."""
    h = (n_coeffs - 1) // 2
    k = xp.arange(1, h + 1)
    keep = (k <= (harmonics or h)).astype(xp.float32)
    return xp.concatenate([xp.ones(1), keep, keep])


def adapt_feedforward(coeffs: Any, pd_torque_nm: Any, phase: Any, step: Any, xp: Any = jnp, harmonics: int = 0) -> Any:
    """``coeffs`` [n_act, 2H+1] (N*m) after one physics step of feedback-error learning on the PD torque
    ``pd_torque_nm`` [n_act] (N*m) at ``phase``, with ``step`` from :func:`adapt_step_size`; only the harmonics
    up to ``harmonics`` adapt (``control.feedforward_adapt_harmonics``; 0 = all of the feedforward's), the rest
    keep the ILC's values: a narrower Q filter of the online loop."""
    n = coeffs.shape[-1]
    direction = fourier_projection_weights(n, xp) * phase_basis(phase, n, xp)
    if harmonics:
        direction = direction * harmonics_mask(n, harmonics, xp)
    direction = direction.astype(coeffs.dtype)
    return coeffs + step * pd_torque_nm[:, None] * direction[None, :]


def aligned_phases(phase: Any, delay_steps: int, physics_dt_s: Any, lead_s: Any, stride_time_s: Any, xp: Any = jnp) -> tuple[Any, Any]:
    """(phase of the joint state the sensors deliver at ``phase``, that is ``delay_steps`` physics steps earlier;
    the phase its error is learnt at, ``lead_s`` earlier still), both in [0, 1)."""
    measured = xp.mod(phase - delay_steps * physics_dt_s / stride_time_s, 1.0)
    return measured, xp.mod(measured - lead_s / stride_time_s, 1.0)


def aligned_signal(pd_torque_nm: Any, ff_measured_nm: Any, ff_learn_nm: Any, limit_nm: Any, xp: Any = jnp) -> Any:
    """The "undelayed" signal learnt at the learning phase: the law's torque at the measured phase, feedforward
    ``ff_measured_nm`` + PD ``pd_torque_nm`` clipped to +-``limit_nm`` (anti-windup: where the feedforward already
    reaches the limit the adaptation stops pushing it further), less the feedforward at the learning phase
    ``ff_learn_nm``. Passing ``ff_learn_nm = ff_measured_nm`` (``control.feedforward_lead_shifts=error``) leaves the
    PD part alone, classic ILC's lead; the feedforward at the learning phase ("torque", the offline ILC's default)
    moves the whole torque, as the ILC's fit of the sampled torques does: at x1 the adaptation then keeps the
    ILC's fixed point."""
    return xp.clip(ff_measured_nm + pd_torque_nm, -limit_nm, limit_nm) - ff_learn_nm
