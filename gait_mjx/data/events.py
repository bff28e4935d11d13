"""Gait events (foot strike / foot off per side) from three sources.

* ``labelled``: the file's events (C3D EVENT group: 'Foot Strike'/'Foot Off', context Right/Left).
* ``force_plate_events``: vertical force |Fz| above ``threshold_n`` (default 20 N) on a plate; the
  contact's first sample is a strike, its last an off, unless the contact touches the start/end of the
  recording (then that event is not observed). The foot is the one whose heel-toe midpoint stays inside the
  plate's outline for most of the contact (or the lower foot, without plate corners). Only feet that land on
  a plate get force-plate events.
* ``kinematic_events``: foot strike from the foot velocity algorithm (O'Connor et al. 2007, Gait
  Posture 25:469: minimum of the vertical velocity of the heel-toe midpoint, i.e. the end of the foot's
  descent) searched near each Zeni strike (Zeni et al. 2008, Gait Posture 27:710: heel most forward of
  the pelvis), foot off from Zeni (toe most behind the pelvis), on markers low-passed at 15 Hz. The
  detected times are shifted by their systematic offsets (defaults measured on the shared data against
  the labelled events: see docs/data.md). Zeni's heel-based strike alone gave sd 1.2 frames and a worst
  case of 3.7 frames after removing its bias; with the foot-velocity refinement sd 1.1, worst 3.2.

Force plates of the shared data: their Fz is stored with a 50 N dead band (values below 50 N are exactly
0), so a force-plate strike is at most ~1 frame late and a force-plate foot off 1-9 frames early (the
unloading at push-off is slow); ``force_plate_events`` reports the dead band it found.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.signal import find_peaks

from gait_mjx.data.filtering import FilterConfig
from gait_mjx.data.kinematics import Kinematics
from gait_mjx.data.markers import GaitEvent, MarkerSet


@dataclasses.dataclass(frozen=True)
class EventConfig:
    source: str = "auto"  # auto | labelled | force_plate | kinematic | detected
    fz_threshold_n: float = 20.0
    min_contact_s: float = 0.1
    cutoff_hz: float = 15.0  # low-pass of the markers used for kinematic events
    fva_prominence_mps: float = 0.15
    strike_heel_height_m: float = 0.05  # a strike candidate needs the heel within this of its lowest level
    # systematic offsets of the two kinematic methods, measured on the 24 shared trials against their
    # labelled events (kinematic - labelled before the shift: strike +1.7 +- 1.0 frames, off -1.1 +- 1.1
    # frames at 100 Hz); the shift removes them
    strike_shift_s: float = -0.017
    zeni_strike_shift_s: float = 0.035
    off_shift_s: float = 0.011
    refine_window_s: float = 0.04


def labelled_events(ms: MarkerSet) -> list[GaitEvent]:
    return sorted(ms.events, key=lambda e: e.time_s)


def force_plate_events(ms: MarkerSet, kin: Kinematics, cfg: EventConfig = EventConfig()) -> list[GaitEvent]:
    if not ms.force_plates or ms.analog_rate_hz is None:
        return []
    ar = ms.analog_rate_hz
    out = []
    for plate in ms.force_plates:
        fz = np.abs(np.asarray(plate.fz, dtype=np.float64))
        base = np.median(np.sort(fz)[: max(1, fz.size // 10)])  # unloaded level
        on = (fz - base) > cfg.fz_threshold_n
        if not on.any():
            continue
        edges = np.flatnonzero(np.diff(on.astype(np.int8)))
        starts = list(edges[on[edges + 1]] + 1)
        stops = list(edges[~on[edges + 1]] + 1)
        if on[0]:
            starts.insert(0, 0)
        if on[-1]:
            stops.append(fz.size)
        for a, b in zip(starts, stops):
            if (b - a) / ar < cfg.min_contact_s:
                continue
            f0 = min(max(int(np.ceil(a / ar * kin.rate_hz)), 0), kin.n_frames - 1)
            f1 = min(max(int(np.floor((b - 1) / ar * kin.rate_hz)), f0 + 1), kin.n_frames)
            side = _foot_on_plate(ms, kin, plate, f0, f1)
            if side is None:
                continue
            if a > 0:
                out.append(GaitEvent("strike", side, a / ar, "force_plate"))
            if b < fz.size:
                out.append(GaitEvent("off", side, (b - 1) / ar, "force_plate"))
    return sorted(out, key=lambda e: e.time_s)


def _foot_on_plate(ms: MarkerSet, kin: Kinematics, plate, f0: int, f1: int, margin_m: float = 0.05) -> str | None:
    """The foot standing on ``plate`` during frames f0..f1: with plate corners, the foot whose heel-toe
    midpoint is inside the plate outline (+margin) for most of the contact (the stance foot stays on it,
    the swing foot only passes over it); without corners, the lower foot on average."""
    score = {}
    for s, k in (("right", "r"), ("left", "l")):
        if plate.corners_m is None:
            score[s] = -float(np.mean(kin.up[f"heel_{k}"][f0:f1] + kin.up[f"toe_{k}"][f0:f1]))
            continue
        mid = kin.mid_foot[k][f0:f1]
        inside = _inside(mid, plate.corners_m, kin.up_axis, margin_m)
        score[s] = float(np.mean(inside))
    best = max(score, key=score.get)
    if plate.corners_m is not None and score[best] < 0.5:
        return None
    return best


def _inside(p: np.ndarray, corners: np.ndarray, up: np.ndarray, margin: float) -> np.ndarray:
    """Whether horizontal projections of points p [N, 3] fall in the corner box (+margin)."""
    axes = [i for i in range(3) if up[i] == 0]
    lo = corners[:, axes].min(axis=0) - margin
    hi = corners[:, axes].max(axis=0) + margin
    q = p[:, axes]
    return np.all((q >= lo) & (q <= hi), axis=1)


def _peaks(sig: np.ndarray, prominence: float) -> list[tuple[float, float]]:
    """(sub-frame position, prominence) of the interior maxima of ``sig``."""
    peaks, props = find_peaks(sig, prominence=prominence)
    out = []
    for p, pr in zip(peaks, props["prominences"]):
        if 0 < p < len(sig) - 1:
            y0, y1, y2 = sig[p - 1], sig[p], sig[p + 1]
            den = y0 - 2 * y1 + y2
            out.append((p + (0.5 * (y0 - y2) / den if den != 0 else 0.0), float(pr)))
    return out


def kinematic_events(kin: Kinematics, cfg: EventConfig = EventConfig()) -> list[GaitEvent]:
    """Kinematic strikes and offs (module doc). Strike: every Zeni strike (heel forward of the pelvis,
    shifted by ``zeni_strike_shift_s``) is refined to the foot-velocity minimum (shifted by
    ``strike_shift_s``) found within ``refine_window_s`` of it; a foot-velocity minimum with the heel near
    the floor and no Zeni strike near it (the first and last frames, where Zeni's maximum is cut off)
    counts when its prominence is >= ``fva_prominence_mps``. Off: Zeni's toe minimum + ``off_shift_s``."""
    r = kin.rate_hz
    pel = kin.fwd["pelvis"]
    last = (kin.n_frames - 1) / r
    out = []
    for s, k in (("right", "r"), ("left", "l")):
        vz = np.gradient(0.5 * (kin.up[f"heel_{k}"] + kin.up[f"toe_{k}"])) * r  # foot centre, m/s
        heel_up = kin.up[f"heel_{k}"]
        fva = [(p / r + cfg.strike_shift_s, pr) for p, pr in _peaks(-vz, 0.05)
               if heel_up[int(round(p))] <= heel_up.min() + cfg.strike_heel_height_m]
        zeni = [p / r + cfg.zeni_strike_shift_s for p, _ in _peaks(kin.fwd[f"heel_{k}"] - pel, 0.1)]
        strikes = []
        for tz in zeni:
            near = [t for t, _ in fva if abs(t - tz) <= cfg.refine_window_s]
            strikes.append(min(near, key=lambda t: abs(t - tz)) if near else tz)
        for t, pr in fva:
            if pr >= cfg.fva_prominence_mps and all(abs(t - u) > 0.3 for u in strikes):
                strikes.append(t)
        out += [GaitEvent("strike", s, t, "kinematic") for t in strikes if 0.0 <= t <= last]
        for p, _ in _peaks(-(kin.fwd[f"toe_{k}"] - pel), 0.1):
            t = p / r + cfg.off_shift_s
            if 0.0 <= t <= last:
                out.append(GaitEvent("off", s, t, "kinematic"))
    return sorted(out, key=lambda e: e.time_s)


def event_kinematics(ms: MarkerSet, mm, cfg: EventConfig = EventConfig(), base: FilterConfig = FilterConfig()) -> Kinematics:
    """Kinematics for event detection: the same gap filling, low-pass at ``cfg.cutoff_hz``."""
    from gait_mjx.data.kinematics import sagittal_kinematics

    return sagittal_kinematics(ms, mm, dataclasses.replace(base, cutoff_hz=min(cfg.cutoff_hz, 0.45 * ms.rate_hz)))


def detect_events(ms: MarkerSet, kin: Kinematics, cfg: EventConfig = EventConfig(), kin_events: Kinematics | None = None) -> list[GaitEvent]:
    """Events by ``cfg.source``; 'detected' = force-plate events where a foot lands on a plate completed by
    kinematic events elsewhere; 'auto' = labelled if the file has any, else 'detected'. ``kin_events``: kinematics for the
    kinematic detector (``event_kinematics``); ``kin`` is used when not given."""
    ke_kin = kin_events if kin_events is not None else kin
    src = cfg.source
    if src == "labelled":
        return labelled_events(ms)
    if src == "force_plate":
        return force_plate_events(ms, kin, cfg)
    if src == "kinematic":
        return kinematic_events(ke_kin, cfg)
    if src not in ("auto", "detected"):
        raise ValueError(f"event source {src!r}: expected auto, labelled, force_plate, kinematic or detected")
    lab = labelled_events(ms)
    if lab and src == "auto":
        return lab
    fp = force_plate_events(ms, kin, cfg)
    kinev = kinematic_events(ke_kin, cfg)
    merged = list(fp)
    for e in kinev:
        if not any(f.kind == e.kind and f.side == e.side and abs(f.time_s - e.time_s) < 0.1 for f in fp):
            merged.append(e)
    return sorted(merged, key=lambda e: e.time_s)


def match_events(a: list[GaitEvent], b: list[GaitEvent], rate_hz: float, window_s: float = 0.15) -> list[tuple[GaitEvent, GaitEvent, float]]:
    """Pairs (ea, eb, eb - ea in frames) of same kind/side events within ``window_s``."""
    pairs = []
    for ea in a:
        cands = [eb for eb in b if eb.kind == ea.kind and eb.side == ea.side and abs(eb.time_s - ea.time_s) <= window_s]
        if cands:
            eb = min(cands, key=lambda e: abs(e.time_s - ea.time_s))
            pairs.append((ea, eb, (eb.time_s - ea.time_s) * rate_hz))
    return pairs


def dead_band_n(fz: np.ndarray) -> float:
    """Smallest non-zero |Fz| (N): > 0 when the recording zeroed forces below a level."""
    a = np.abs(np.asarray(fz, dtype=np.float64))
    nz = a[a > 0]
    return float(nz.min()) if nz.size and np.mean(a == 0) > 0.05 else 0.0


def agreement(a: list[GaitEvent], b: list[GaitEvent], rate_hz: float, window_s: float = 0.15) -> dict:
    """Per event kind: n matched, mean/sd/max |b - a| in frames, fraction within 2 frames."""
    out = {}
    for kind in EVENT_KINDS_ALL:
        d = np.array([x for ea, _, x in match_events(a, b, rate_hz, window_s) if ea.kind == kind])
        if d.size:
            out[kind] = {"n": int(d.size), "mean_frames": float(d.mean()), "sd_frames": float(d.std()),
                         "max_abs_frames": float(np.abs(d).max()), "within_2_frames": float(np.mean(np.abs(d) <= 2.0))}
    return out


EVENT_KINDS_ALL = ("strike", "off")
