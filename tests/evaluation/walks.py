"""A synthetic walk for the evaluation's tests: a walker's recorded signals with known errors, no simulation."""

import numpy as np

from gait_mjx.data.fourier import design_matrix
from gait_mjx.evaluation import evaluate as E

DT = 0.01


def synthetic_walk(subject, err_amp, lag_s=0.0, T=1500, fall_at=None, torque_amp=30.0):
    """A walker that follows ``subject``'s reference with a lag and an offset: known, nonzero errors."""
    t = (np.arange(T) + 1) * DT
    ph_ref = (t / subject.stride_time_s) % 1.0
    ph = ((t - lag_s) / subject.stride_time_s) % 1.0
    q_ref = design_matrix(ph_ref, subject.harmonics) @ subject.joint_coeffs.T
    q = design_matrix(ph, subject.harmonics) @ subject.joint_coeffs.T + err_amp
    contact = np.stack([(ph > 0.02) & (ph < 0.62), ((ph + 0.5) % 1 > 0.02) & ((ph + 0.5) % 1 < 0.62)], 1)
    h = E.reference_heights(subject, ph)
    done = np.zeros(T, bool)
    if fall_at is not None:
        done[fall_at:] = True
    tau = torque_amp * np.sin(2 * np.pi * ph)[:, None] * np.array([1.0, 1.5, -1.0, -1.5]) + 20
    return {
        "q": q, "dq": np.gradient(q, DT, axis=0), "q_ref": q_ref, "dq_ref": np.gradient(q_ref, DT, axis=0),
        "torque_nm": tau, "foot_contact": contact.astype(np.float32), "hip_height_m": h[:, 0],
        "ankle_heights_m": h[:, 1:], "forward_velocity_mps": np.full(T, subject.speed_mps), "phase": ph_ref,
        "done": done,
    }
