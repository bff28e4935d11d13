"""A textbook-like synthetic reference gait, for tests and for running before real references exist.

Not data: a smooth caricature of healthy walking (Winter 2009 / Perry), right leg on phase p, left leg
on p + 0.5: hip 0.35 cos(2 pi p) rad (flexed 0.35 at foot strike, extended -0.35 at push-off), knee
0.05 + 0.25 bump(0.15) + 1.05 bump(0.72) rad (a stance flexion wave and the swing peak of ~1.1), ankle 0.1 cos(2 pi (p - 0.4)) rad, trunk
0.03 rad; hip height 0.95 leg length with a 2 cm double bump; ankle height at the ankle's standing height
in stance and up to +8 cm in swing (p in 0.6..1). Stride time 1.1 s, speed 1.2 m/s by default.
"""

from __future__ import annotations

import numpy as np

from gait_mjx.data.fourier import fit_fourier
from gait_mjx.data.reference import SubjectReference
from gait_mjx.envs.anthropometry import body_segments


def _bump(p: np.ndarray, centre: float, width: float) -> np.ndarray:
    d = np.mod(p - centre + 0.5, 1.0) - 0.5
    return np.exp(-0.5 * (d / width) ** 2)


def _leg(p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    hip = 0.35 * np.cos(2 * np.pi * p)
    knee = 0.05 + 0.25 * _bump(p, 0.15, 0.07) + 1.05 * _bump(p, 0.72, 0.11)
    ankle = 0.1 * np.cos(2 * np.pi * (p - 0.4))
    return hip, knee, ankle


def _ankle_z(p: np.ndarray, ah: float) -> np.ndarray:
    s = np.clip((p - 0.6) / 0.4, 0.0, 1.0)
    return ah + 0.08 * np.sin(np.pi * s) ** 2


def synthetic_reference(
    subject_id: str = "synthetic",
    height_m: float = 1.70,
    mass_kg: float = 68.0,
    speed_mps: float = 1.2,
    stride_time_s: float = 1.1,
    harmonics: int = 6,
) -> SubjectReference:
    """One synthetic SubjectReference (Fourier fit of the formulas above, ``harmonics`` harmonics)."""
    seg = body_segments(height_m, mass_kg)
    p = np.linspace(0.0, 1.0, 200, endpoint=False)
    pl = np.mod(p + 0.5, 1.0)
    hr, kr, ar = _leg(p)
    hl, kl, al = _leg(pl)
    trunk = np.full_like(p, 0.03)
    joints = np.stack([hr, kr, ar, hl, kl, al, trunk], axis=1)
    hip_z = 0.95 * seg.leg_length_m + 0.01 * np.cos(4 * np.pi * (p - 0.25))
    heights = np.stack([hip_z, _ankle_z(p, seg.ankle_height_m), _ankle_z(pl, seg.ankle_height_m)], axis=1)
    ref = SubjectReference(
        subject_id=subject_id,
        height_m=height_m,
        mass_kg=mass_kg,
        speed_mps=speed_mps,
        stride_time_s=stride_time_s,
        joint_coeffs=fit_fourier(p, joints, harmonics),
        height_coeffs=fit_fourier(p, heights, harmonics),
        sources=["gait_mjx.envs.synthetic"],
    )
    ref.validate("synthetic_reference")
    return ref


def synthetic_subjects(n: int = 5, harmonics: int = 6) -> list[SubjectReference]:
    """``n`` synthetic subjects of different heights and masses (1.60..1.85 m, 55..85 kg)."""
    hs = np.linspace(1.60, 1.85, n) if n > 1 else np.array([1.70])
    ms = np.linspace(55.0, 85.0, n) if n > 1 else np.array([68.0])
    return [
        synthetic_reference(f"syn{i}", float(h), float(m), speed_mps=1.1 + 0.05 * i, stride_time_s=1.05 + 0.03 * i, harmonics=harmonics)
        for i, (h, m) in enumerate(zip(hs, ms))
    ]
