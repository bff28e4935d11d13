"""Gait events (foot strike / foot off per side) from three sources.

* ``labelled``: the file's events (C3D EVENT group: 'Foot Strike'/'Foot Off', context Right/Left).
* ``force_plate_events``: a contact is |Fz| above ``fz_threshold_n`` (default 20 N) on a plate; its strike and
  off are the 0 N crossings of the loading and unloading ramps, extrapolated sub-sample from Fz just
  inside the contact (``edge_time``: line and parabola, see there), unless the contact touches the
  start/end of the recording (then that event is not observed). The foot is the one whose heel-toe
  midpoint stays inside the plate's outline for most of the contact (or the lower foot, without plate
  corners). Only feet that land on a plate get force-plate events.
* ``kinematic_events``: the mean of several methods' estimates, each shifted by its systematic offset
  (fitted on the 5 default subjects only; ``gait_mjx.data.agreement --fit-shifts``): strike from Zeni et
  al. 2008 (heel most forward of the pelvis), the foot velocity algorithm of O'Connor et al. 2007 (minimum
  of the vertical velocity of the heel-toe midpoint) and Hreljac & Marshall 2000 (maximum of the heel's
  vertical acceleration); off from Zeni (toe most behind the pelvis) and Hreljac & Marshall (maximum of the
  toe's forward acceleration); markers low-passed at 15 Hz, extrema placed sub-frame.

Force plates of the shared data: their Fz is stored with a 50 N dead band (values below 50 N are exactly
0, ``dead_band_n``), so the first/last stored sample of a contact is 50 N above the true edge; the
extrapolation recovers the strike to < 2 frames of the labels, but a slow push-off can stay under 50 N for
several frames (up to ~8 for the slowest subjects), which no extrapolation sees (docs/data.md).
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
    # force-plate edge refinement (``edge_time``): the loading/unloading ramp of Fz extrapolated to 0 N
    # (sub-sample) by a line through its first/last ``fp_fit_linear_n`` N and a parabola through its
    # first/last ``fp_fit_n`` N; at most ``fp_max_extrapolation_s`` outside the contact
    fp_refine: bool = True
    fp_fit_n: float = 100.0
    fp_fit_linear_n: float = 20.0
    fp_max_extrapolation_s: float = 0.1
    cutoff_hz: float = 15.0  # low-pass of the markers used for kinematic events
    fva_prominence_mps: float = 0.15
    strike_heel_height_m: float = 0.05  # a strike candidate needs the heel within this of its lowest level
    edge_s: float = 0.1  # "near the trial ends" for foot-velocity strikes (see kinematic_events)
    cluster_s: float = 0.06  # estimates of different methods within this of each other are one event
    # systematic offsets (s) of each kinematic method, added to its raw time: fitted on the 5 default subjects'
    # labelled events only (train split; the 7 others are held out: docs/data.md, scripts/event_agreement.py)
    zeni_strike_shift_s: float = 0.0308
    fva_strike_shift_s: float = -0.0180
    hm_strike_shift_s: float = -0.0286
    zeni_off_shift_s: float = 0.0079
    hm_off_shift_s: float = -0.0077


SHIFT_FIELDS = {("strike", "zeni"): "zeni_strike_shift_s", ("strike", "fva"): "fva_strike_shift_s",
                ("strike", "hm"): "hm_strike_shift_s", ("off", "zeni"): "zeni_off_shift_s", ("off", "hm"): "hm_off_shift_s"}


def labelled_events(ms: MarkerSet) -> list[GaitEvent]:
    return sorted(ms.events, key=lambda e: e.time_s)


def edge_time(f: np.ndarray, i: int, kind: str, cfg: EventConfig, ar: float) -> float:
    """Sub-sample time (in samples) at which the loading (strike) or unloading (off) ramp of ``f`` (|Fz| minus
    its unloaded level) reaches 0 N, from the contact's first (strike) / last (off) sample ``i``.

    Two extrapolations outside the contact: a straight line through the first/last ``fp_fit_linear_n`` N
    of the ramp (its tangent at the edge), and a parabola through the first/last ``fp_fit_n`` N (its 0 N
    root, or its lowest point where it flattens out above 0 N). A convex ramp (the slow tail of push-off)
    lies above its tangent, so it reaches 0 N no nearer to the contact than the tangent does: then the
    farther of the two; a concave ramp: the parabola's root. Neither beyond ``fp_max_extrapolation_s``."""
    step = 1 if kind == "strike" else -1
    n_max = int(round(0.2 * ar))
    idx = np.arange(i, i + step * n_max, step)
    idx = idx[(idx >= 0) & (idx < f.size)]
    v = f[idx]
    lim = cfg.fp_max_extrapolation_s * ar

    def ramp(width):  # samples of the ramp from the edge, up to ``width`` N above the edge sample
        k = int(np.argmax(v > v[0] + width)) if np.any(v > v[0] + width) else v.size
        return idx[: max(k, 3)].astype(np.float64) - i, v[: max(k, 3)]

    ok = lambda t: t is not None and np.isfinite(t) and -lim <= step * t <= 0  # outside the contact, near
    x, y = ramp(cfg.fp_fit_linear_n)
    cl = np.polyfit(x, y, 1)
    t_lin = -cl[1] / cl[0] if step * cl[0] > 0 else None  # rising into the contact
    t_lin = t_lin if ok(t_lin) else None
    x, y = ramp(cfg.fp_fit_n)
    t_quad, convex = None, True
    if x.size >= 5:
        c = np.polyfit(x, y, 2)
        convex = c[0] >= 0
        r = np.roots(c)
        r = [float(z.real) for z in r if abs(z.imag) < 1e-12 and ok(float(z.real))]
        if r:
            t_quad = min(r, key=abs)
        elif convex and c[0] > 0 and ok(-c[1] / (2 * c[0])):
            t_quad = -c[1] / (2 * c[0])
    cands = [t for t in (t_lin, t_quad) if t is not None]
    if not cands:
        return float(i)
    if convex:
        return i + max(cands, key=abs)
    return i + (t_quad if t_quad is not None else t_lin)


def force_plate_events(ms: MarkerSet, kin: Kinematics, cfg: EventConfig = EventConfig()) -> list[GaitEvent]:
    """Module doc. With ``cfg.fp_refine`` the strike/off times are the 0 N crossings extrapolated from the
    loading/unloading ramp (``edge_time``), which undoes the shared files' 50 N dead band; without, the
    first/last sample above ``fz_threshold_n``."""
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
                t = edge_time(fz - base, a, "strike", cfg, ar) if cfg.fp_refine else float(a)
                out.append(GaitEvent("strike", side, max(t, 0.0) / ar, "force_plate"))
            if b < fz.size:
                t = edge_time(fz - base, b - 1, "off", cfg, ar) if cfg.fp_refine else float(b - 1)
                out.append(GaitEvent("off", side, min(t, fz.size - 1.0) / ar, "force_plate"))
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


def _subframe(sig: np.ndarray, p: int) -> float:
    y0, y1, y2 = sig[p - 1], sig[p], sig[p + 1]
    den = y0 - 2 * y1 + y2
    return p + (0.5 * (y0 - y2) / den if den != 0 else 0.0)


def _peaks(sig: np.ndarray, prominence: float | None = None, **kw) -> list[tuple[float, float]]:
    """(sub-frame position by a parabola through the 3 samples, prominence) of the interior maxima."""
    peaks, props = find_peaks(sig, prominence=prominence if prominence is not None else 0.0, **kw)
    return [(_subframe(sig, p), float(pr)) for p, pr in zip(peaks, props["prominences"]) if 0 < p < len(sig) - 1]


def _zeni_peaks(sig: np.ndarray, rate_hz: float) -> list[float]:
    """Zeni extrema: maxima of ``sig`` in the upper half of its range, at least 0.4 s apart (one per
    stride). A height criterion rather than a prominence one keeps maxima near the trial ends, whose
    far side is cut off."""
    lo, hi = np.nanmin(sig), np.nanmax(sig)
    return [p for p, _ in _peaks(sig, None, height=lo + 0.5 * (hi - lo), distance=max(1, int(0.4 * rate_hz)))]


def _nearest(cands: list[float], t: float, win: float) -> float | None:
    near = [c for c in cands if abs(c - t) <= win]
    return min(near, key=lambda c: abs(c - t)) if near else None


def kinematic_candidates(kin: Kinematics, cfg: EventConfig = EventConfig()) -> list[dict]:
    """Kinematic events with the estimate of each method (s, each already shifted by its offset):
    dicts {kind, side, time_s, methods: {name: time_s}}. See ``kinematic_events``."""
    r = kin.rate_hz
    pel = kin.fwd["pelvis"]
    last = (kin.n_frames - 1) / r
    out = []
    for s, k in (("right", "r"), ("left", "l")):
        heel_up, toe_up = kin.up[f"heel_{k}"], kin.up[f"toe_{k}"]
        low = lambda p: heel_up[int(round(p))] <= heel_up.min() + cfg.strike_heel_height_m
        # strike: Zeni (heel most forward of the pelvis), FVA (foot-centre vertical velocity minimum),
        # Hreljac-Marshall (heel vertical acceleration maximum)
        vz = np.gradient(0.5 * (heel_up + toe_up)) * r
        az = np.gradient(np.gradient(heel_up)) * r * r
        zeni = [p / r + cfg.zeni_strike_shift_s for p in _zeni_peaks(kin.fwd[f"heel_{k}"] - pel, r)]
        n = kin.n_frames
        edge = lambda p: min(p, n - 1 - p) <= cfg.edge_s * r
        # near the trial ends the side of a minimum that is cut off limits its prominence: there the speed
        # of descent itself must reach fva_prominence_mps
        fva = [(p / r + cfg.fva_strike_shift_s, max(pr, -vz[int(round(p))]) if edge(p) else pr)
               for p, pr in _peaks(-vz, 0.0) if low(p) and (pr >= 0.05 or edge(p))]
        hm = [p / r + cfg.hm_strike_shift_s for p, _ in _peaks(az) if low(p)]
        anchors = [{"zeni": t} for t in zeni]
        for t, pr in fva:
            a = min((a for a in anchors if "zeni" in a), key=lambda a: abs(a["zeni"] - t), default=None)
            if a is not None and abs(a["zeni"] - t) <= cfg.cluster_s and "fva" not in a:
                a["fva"] = t
            elif pr >= cfg.fva_prominence_mps and all(abs(next(iter(a.values())) - t) > 0.3 for a in anchors):
                anchors.append({"fva": t})  # a strike whose Zeni maximum lies beyond the trial end/start
        for a in anchors:
            t0 = float(np.mean(list(a.values())))
            h = _nearest(hm, t0, cfg.cluster_s)
            if h is not None:
                a["hm"] = h
            out.append({"kind": "strike", "side": s, "time_s": float(np.mean(list(a.values()))), "methods": a})
        # off: Zeni (toe most behind the pelvis), Hreljac-Marshall (toe forward acceleration maximum)
        ax = np.gradient(np.gradient(kin.fwd[f"toe_{k}"])) * r * r
        hmo = [p / r + cfg.hm_off_shift_s for p, _ in _peaks(ax)]
        for p in _zeni_peaks(-(kin.fwd[f"toe_{k}"] - pel), r):
            a = {"zeni": p / r + cfg.zeni_off_shift_s}
            h = _nearest(hmo, a["zeni"], cfg.cluster_s)
            if h is not None:
                a["hm"] = h
            out.append({"kind": "off", "side": s, "time_s": float(np.mean(list(a.values()))), "methods": a})
    return sorted([c for c in out if 0.0 <= c["time_s"] <= last], key=lambda c: c["time_s"])


def kinematic_events(kin: Kinematics, cfg: EventConfig = EventConfig()) -> list[GaitEvent]:
    """Kinematic strikes and offs: the mean of the available estimates of several methods, each shifted
    by its systematic offset (``EventConfig.*_shift_s``), on markers low-passed at ``cfg.cutoff_hz``;
    sub-frame (each extremum placed by a parabola through its 3 samples).

    Strike: Zeni et al. 2008 (heel most forward of the pelvis), the foot velocity algorithm of O'Connor et
    al. 2007 (minimum of the heel-toe midpoint's vertical velocity, heel within ``strike_heel_height_m`` of
    its lowest level) and Hreljac & Marshall 2000 (maximum of the heel's vertical acceleration, same gate)
    within ``cluster_s`` of each other. A strike needs a Zeni maximum, or a foot-velocity minimum of
    prominence >= ``fva_prominence_mps`` (strikes near the trial ends whose Zeni maximum is cut off; within
    ``edge_s`` of an end, where the cut-off side limits the prominence, a descent speed >= that value).
    Off: Zeni (toe most behind the pelvis) and Hreljac & Marshall (maximum of the toe's forward
    acceleration) within ``cluster_s``."""
    return [GaitEvent(c["kind"], c["side"], c["time_s"], "kinematic") for c in kinematic_candidates(kin, cfg)]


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
