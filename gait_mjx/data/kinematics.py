"""Sagittal-plane kinematics from markers: walking direction, Eq. 1-3 angles, joint flexion, heights.

Frame: the vertical axis is the lab axis along which the hips sit furthest above the ankles (so Z-up
C3D and Y-up TRC both work); the walking direction is the horizontal displacement of the pelvis over
the trial (its sign differs between trials of the shared data), or, for a trial without displacement
(treadmill), the mean heel-to-toe direction. ``fwd`` and ``up`` below are coordinates along them.

Segment angles from vertical, positive when the distal end is forward (atan2):
    thigh = atan2(fwd(knee - hip), up(hip - knee)),  shank = atan2(fwd(ankle - knee), up(knee - ankle))
    trunk = atan2(fwd(top - hip_mid), up(top - hip_mid))   (forward lean positive; top = C7 by default)
    foot  = atan2(up(toe - heel), fwd(toe - heel))          (toe up positive)
Joint angles (rad, flexion positive, as in docs/TEAM_CONTRACTS.md):
    hip   = thigh + trunk - off   thigh against the trunk: 0 when thigh and trunk are aligned
    knee  = thigh - shank         0 straight (trochanter, epicondyle and malleolus in line), positive flexed
    ankle = foot - shank - off    dorsiflexion positive; 0 with the foot line at right angles to the shank
    trunk = trunk - off           forward lean positive
``off`` (hip, ankle, trunk; per side) is the same angle in a static standing trial when one is given
(``static_offsets``), so 0 is the subject's own upright standing posture: the trunk line (hip markers to
C7) leans back by the thoracic curve (-2..-11 deg in standing) and the heel and toe markers do not sit
at the same height (foot line +6..+17 deg), so their raw zeros are meaningless. The knee is not
zeroed: its three markers lie close to the femur and tibia axes, and a static trial does not say that
the knee is straight (raw standing knee -5..+11 deg; zeroing would put peak swing flexion of one
subject at 47 deg, below the normal 55-65 deg). Without a static trial ``off`` = 0.
The article's Eqs. 1-3 (leg and trunk angles of a three-link model), with hip = hip midpoint:
    q1 = atan2(fwd(ank_r) - fwd(hip), up(hip) - up(ank_r))
    q2 = atan2(fwd(hip) - fwd(ank_l), up(hip) - up(ank_l))   (the article's opposite sign for the left leg)
    q3 = atan2(fwd(top) - fwd(hip), up(top) - up(hip))
Heights (m above the lab origin, taken as the floor): hip_z = mean of both hip markers, ankle_*_z.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gait_mjx.data.filtering import FilterConfig, preprocess
from gait_mjx.data.marker_map import ROLES, MarkerMap
from gait_mjx.data.markers import DataError, MarkerSet

ANGLE_NAMES = ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l", "trunk")
EQ_NAMES = ("eq1_q1", "eq2_q2", "eq3_q3")
HEIGHT_NAMES = ("hip_z", "ankle_r_z", "ankle_l_z")
STATIC_ZEROED = ("hip_r", "ankle_r", "hip_l", "ankle_l", "trunk")


@dataclasses.dataclass
class Kinematics:
    source: str
    rate_hz: float
    angles: dict[str, np.ndarray]  # rad, ANGLE_NAMES + EQ_NAMES, [T]
    heights: dict[str, np.ndarray]  # m, HEIGHT_NAMES, [T]
    fwd: dict[str, np.ndarray]  # role -> forward coordinate [T] (m)
    up: dict[str, np.ndarray]  # role -> vertical coordinate [T] (m)
    forward_axis: np.ndarray  # unit vector in the lab frame
    up_axis: np.ndarray
    mid_foot: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)  # "r"/"l" -> [T, 3] heel-toe midpoint, lab frame

    @property
    def n_frames(self) -> int:
        return int(next(iter(self.angles.values())).shape[0])

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.rate_hz


def vertical_axis(ms: MarkerSet, mm: MarkerMap) -> np.ndarray:
    d = np.nanmean(mm.point(ms, "hip_r") + mm.point(ms, "hip_l") - mm.point(ms, "ankle_r") - mm.point(ms, "ankle_l"), axis=0)
    k = int(np.argmax(np.abs(d)))
    up = np.zeros(3)
    up[k] = np.sign(d[k])
    return up


def forward_axis(ms: MarkerSet, mm: MarkerMap, up: np.ndarray) -> np.ndarray:
    pel = mm.point(ms, "pelvis")
    disp = pel[-1] - pel[0]
    disp = disp - up * (disp @ up)
    if np.linalg.norm(disp) < 0.2:  # treadmill / standing: use the feet's heel-to-toe direction
        v = np.nanmean(mm.point(ms, "toe_r") - mm.point(ms, "heel_r") + mm.point(ms, "toe_l") - mm.point(ms, "heel_l"), axis=0)
        disp = v - up * (v @ up)
    n = np.linalg.norm(disp)
    if not np.isfinite(n) or n < 1e-6:
        raise DataError(f"{ms.source}: cannot find the walking direction (no pelvis displacement, feet not resolved)")
    return disp / n


def sagittal_kinematics(ms: MarkerSet, mm: MarkerMap, filt: FilterConfig | None = FilterConfig(),
                        offsets: dict[str, float] | None = None) -> Kinematics:
    """Gap-fill and filter the mapped markers, then compute angles and heights (see module doc)."""
    mm.check(ms)
    if filt is not None:
        ms = preprocess(ms, filt, mm.required_markers())
    up = vertical_axis(ms, mm)
    fwd_ax = forward_axis(ms, mm, up)
    P = {r: mm.point(ms, r) for r in ROLES}
    F = {r: P[r] @ fwd_ax for r in ROLES}
    U = {r: P[r] @ up for r in ROLES}
    F["hip_mid"] = 0.5 * (F["hip_r"] + F["hip_l"])
    U["hip_mid"] = 0.5 * (U["hip_r"] + U["hip_l"])
    trunk = np.arctan2(F["trunk_top"] - F["hip_mid"], U["trunk_top"] - U["hip_mid"])
    a: dict[str, np.ndarray] = {}
    off = offsets or {}
    for s in ("r", "l"):
        thigh = np.arctan2(F[f"knee_{s}"] - F[f"hip_{s}"], U[f"hip_{s}"] - U[f"knee_{s}"])
        shank = np.arctan2(F[f"ankle_{s}"] - F[f"knee_{s}"], U[f"knee_{s}"] - U[f"ankle_{s}"])
        foot = np.arctan2(U[f"toe_{s}"] - U[f"heel_{s}"], F[f"toe_{s}"] - F[f"heel_{s}"])
        a[f"hip_{s}"] = thigh + trunk - off.get(f"hip_{s}", 0.0)
        a[f"knee_{s}"] = thigh - shank
        a[f"ankle_{s}"] = foot - shank - off.get(f"ankle_{s}", 0.0)
    a["trunk"] = trunk - off.get("trunk", 0.0)
    a["eq1_q1"] = np.arctan2(F["ankle_r"] - F["hip_mid"], U["hip_mid"] - U["ankle_r"])
    a["eq2_q2"] = np.arctan2(F["hip_mid"] - F["ankle_l"], U["hip_mid"] - U["ankle_l"])
    a["eq3_q3"] = trunk
    h = {"hip_z": U["hip_mid"], "ankle_r_z": U["ankle_r"], "ankle_l_z": U["ankle_l"]}
    mid = {s: 0.5 * (P[f"heel_{s}"] + P[f"toe_{s}"]) for s in ("r", "l")}
    return Kinematics(ms.source, ms.rate_hz, a, h, F, U, fwd_ax, up, mid)


def static_offsets(ms: MarkerSet, mm: MarkerMap) -> dict[str, float]:
    """Raw joint angles (rad) of a static standing trial (mean over its frames): the zero of each angle."""
    k = sagittal_kinematics(ms, mm, filt=None if ms.n_frames < 10 else FilterConfig())
    return {n: float(np.nanmean(k.angles[n])) for n in STATIC_ZEROED}
