"""Segment parameters of a planar human model from body height and mass.

Source: D. A. Winter, *Biomechanics and Motor Control of Human Movement*, 4th ed. (Wiley, 2009),
Table 4.1 (segment mass fractions, centre-of-mass locations and radii of gyration, after Dempster)
and Fig. 4.1 (segment lengths as fractions of body height H).

Conventions
-----------
* lengths in m, masses in kg, inertias in kg*m^2 (about the segment's centre of mass, sagittal axis).
* ``com_from_proximal`` is the distance of the centre of mass from the proximal joint, in m
  (thigh: from the hip; shank: from the knee; trunk (HAT): from the hip, upward).
* The foot is measured from the ankle: ``ankle_height`` is the height of the ankle joint above the
  sole, ``heel_back`` / ``toe_front`` the horizontal distances of heel and toe from the ankle.

Winter's HAT (head-arms-trunk) segment runs from the greater trochanter to the glenohumeral joint;
its centre of mass lies 0.626 of that length above the hip. Both legs and HAT add up to
0.678 + 2 * (0.100 + 0.0465 + 0.0145) = 1.0 of body mass.
"""

from __future__ import annotations

import dataclasses

# Human range accepted for a subject (adults and adolescents); outside it the tables do not apply.
HEIGHT_RANGE_M = (1.0, 2.3)
MASS_RANGE_KG = (25.0, 250.0)

# Fractions of body height H (Winter 2009, Fig. 4.1).
_SHOULDER_H = 0.818
_HIP_H = 0.530
_KNEE_H = 0.285
_ANKLE_H = 0.039
_FOOT_LENGTH_H = 0.152
_HEEL_FRACTION_OF_FOOT = 0.20  # heel lies ~20 % of foot length behind the ankle

# (mass fraction of body mass, CoM from proximal / segment length, radius of gyration about CoM / length)
_TABLE = {
    "hat": (0.678, 0.626, 0.496),
    "thigh": (0.100, 0.433, 0.323),
    "shank": (0.0465, 0.433, 0.302),
    "foot": (0.0145, 0.500, 0.475),
}


class AnthropometryError(ValueError):
    """Raised for a height or mass outside the human range the tables hold for."""


@dataclasses.dataclass(frozen=True)
class Segment:
    """One rigid segment: length (m), mass (kg), CoM from the proximal joint (m), inertia (kg*m^2)."""

    length_m: float
    mass_kg: float
    com_from_proximal_m: float
    inertia_kgm2: float


@dataclasses.dataclass(frozen=True)
class BodySegments:
    """Planar body of one subject: HAT (trunk), and per leg a thigh, a shank and a foot."""

    height_m: float
    mass_kg: float
    hat: Segment
    thigh: Segment
    shank: Segment
    foot: Segment
    ankle_height_m: float
    heel_back_m: float
    toe_front_m: float

    @property
    def leg_length_m(self) -> float:
        """Hip joint to sole, standing straight (m)."""
        return self.thigh.length_m + self.shank.length_m + self.ankle_height_m

    @property
    def total_mass_kg(self) -> float:
        return self.hat.mass_kg + 2 * (self.thigh.mass_kg + self.shank.mass_kg + self.foot.mass_kg)


def _segment(name: str, length_m: float, body_mass_kg: float) -> Segment:
    mass_frac, com_frac, rg_frac = _TABLE[name]
    mass = mass_frac * body_mass_kg
    return Segment(
        length_m=length_m,
        mass_kg=mass,
        com_from_proximal_m=com_frac * length_m,
        inertia_kgm2=mass * (rg_frac * length_m) ** 2,
    )


def check_subject(height_m: float, mass_kg: float, where: str = "subject") -> None:
    """Refuse a height or mass outside the human range, naming ``where`` (a file or subject id)."""
    lo, hi = HEIGHT_RANGE_M
    if not (lo <= float(height_m) <= hi):
        raise AnthropometryError(
            f"{where}: height {height_m!r} m is outside the human range {lo}..{hi} m "
            "(is it in cm or mm? heights are given in metres)"
        )
    lo, hi = MASS_RANGE_KG
    if not (lo <= float(mass_kg) <= hi):
        raise AnthropometryError(f"{where}: mass {mass_kg!r} kg is outside the human range {lo}..{hi} kg")


def body_segments(height_m: float, mass_kg: float, where: str = "subject") -> BodySegments:
    """Winter's (2009) planar segment parameters for a subject of ``height_m`` (m) and ``mass_kg`` (kg)."""
    check_subject(height_m, mass_kg, where)
    h = float(height_m)
    m = float(mass_kg)
    foot_length = _FOOT_LENGTH_H * h
    return BodySegments(
        height_m=h,
        mass_kg=m,
        hat=_segment("hat", (_SHOULDER_H - _HIP_H) * h, m),
        thigh=_segment("thigh", (_HIP_H - _KNEE_H) * h, m),
        shank=_segment("shank", (_KNEE_H - _ANKLE_H) * h, m),
        foot=_segment("foot", foot_length, m),
        ankle_height_m=_ANKLE_H * h,
        heel_back_m=_HEEL_FRACTION_OF_FOOT * foot_length,
        toe_front_m=(1.0 - _HEEL_FRACTION_OF_FOOT) * foot_length,
    )
