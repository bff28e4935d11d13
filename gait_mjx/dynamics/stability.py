"""The PD stability analysis in numbers, on the two-link leg simulated by MuJoCo C (float64, RK4).

Regulation (constant target ``q_d``), with gravity compensation (the method's Eqs. 21-25, corrected)::

    tau = Kp e - Kd dq + G(q),   e = q_d - q
    V   = 1/2 dq^T M(q) dq + 1/2 e^T Kp e          (NOT Eq. 23's 1/2 de^T Kd de)
    dV/dt = dq^T (tau - C dq - G - Fv dq) + 1/2 dq^T dM/dt dq - e^T Kp dq
          = -dq^T (Kd + Fv) dq + 1/2 dq^T (dM/dt - 2C) dq = -dq^T (Kd + Fv) dq <= 0

(the skew symmetry of dM/dt - 2C removes the middle term; V is positive definite in (e, dq), so with
LaSalle the leg settles at ``q_d``). Eq. 23's ``1/2 de^T M de + 1/2 de^T Kd de`` is zero at rest and grows
as soon as the leg starts to move: it is not a Lyapunov function of this loop (its second term has no
link to e at all). Plain PD without gravity compensation settles at an offset ``q*`` with
``Kp (q_d - q*) = G(q*)``; there the non-increasing function is the total energy with the PD spring,
``W = T + U(q) + 1/2 e^T Kp e`` (dW/dt = -dq^T (Kd + Fv) dq as well).

Tracking a reference ``q_d(t)`` (PD on ``e = q_d - q``, ``de = dq_d - dq``) with three feedforwards:
``pd`` (none), ``pd_g`` (+ G(q)) and ``pd_id`` (+ M(q_d) ddq_d + C(q_d, dq_d) dq_d + G(q_d) + Fv dq_d, the
reference's inverse dynamics). The error of ``pd``/``pd_g`` stays bounded (the unmodelled torques act
as a bounded disturbance on an exponentially stable loop); a quasi-static estimate of the bound is the
disturbance over the stiffness, ``max |tau_missing| / Kp`` per joint, reported beside what is seen.

The controller runs at every physics step (zero-order hold over the RK4 step) unless ``control_dt`` is
larger (then it is held over ``control_dt``, like the walker env's 100 Hz residual).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from gait_mjx.data.fourier import fourier_eval
from gait_mjx.data.reference import JOINTS, SubjectReference
from gait_mjx.dynamics import two_link as tl

HIP, KNEE = JOINTS.index("hip_r"), JOINTS.index("knee_r")
MODES = ("pd", "pd_g", "pd_id")


def _gains(kp, kd) -> tuple[np.ndarray, np.ndarray]:
    kp = np.asarray(kp, dtype=np.float64).reshape(-1)
    kd = np.asarray(kd, dtype=np.float64).reshape(-1)
    if kp.shape != (2,) or kd.shape != (2,):
        raise ValueError(f"gains must be [hip, knee]: kp {kp.shape}, kd {kd.shape}")
    if not (np.all(kp > 0) and np.all(kd >= 0) and np.all(np.isfinite(kp)) and np.all(np.isfinite(kd))):
        raise ValueError(f"gains must be finite with kp > 0 and kd >= 0, got kp {kp}, kd {kd}")
    return kp, kd


def lyapunov(p: tl.TwoLinkParams, q, dq, q_d, kp) -> jax.Array:
    """V = 1/2 dq^T M(q) dq + 1/2 e^T Kp e with e = q_d - q (regulation: de = -dq), [...] in J."""
    q, dq, q_d = tl.joint_vectors(q=q, dq=dq, q_d=q_d)
    e = q_d - q
    return tl.kinetic_energy(p, q, dq) + 0.5 * jnp.sum(jnp.asarray(kp) * e**2, axis=-1)


def lyapunov_paper(p: tl.TwoLinkParams, q, dq, kd) -> jax.Array:
    """The method's Eq. 23 as printed: 1/2 de^T M de + 1/2 de^T Kd de (regulation: de = -dq)."""
    q, dq = tl.joint_vectors(q=q, dq=dq)
    return tl.kinetic_energy(p, q, dq) + 0.5 * jnp.sum(jnp.asarray(kd) * dq**2, axis=-1)


def energy_with_pd_spring(p: tl.TwoLinkParams, q, dq, q_d, kp) -> jax.Array:
    """W = T + U(q) + 1/2 e^T Kp e: non-increasing under plain PD regulation (no gravity compensation)."""
    return lyapunov(p, q, dq, q_d, kp) + tl.potential_energy(p, q)


# ------------------------------------------------------------------------------------------------
# simulation (MuJoCo C; the controller calls the analytic model's jitted JAX functions in float64)


def _make_model(p: tl.TwoLinkParams, dt: float, friction: bool):
    from gait_mjx.dynamics import two_link_leg

    model = two_link_leg.build_model(p, damping=friction, timestep_s=dt, integrator="rk4")
    return model, mujoco.MjData(model)


def _simulate(model, data, q0, dq0, t_end: float, control: Callable, control_dt: float | None):
    dt = model.opt.timestep
    n = int(round(t_end / dt))
    hold = 1 if not control_dt else max(1, int(round(control_dt / dt)))
    data.qpos[:] = q0
    data.qvel[:] = dq0
    mujoco.mj_forward(model, data)
    t = np.arange(n + 1) * dt
    qs, dqs, taus = np.zeros((n + 1, 2)), np.zeros((n + 1, 2)), np.zeros((n + 1, 2))
    qs[0], dqs[0] = data.qpos, data.qvel
    tau = np.zeros(2)
    for k in range(n):
        if k % hold == 0:
            tau = np.asarray(control(k, data.qpos.copy(), data.qvel.copy()), dtype=np.float64)
        taus[k] = tau
        data.ctrl[:] = tau
        mujoco.mj_step(model, data)
        qs[k + 1], dqs[k + 1] = data.qpos, data.qvel
    taus[n] = tau
    if not (np.all(np.isfinite(qs)) and np.all(np.isfinite(dqs))):
        raise FloatingPointError("two-link simulation diverged (non-finite state); lower the gains or the step")
    return t, qs, dqs, taus


def simulate_regulation(
    p: tl.TwoLinkParams,
    q0,
    q_d,
    kp,
    kd,
    dq0=(0.0, 0.0),
    t_end: float = 3.0,
    dt: float = 0.0005,
    gravity_compensation: bool = True,
    friction: bool = True,
) -> dict[str, np.ndarray]:
    """PD regulation to ``q_d`` from (``q0``, ``dq0``): trajectory and V, Eq. 23's V, W along it."""
    kp, kd = _gains(kp, kd)
    q_d = np.asarray(q_d, dtype=np.float64)
    with jax.enable_x64(True):
        p64 = p.astype(jnp.float64)
        grav = jax.jit(lambda x: tl.gravity(p64, x))
        model, data = _make_model(p, dt, friction)

        def control(_k, q, dq):
            tau = kp * (q_d - q) - kd * dq
            if gravity_compensation:
                tau = tau + np.asarray(grav(q))
            return tau

        t, qs, dqs, taus = _simulate(model, data, q0, dq0, t_end, control, None)
        v = np.asarray(lyapunov(p64, qs, dqs, q_d, kp))
        v_paper = np.asarray(lyapunov_paper(p64, qs, dqs, kd))
        w = np.asarray(energy_with_pd_spring(p64, qs, dqs, q_d, kp))
        vdot_theory = -np.einsum("ni,i,ni->n", dqs, kd + (np.array([p.fv1, p.fv2]) if friction else 0.0), dqs)
    return {"t": t, "q": qs, "dq": dqs, "tau": taus, "V": v, "V_paper": v_paper, "W": w, "dVdt_theory": vdot_theory, "q_d": q_d}


def max_increase(x: np.ndarray) -> float:
    """Largest step-to-step increase of a sampled signal (<= 0 for a non-increasing one)."""
    return float(np.max(np.diff(np.asarray(x))))


# ------------------------------------------------------------------------------------------------
# reference gait -> two-link angles


@dataclasses.dataclass(frozen=True)
class LegReference:
    """A subject's reference on the two-link coordinates: q_hip = hip flexion (trunk upright), q_knee = knee."""

    subject_id: str
    stride_time_s: float
    coeffs: np.ndarray  # [2, 2H+1] Fourier coefficients of (q_hip, q_knee), rad

    def at_phase(self, phase) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(q, dq, ddq) [N, 2] in rad, rad/s, rad/s^2 at ``phase`` [N]."""
        phase = np.atleast_1d(np.asarray(phase, dtype=np.float64))
        with jax.enable_x64(True):
            f = jax.vmap(lambda ph: fourier_eval(jnp.asarray(self.coeffs), ph))(jnp.asarray(phase))
            q, dq, ddq = (np.asarray(x) for x in f)
        t = self.stride_time_s
        return q, dq / t, ddq / t**2

    def at_time(self, t) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        return self.at_phase(np.mod(np.asarray(t, dtype=np.float64) / self.stride_time_s, 1.0))


def leg_reference(subject: SubjectReference, side: str = "r") -> LegReference:
    """Map a subject's reference (hip flexion relative to the trunk, knee flexion) to the two-link angles.

    With the trunk held upright (the hip fixed in space, as in the method's two-link model) the thigh's
    angle from the vertical is the hip flexion angle, so ``q_hip = hip_<side>`` and ``q_knee = knee_<side>``.
    """
    if side not in ("r", "l"):
        raise ValueError(f"side must be 'r' or 'l', got {side!r}")
    jc = np.asarray(subject.joint_coeffs, dtype=np.float64)
    idx = [JOINTS.index(f"hip_{side}"), JOINTS.index(f"knee_{side}")]
    return LegReference(subject.subject_id, float(subject.stride_time_s), jc[idx])


def simulate_tracking(
    p: tl.TwoLinkParams,
    ref: LegReference,
    kp,
    kd,
    mode: str = "pd_g",
    cycles: float = 10.0,
    dt: float = 0.001,
    control_dt: float | None = None,
    q0=None,
    dq0=None,
    friction: bool = True,
    controller_params: tl.TwoLinkParams | None = None,
) -> dict[str, np.ndarray]:
    """Track ``ref`` for ``cycles`` strides with ``mode`` in MODES; starts on the reference at phase 0
    unless ``q0``/``dq0`` are given. The plant is ``p``; the controller's G / inverse dynamics use
    ``controller_params`` (default ``p``; give other masses for a model-error study).
    Returns t, q, dq, q_d, dq_d, e = q_d - q, tau."""
    if mode not in MODES:
        raise ValueError(f"mode {mode!r}, expected one of {MODES}")
    kp, kd = _gains(kp, kd)
    t_end = cycles * ref.stride_time_s
    n = int(round(t_end / dt))
    t_all = np.arange(n + 1) * dt
    qd, dqd, ddqd = ref.at_time(t_all)
    with jax.enable_x64(True):
        pc = (p if controller_params is None else controller_params).astype(jnp.float64)
        grav = jax.jit(lambda x: tl.gravity(pc, x))
        ff = np.asarray(tl.inverse_dynamics(pc, qd, dqd, ddqd, include_friction=friction)) if mode == "pd_id" else None
        model, data = _make_model(p, dt, friction)

        def control(k, q, dq):
            tau = kp * (qd[k] - q) + kd * (dqd[k] - dq)
            if mode == "pd_g":
                tau = tau + np.asarray(grav(q))
            elif mode == "pd_id":
                tau = tau + ff[k]
            return tau

        q0 = qd[0] if q0 is None else np.asarray(q0, dtype=np.float64)
        dq0 = dqd[0] if dq0 is None else np.asarray(dq0, dtype=np.float64)
        t, qs, dqs, taus = _simulate(model, data, q0, dq0, t_end, control, control_dt)
    return {"t": t, "q": qs, "dq": dqs, "q_d": qd, "dq_d": dqd, "e": qd - qs, "tau": taus, "mode": mode}


def tracking_summary(sim: dict, stride_time_s: float, skip_cycles: float = 1.0) -> dict[str, list[float]]:
    """RMSE and max |e| per joint (rad) after ``skip_cycles`` strides, and peak |tau| (N*m)."""
    keep = sim["t"] >= skip_cycles * stride_time_s
    e = sim["e"][keep]
    return {
        "rmse_rad": np.sqrt(np.mean(e**2, axis=0)).tolist(),
        "max_abs_error_rad": np.max(np.abs(e), axis=0).tolist(),
        "peak_abs_torque_nm": np.max(np.abs(sim["tau"][keep]), axis=0).tolist(),
    }


def quasi_static_error_bound(p: tl.TwoLinkParams, ref: LegReference, kp, mode: str, n: int = 201, friction: bool = True) -> list[float]:
    """max over the cycle of |torque the controller does not supply| / Kp per joint (rad): an estimate
    (not a proof) of the steady tracking error of a stiff PD loop."""
    kp, _ = _gains(kp, np.zeros(2))
    q, dq, ddq = ref.at_phase(np.linspace(0, 1, n, endpoint=False))
    with jax.enable_x64(True):
        p64 = p.astype(jnp.float64)
        need = np.asarray(tl.inverse_dynamics(p64, q, dq, ddq, include_friction=friction))
        if mode == "pd_g":
            need = need - np.asarray(tl.gravity(p64, q))
        elif mode == "pd_id":
            need = need * 0.0
    return (np.max(np.abs(need), axis=0) / kp).tolist()


# ------------------------------------------------------------------------------------------------
# inverse dynamics of the reference gait


METHOD_TORQUE_RANGES_NM = {"hip": (0.0, 50.0), "knee": (-10.0, 60.0)}


def reference_inverse_dynamics(p: tl.TwoLinkParams, ref: LegReference, n: int = 101, friction: bool = True) -> dict[str, np.ndarray]:
    """Torques the reference needs over one cycle on the hip-fixed two-link leg, split into terms.

    Returns phase [n], q, dq, ddq [n, 2], and tau, inertial (M ddq), coriolis (C dq), gravity (G),
    friction (Fv dq) [n, 2] in N*m (tau = the sum).
    """
    phase = np.linspace(0.0, 1.0, n)
    q, dq, ddq = ref.at_phase(phase)
    with jax.enable_x64(True):
        p64 = p.astype(jnp.float64)
        inertial = np.asarray(jnp.einsum("nij,nj->ni", tl.mass_matrix(p64, q), ddq))
        coriolis = np.asarray(jnp.einsum("nij,nj->ni", tl.coriolis_matrix(p64, q, dq), dq))
        grav = np.asarray(tl.gravity(p64, q))
        fric = np.asarray(tl.friction(p64, dq)) if friction else np.zeros_like(q)
        tau = np.asarray(tl.inverse_dynamics(p64, q, dq, ddq, include_friction=friction))
    return {"phase": phase, "q": q, "dq": dq, "ddq": ddq, "tau": tau, "inertial": inertial, "coriolis": coriolis, "gravity": grav, "friction": fric}


def torque_table(idyn: dict[str, np.ndarray]) -> list[dict[str, float | str]]:
    """Per joint: min, max, peak |tau|, RMS (N*m), the cycle's share inside the method's range, and the
    peak of each term."""
    rows = []
    for j, name in enumerate(("hip", "knee")):
        tau = idyn["tau"][:, j]
        lo, hi = METHOD_TORQUE_RANGES_NM[name]
        rows.append({
            "joint": name,
            "min_nm": float(tau.min()),
            "max_nm": float(tau.max()),
            "peak_abs_nm": float(np.abs(tau).max()),
            "rms_nm": float(np.sqrt(np.mean(tau**2))),
            "method_range_nm": [lo, hi],
            "share_of_cycle_in_method_range": float(np.mean((tau >= lo) & (tau <= hi))),
            "peak_abs_inertial_nm": float(np.abs(idyn["inertial"][:, j]).max()),
            "peak_abs_coriolis_nm": float(np.abs(idyn["coriolis"][:, j]).max()),
            "peak_abs_gravity_nm": float(np.abs(idyn["gravity"][:, j]).max()),
            "peak_abs_friction_nm": float(np.abs(idyn["friction"][:, j]).max()),
        })
    return rows
