"""Gait events (foot strike / foot off per side) from three sources.

* ``labelled``: the file's events (C3D EVENT group: 'Foot Strike'/'Foot Off', context Right/Left).
* ``force_plate_events``: vertical force |Fz| above ``threshold_n`` (default 20 N) on a plate; the
  contact's first sample is a strike, its last an off, unless the contact touches the start/end of the
  recording (then that event is not observed). The foot is the one whose heel-toe midpoint is closest
  to the plate centre at mid-contact (or the lower foot, without plate corners). Only feet that land on
  a plate get force-plate events.
* ``kinematic_events``: Zeni et al. (2008), Gait Posture 27:710: foot strike at the maxima of the
  heel's forward position relative to the pelvis, foot off at the minima of the toe's. The detected
  frames are then shifted by ``strike_shift_frames`` / ``off_shift_frames`` (defaults measured on the
  shared data against force-plate events: see docs/data.md), as Zeni's method is known to have a small
  systematic offset.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy.signal import find_peaks

from gait_mjx.data.kinematics import Kinematics
from gait_mjx.data.markers import GaitEvent, MarkerSet


@dataclasses.dataclass(frozen=True)
class EventConfig:
    source: str = "auto"  # auto | labelled | force_plate | kinematic
    fz_threshold_n: float = 20.0
    min_contact_s: float = 0.1
    strike_shift_frames: float = 0.0
    off_shift_frames: float = 0.0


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
            mid = int(round(0.5 * (a + b) / ar * kin.rate_hz))
            mid = min(max(mid, 0), kin.n_frames - 1)
            side = _foot_on_plate(ms, kin, plate, mid)
            if side is None:
                continue
            if a > 0:
                out.append(GaitEvent("strike", side, a / ar, "force_plate"))
            if b < fz.size:
                out.append(GaitEvent("off", side, (b - 1) / ar, "force_plate"))
    return sorted(out, key=lambda e: e.time_s)


def _foot_on_plate(ms: MarkerSet, kin: Kinematics, plate, frame: int) -> str | None:
    feet = {}
    for s, k in (("right", "r"), ("left", "l")):
        feet[s] = (kin.fwd[f"heel_{k}"][frame] + kin.fwd[f"toe_{k}"][frame]) / 2, (kin.up[f"heel_{k}"][frame] + kin.up[f"toe_{k}"][frame]) / 2
    if plate.corners_m is None:
        return min(feet, key=lambda s: feet[s][1])
    centre = plate.corners_m.mean(axis=0) @ kin.forward_axis
    half = 0.5 * np.ptp(plate.corners_m @ kin.forward_axis)
    d = {s: abs(feet[s][0] - centre) for s in feet}
    best = min(d, key=d.get)
    return best if d[best] <= half + 0.15 else None


def kinematic_events(kin: Kinematics, cfg: EventConfig = EventConfig()) -> list[GaitEvent]:
    r = kin.rate_hz
    pel = kin.fwd["pelvis"]
    out = []
    for s, k in (("right", "r"), ("left", "l")):
        heel = kin.fwd[f"heel_{k}"] - pel
        toe = kin.fwd[f"toe_{k}"] - pel
        dist = max(1, int(0.4 * r))
        for kind, sig, shift in (("strike", heel, cfg.strike_shift_frames), ("off", -toe, cfg.off_shift_frames)):
            peaks, _ = find_peaks(sig, distance=dist, prominence=0.1)
            for p in peaks:
                if 0 < p < len(sig) - 1:
                    y0, y1, y2 = sig[p - 1], sig[p], sig[p + 1]  # parabolic sub-frame peak
                    den = y0 - 2 * y1 + y2
                    frac = 0.5 * (y0 - y2) / den if den != 0 else 0.0
                    out.append(GaitEvent(kind, s, (p + frac + shift) / r, "kinematic"))
    return sorted(out, key=lambda e: e.time_s)


def detect_events(ms: MarkerSet, kin: Kinematics, cfg: EventConfig = EventConfig()) -> list[GaitEvent]:
    """Events by ``cfg.source``; 'auto' = labelled if the file has any, else force-plate events where a foot
    lands on a plate completed by kinematic events elsewhere."""
    src = cfg.source
    if src == "labelled":
        return labelled_events(ms)
    if src == "force_plate":
        return force_plate_events(ms, kin, cfg)
    if src == "kinematic":
        return kinematic_events(kin, cfg)
    if src != "auto":
        raise ValueError(f"event source {src!r}: expected auto, labelled, force_plate or kinematic")
    lab = labelled_events(ms)
    if lab:
        return lab
    fp = force_plate_events(ms, kin, cfg)
    kinev = kinematic_events(kin, cfg)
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
