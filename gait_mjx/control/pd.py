"""The lower-layer tracker: PD on the reference, optional gravity compensation, the learned residual, limits.

    tau = clip( Kp * (q_d - q) + Kd * (dq_d - dq)   [method's Eq. 21/26, PD on the tracking errors]
                + g_comp(q)                          [optional, off by default]
                + residual_scale * clip(a, -1, 1),   [the DDPG action, a in [-1, 1]^n]
                -limit, +limit )

All arrays are over the actuated joints (hip_r, knee_r, hip_l, knee_l[, ankle_r, ankle_l]); angles in
rad, rates in rad/s, torques in N*m. ``residual_scale = 0`` gives the plain PD baseline.

Each law is written once for both engines: ``xp`` is ``jax.numpy`` (the MJX env, the default) or ``numpy``
(the MuJoCo C twin, ``gait_mjx.envs.mujoco_c``), as in ``gait_mjx.envs.rig``. The gains and limits are
per walker (``WalkerSys.kp``, ``kd``, ``torque_limit_nm``), filled from :meth:`ControlConfig.gains`.

Gravity compensation (``leg_gravity_torque``) is computed from the MJX state itself: for each actuated
joint, the torque that holds the joint's distal subtree (e.g. thigh + shank + foot for a hip) against
gravity, about the joint axis, as if the joint's parent were fixed. For a swing leg that is exactly the
two-link model's G(q) (with the foot added); for a stance leg it is what a robot using a hip-fixed leg
model would add. It uses ``subtree_com`` and ``body_subtreemass`` so it follows every subject and
mass scale without extra parameters.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import jax
import jax.numpy as jnp

from gait_mjx.config import check_numbers


# the ILC's learning signals (ControlConfig.feedforward_signal; gait_mjx.envs.feedforward.rollout_pd_ff)
FEEDFORWARD_SIGNALS = ("applied", "undelayed")
# what the ILC's lead moves (ControlConfig.feedforward_lead_shifts; gait_mjx.envs.feedforward.lead_error_only)
FEEDFORWARD_LEAD_SHIFTS = ("torque", "error")


class ControlConfigError(ValueError):
    """A control option that cannot be used."""


@dataclasses.dataclass(frozen=True)
class ControlConfig:
    """PD gains, residual scale and torque limits (N*m, N*m/rad, N*m*s/rad)."""

    kp_hip: float = 300.0
    kd_hip: float = 20.0
    kp_knee: float = 200.0
    kd_knee: float = 10.0
    kp_ankle: float = 100.0  # used only when the ankles are driven
    kd_ankle: float = 5.0
    residual_scale_nm: float = 20.0  # N*m per unit action; 0 = plain PD baseline
    gravity_compensation: bool = False
    hip_torque_limit_nm: float = 80.0  # symmetric; admits the method's hip 0..50 N*m
    knee_torque_limit_nm: float = 80.0  # symmetric; admits the method's knee -10..60 N*m
    ankle_torque_limit_nm: float = 60.0
    pd_at_physics_rate: bool = True  # PD re-evaluated every physics step (residual held per control step)
    # feedforward torque of the gait phase, learnt per subject by iterative learning control on the MuJoCo C
    # twin (gait_mjx.envs.feedforward): tau = PD + tau_ff(phase) + residual; 0 iterations = off
    feedforward_iterations: int = 0
    feedforward_harmonics: int = 10
    feedforward_gain: float = 0.5  # ILC step towards the applied torque, 0 < gain <= 1
    feedforward_window_s: float = 5.0  # simulated seconds of each ILC iteration's rollout
    feedforward_transient_s: float = 2.0  # of which the first are not fitted nor scored
    # > 0: every ILC iteration's feedforward is also run this many seconds on the MJX walker itself (one
    # batched rollout, scored after feedforward_transient_s) and the best there is kept; 0 = the C twin's best
    feedforward_check_s: float = 0.0
    # > 0: the feedforward (if any: ignored with feedforward_iterations = 0) also adapts online, per physics step,
    # by feedback-error learning on feedforward_signal's signal (gait_mjx.control.adaptation): this fraction of the
    # way to its Fourier fit per stride, from the ILC's feedforward at every reset; 0 = the ILC's feedforward held fixed
    feedforward_adapt_per_cycle: float = 0.0
    # the online adaptation moves only the feedforward's harmonics 1..this (and its mean); 0 = all of them
    feedforward_adapt_harmonics: int = 0
    # the online adaptation starts this many seconds after a reset (control steps that begin earlier hold the
    # ILC's feedforward: the start's transient, whose errors are not the gait's, is not learnt); 0 = from the reset
    feedforward_adapt_after_s: float = 0.0
    # the PD reads the joint angles and rates of this many physics steps ago (a robot's sensing and bus delay;
    # 0 = the state of this very step, as before); the observation and the reward read the present state
    sensing_delay_steps: int = 0
    # what each ILC iteration fits (gait_mjx.envs.feedforward.FEEDFORWARD_SIGNALS): "applied" = the applied torque
    # of every control step, labelled with the step's starting phase (as before); "undelayed" = at every physics
    # step, the law's torque on the joint state as it is then (not as delayed sensors read it), at that step's phase
    feedforward_signal: str = "applied"
    # the ILC's learning lead (s): a torque sampled at time t is fitted at the phase of t - lead; 0 = at its own phase
    feedforward_lead_s: float = 0.0
    # what the lead moves: "torque" = the whole sampled torque, feedforward included (u_k+1(t) = u_k(t + lead) +
    # L e_k(t + lead), as before); "error" = only its PD part, the feedforward staying at its phase (classic ILC,
    # u_k+1(t) = u_k(t) + L e_k(t + lead)); the same in the online adaptation (gait_mjx.control.adaptation)
    feedforward_lead_shifts: str = "torque"

    def validate(self) -> None:
        check_numbers(self, "env.control", None, ControlConfigError)  # every number finite, new fields included
        if self.feedforward_iterations < 0 or not (1 <= self.feedforward_harmonics <= 30) or not (0 < self.feedforward_gain <= 1):
            raise ControlConfigError(
                f"control.feedforward_iterations = {self.feedforward_iterations!r} (>= 0), feedforward_harmonics = "
                f"{self.feedforward_harmonics!r} (1..30), feedforward_gain = {self.feedforward_gain!r} (0 < gain <= 1)")
        if not (0 <= self.feedforward_transient_s < self.feedforward_window_s <= 60):
            raise ControlConfigError(
                f"control.feedforward_window_s = {self.feedforward_window_s!r} and feedforward_transient_s = "
                f"{self.feedforward_transient_s!r}: expected 0 <= transient < window <= 60 s")
        if self.feedforward_check_s != 0 and not (self.feedforward_transient_s < self.feedforward_check_s <= 60):
            raise ControlConfigError(
                f"control.feedforward_check_s = {self.feedforward_check_s!r}: expected 0 (off) or "
                f"feedforward_transient_s ({self.feedforward_transient_s!r}) < check <= 60 s")
        if not (0 <= self.feedforward_adapt_per_cycle <= 1):
            raise ControlConfigError(
                f"control.feedforward_adapt_per_cycle = {self.feedforward_adapt_per_cycle!r}: expected 0 (off) .. 1 per stride")
        if not (isinstance(self.feedforward_adapt_harmonics, int) and 0 <= self.feedforward_adapt_harmonics <= self.feedforward_harmonics):
            raise ControlConfigError(
                f"control.feedforward_adapt_harmonics = {self.feedforward_adapt_harmonics!r}: expected a whole number 0 (all) .. "
                f"feedforward_harmonics ({self.feedforward_harmonics})")
        if not (0.0 <= self.feedforward_adapt_after_s <= 60.0):
            raise ControlConfigError(
                f"control.feedforward_adapt_after_s = {self.feedforward_adapt_after_s!r}: expected 0 (from the reset) .. 60 s")
        if not (isinstance(self.sensing_delay_steps, int) and 0 <= self.sensing_delay_steps <= 50):
            raise ControlConfigError(
                f"control.sensing_delay_steps = {self.sensing_delay_steps!r}: expected a whole number of physics steps, 0..50")
        if not (0.0 <= self.feedforward_lead_s <= 0.1):
            raise ControlConfigError(f"control.feedforward_lead_s = {self.feedforward_lead_s!r}: expected 0 .. 0.1 s")
        if self.feedforward_lead_shifts not in FEEDFORWARD_LEAD_SHIFTS:
            raise ControlConfigError(
                f"control.feedforward_lead_shifts = {self.feedforward_lead_shifts!r}: expected one of {', '.join(FEEDFORWARD_LEAD_SHIFTS)}")
        if self.feedforward_signal not in FEEDFORWARD_SIGNALS:
            raise ControlConfigError(
                f"control.feedforward_signal = {self.feedforward_signal!r}: expected one of {', '.join(FEEDFORWARD_SIGNALS)}")
        for name in ("hip_torque_limit_nm", "knee_torque_limit_nm", "ankle_torque_limit_nm"):
            v = float(getattr(self, name))
            if not (v > 0 and v < float("inf")):
                raise ControlConfigError(f"control.{name} = {v!r}: torque limits must be > 0 N*m")
        for name in ("kp_hip", "kd_hip", "kp_knee", "kd_knee", "kp_ankle", "kd_ankle", "residual_scale_nm"):
            v = float(getattr(self, name))
            if not (v >= 0 and v < float("inf")):
                raise ControlConfigError(f"control.{name} = {v!r}: gains and residual scale must be >= 0")

    @property
    def adapts_feedforward(self) -> bool:
        """Whether the feedforward adapts online: a gain > 0 on a learnt feedforward (without one,
        ``feedforward_iterations`` = 0, the gain has nothing to adapt and is ignored)."""
        return self.feedforward_adapt_per_cycle > 0 and self.feedforward_iterations > 0

    def torque_limits(self) -> tuple[float, float, float]:
        return (self.hip_torque_limit_nm, self.knee_torque_limit_nm, self.ankle_torque_limit_nm)

    def gains(self, ankle_driven: bool) -> tuple[jax.Array, jax.Array, jax.Array]:
        """(kp, kd, limit) per actuated joint, in actuator order."""
        kp = [self.kp_hip, self.kp_knee, self.kp_hip, self.kp_knee]
        kd = [self.kd_hip, self.kd_knee, self.kd_hip, self.kd_knee]
        lim = [self.hip_torque_limit_nm, self.knee_torque_limit_nm] * 2
        if ankle_driven:
            kp += [self.kp_ankle] * 2
            kd += [self.kd_ankle] * 2
            lim += [self.ankle_torque_limit_nm] * 2
        f = lambda x: jnp.asarray(x, jnp.float32)
        return f(kp), f(kd), f(lim)


def pd_torque(q: Any, dq: Any, q_ref: Any, dq_ref: Any, kp: Any, kd: Any) -> Any:
    """Kp * (q_ref - q) + Kd * (dq_ref - dq) (N*m); JAX or NumPy arrays alike."""
    return kp * (q_ref - q) + kd * (dq_ref - dq)


def compose_torque(pd: Any, action: Any, residual_scale: Any, limit: Any, gravity: Any | None = None, xp: Any = jnp) -> Any:
    """PD (+ gravity) + residual_scale * clip(action, -1, 1), clipped to +-limit (N*m)."""
    tau = pd + residual_scale * xp.clip(action, -1.0, 1.0)
    if gravity is not None:
        tau = tau + gravity
    return xp.clip(tau, -limit, limit)


def leg_gravity_torque(subtree_com: Any, subtree_mass: Any, anchor: Any, axis: Any, gravity: Any, xp: Any = jnp) -> Any:
    """Torque (N*m) about ``axis`` through ``anchor`` that holds a subtree of mass ``subtree_mass`` at
    ``subtree_com`` against ``gravity`` (m/s^2 vector). Arrays: [n, 3], [n], [n, 3], [n, 3], [3]."""
    moment = xp.cross(subtree_com - anchor, subtree_mass[:, None] * gravity[None, :])
    return -xp.sum(moment * axis, axis=-1)
