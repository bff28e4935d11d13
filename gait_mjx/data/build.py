"""From trials to references: per-trial processing, per-subject mean cycles, Fourier fit, Table 1.

Reference choice (documented in docs/data.md): the reference of a subject is its gait in the
*preferred-speed* trials (file names with ``_C4_`` in the shared data; every dynamic trial when no name
carries a condition code). Fast trials (``_C5_``) are summarised under ``characteristics['fast']`` but
not averaged into the reference, because speed changes the joint curves (knee and hip ranges grow).

Each cycle is made periodic before averaging (``cycles.periodise``: the end-minus-start mismatch of a
single stride is spread linearly over it), so that the mean cycles and the Fourier series close.

Left/right: each leg is cut on its own strikes (right: R strike to R strike, left: L strike to L strike).
The reference is symmetric: the ipsilateral curve of each joint (hip, knee, ankle, ankle height) is the
mean of the right leg's right cycles and the left leg's left cycles; right joints follow it on the
right-leg phase (phase 0 = right foot strike), left joints follow it shifted by ``delta`` = the mean
phase at which the contralateral foot strikes (~0.5, measured). Trunk and hip height pool the right
cycles with the left cycles shifted by ``delta``. The +-1 sd bands are over the pooled cycles, so they
hold stride-to-stride and left/right variation.
"""

from __future__ import annotations

import csv
import dataclasses
import math
import pathlib
import re
from typing import Iterable, Sequence

import numpy as np

from gait_mjx.data.cycles import N_POINTS, Cycle, cut_cycles, periodise, require_cycles, shift_periodic
from gait_mjx.data.events import EventConfig, detect_events, event_kinematics
from gait_mjx.data.filtering import FilterConfig
from gait_mjx.data.fourier import design_matrix, fit_fourier
from gait_mjx.data.io import SUPPORTED, read_trial
from gait_mjx.data.kinematics import Kinematics, sagittal_kinematics, static_offsets
from gait_mjx.data.marker_map import MarkerMap, load_marker_map
from gait_mjx.data.markers import DataError, GaitEvent, MarkerSet
from gait_mjx.data.reference import HEIGHTS, JOINTS, SubjectReference

DEFAULT_HARMONICS = 6
MAX_HARMONICS = 15
RMS_LIMIT_DEG = 1.0
PHASE = np.linspace(0.0, 1.0, N_POINTS)
DEFAULT_SUBJECTS = ("2014001", "2014004", "2014007", "2014015", "2014019")
LEG_QUANTITIES = {"hip": "hip_{}", "knee": "knee_{}", "ankle": "ankle_{}", "ankle_z": "ankle_{}_z"}


@dataclasses.dataclass(frozen=True)
class BuildConfig:
    harmonics: int = DEFAULT_HARMONICS
    auto_harmonics: bool = True  # raise H (same for all subjects) until every fit is within RMS_LIMIT_DEG
    preferred_tag: str = "C4"
    fast_tag: str = "C5"
    static_tag: str = "ST"
    filt: FilterConfig = FilterConfig()
    events: EventConfig = EventConfig()
    use_static: bool = True


@dataclasses.dataclass
class TrialResult:
    path: str
    ms: MarkerSet
    kin: Kinematics
    events: list[GaitEvent]
    cycles: list[Cycle]
    condition: str  # "preferred" | "fast" | "all"


# ------------------------------------------------------------------------------------- trial discovery
def is_static(path: pathlib.Path, tag: str = "ST") -> bool:
    stem = path.stem.lower()
    return bool(re.search(rf"(^|[_\-]){tag.lower()}($|[_\-])", stem)) or "static" in stem


def trial_files(folder: pathlib.Path) -> list[pathlib.Path]:
    return sorted(p for p in folder.iterdir() if p.is_file() and p.suffix.lower() in SUPPORTED)


def condition_of(path: pathlib.Path, cfg: BuildConfig) -> str:
    stem = path.stem
    if re.search(rf"_{cfg.preferred_tag}(_|$)", stem):
        return "preferred"
    if re.search(rf"_{cfg.fast_tag}(_|$)", stem):
        return "fast"
    return "all"


def subject_folders(source: pathlib.Path, subjects: Sequence[str] | None = None) -> dict[str, pathlib.Path]:
    source = pathlib.Path(source)
    if not source.is_dir():
        raise DataError(f"{source}: no such data folder (expected one folder per subject holding trial files)")
    found = {p.name: p for p in sorted(source.iterdir()) if p.is_dir()}
    if not found and trial_files(source):  # a folder of one subject's trials
        found = {source.name: source}
    if subjects:
        missing = [s for s in subjects if s not in found]
        if missing:
            raise DataError(f"{source}: subject folder(s) {missing} not found; folders: {sorted(found)}")
        found = {s: found[s] for s in subjects}
    if not found:
        raise DataError(f"{source}: no subject folders (expected <source>/<subjectID>/<trial>.c3d|.trc|.csv)")
    return found


def read_anthropometrics(source: pathlib.Path) -> dict[str, dict]:
    """anthropometrics.csv (subjectID, height [m], mass [kg], ...) of the source folder, if any."""
    f = pathlib.Path(source) / "anthropometrics.csv"
    if not f.is_file():
        return {}
    out = {}
    with open(f) as fh:
        rows = list(csv.DictReader(fh))
    for i, r in enumerate(rows, start=2):
        try:
            sid = r["subjectID"].strip()
            d = {"height_m": float(r["height"]), "mass_kg": float(r["mass"])}
        except (KeyError, ValueError, AttributeError) as e:
            raise DataError(f"{f}: line {i}: need columns subjectID, height [m], mass [kg]: {e}") from None
        for k, key in (("age", "age"), ("gender", "gender"), ("bmi", "bmi")):
            if key in r and r[key] not in (None, ""):
                d[k] = r[key] if k == "gender" else float(r[key])
        legs = [float(r[k]) for k in ("rightLegLength", "leftLegLength") if r.get(k)]
        if legs:
            d["leg_length_m"] = float(np.mean(legs))
        out[sid] = d
    return out


# ------------------------------------------------------------------------------------- processing
def process_trial(path: str | pathlib.Path, mm: MarkerMap, cfg: BuildConfig = BuildConfig(),
                  offsets: dict[str, float] | None = None, ms: MarkerSet | None = None) -> TrialResult:
    path = pathlib.Path(path)
    ms = ms if ms is not None else read_trial(path)
    kin = sagittal_kinematics(ms, mm, cfg.filt, offsets)
    kin_ev = None
    if cfg.events.source in ("kinematic", "detected") or (cfg.events.source == "auto" and not ms.events):
        kin_ev = event_kinematics(ms, mm, cfg.events, cfg.filt)
    events = detect_events(ms, kin, cfg.events, kin_ev)
    cycles = cut_cycles(kin, events)
    require_cycles(cycles, str(path), events)
    return TrialResult(str(path), ms, kin, events, cycles, condition_of(path, cfg))


def _mean_sd(curves: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    a = np.stack([periodise(c) for c in curves])
    return a.mean(axis=0), (a.std(axis=0, ddof=1) if len(curves) > 1 else np.zeros(a.shape[1]))


def pooled_cycles(cycles: Sequence[Cycle]) -> tuple[dict[str, dict[str, np.ndarray]], float]:
    """Mean and sd [N_POINTS] on the right-leg phase of JOINTS + HEIGHTS (+ Eq. 1-3), and delta."""
    rc = [c for c in cycles if c.side == "right"]
    lc = [c for c in cycles if c.side == "left"]
    deltas = [c.contra_strike_frac for c in cycles if np.isfinite(c.contra_strike_frac)]
    delta = float(np.mean(deltas)) if deltas else 0.5
    out: dict[str, dict[str, np.ndarray]] = {}
    for q, pat in LEG_QUANTITIES.items():
        ipsi = [c.curves[pat.format("r")] for c in rc] + [c.curves[pat.format("l")] for c in lc]
        m, s = _mean_sd(ipsi)
        out[pat.format("r")] = {"mean": m, "sd": s}
        out[pat.format("l")] = {"mean": shift_periodic(m, delta), "sd": shift_periodic(s, delta)}
    for name in ("trunk", "hip_z", "eq3_q3"):
        curves = [c.curves[name] for c in rc] + [shift_periodic(periodise(c.curves[name]), delta) for c in lc]
        m, s = _mean_sd(curves)
        out[name] = {"mean": m, "sd": s}
    # Eq. 1 (right leg) and Eq. 2 (left leg, opposite sign): ipsilateral pooling with the sign of Eq. 1
    ipsi = [c.curves["eq1_q1"] for c in rc] + [-c.curves["eq2_q2"] for c in lc]
    m, s = _mean_sd(ipsi)
    out["eq1_q1"] = {"mean": m, "sd": s}
    out["eq2_q2"] = {"mean": -shift_periodic(m, delta), "sd": shift_periodic(s, delta)}
    return out, delta


def fit_curves(mean_cycles: dict[str, dict[str, np.ndarray]], harmonics: int):
    """Fourier coefficients for JOINTS and HEIGHTS and the fit RMS (deg for joints, mm for heights)."""
    jv = np.stack([mean_cycles[j]["mean"] for j in JOINTS], axis=1)
    hv = np.stack([mean_cycles[h]["mean"] for h in HEIGHTS], axis=1)
    jc = fit_fourier(PHASE, jv, harmonics)
    hc = fit_fourier(PHASE, hv, harmonics)
    a = design_matrix(PHASE, harmonics)
    jrms = np.degrees(np.sqrt(np.mean((a @ jc.T - jv) ** 2, axis=0)))
    hrms = 1e3 * np.sqrt(np.mean((a @ hc.T - hv) ** 2, axis=0))
    rms = {j: float(v) for j, v in zip(JOINTS, jrms)}
    rms.update({f"{h}_mm": float(v) for h, v in zip(HEIGHTS, hrms)})
    return jc, hc, rms


def summarise(cycles: Sequence[Cycle]) -> dict:
    """Spatio-temporal parameters of a set of cycles (means)."""
    st = np.array([c.stride_time_s for c in cycles])
    sl = np.array([c.stride_length_m for c in cycles])
    stance = np.array([c.stance_frac for c in cycles])
    ds = np.array([c.double_support_frac for c in cycles])
    f = lambda x: float(np.nanmean(x)) if np.isfinite(x).any() else float("nan")
    return {
        "speed_mps": f(sl / st),
        "stride_length_m": f(sl),
        "stride_time_s": f(st),
        "cadence_steps_per_min": 120.0 / f(st),
        "stance_pct": 100 * f(stance),
        "swing_pct": 100 * (1 - f(stance)),
        "double_support_pct": 100 * f(ds),
        "n_cycles": {"right": sum(c.side == "right" for c in cycles), "left": sum(c.side == "left" for c in cycles)},
    }


def characteristics(anthro: dict, cycles: Sequence[Cycle], mc: dict, delta: float, fast: Sequence[Cycle]) -> dict:
    deg = np.degrees
    ch = dict(anthro)
    ch.update(summarise(cycles))
    stance = ch["stance_pct"] / 100.0
    rom = {}
    for j in JOINTS:
        m = mc[j]["mean"]
        rom[j] = {"min_deg": float(deg(m.min())), "max_deg": float(deg(m.max())), "range_deg": float(deg(np.ptp(m)))}
    ch["rom_deg"] = rom
    knee = mc["knee_r"]["mean"]
    swing = PHASE >= stance
    ch["peak_knee_flexion_swing_deg"] = float(deg(knee[swing].max()))
    ch["peak_knee_flexion_stance_deg"] = float(deg(knee[PHASE < 0.4 * stance / 0.6].max()))
    ch["hip_flexion_range_deg"] = rom["hip_r"]["range_deg"]
    ch["contralateral_strike_phase"] = delta
    for h in HEIGHTS:
        m = mc[h]["mean"]
        ch[f"{h}_min_m"], ch[f"{h}_max_m"] = float(m.min()), float(m.max())
    for e in ("eq1_q1", "eq2_q2", "eq3_q3"):
        m = mc[e]["mean"]
        ch[f"{e}_range_rad"] = [float(m.min()), float(m.max())]
    if fast:
        ch["fast"] = summarise(fast)
        fm, fdelta = pooled_cycles(fast)
        ch["fast"]["peak_knee_flexion_deg"] = float(deg(fm["knee_r"]["mean"].max()))
        ch["fast"]["hip_flexion_range_deg"] = float(deg(np.ptp(fm["hip_r"]["mean"])))
        # fast-speed mean cycles on the right-leg phase (left joints = these shifted by the fast delta)
        ch["fast"]["contralateral_strike_phase"] = fdelta
        ch["fast"]["mean_cycles"] = {k: {"mean": np.round(fm[k]["mean"], 5).tolist(), "sd": np.round(fm[k]["sd"], 5).tolist()}
                                     for k in ("hip_r", "knee_r", "ankle_r", "trunk", "hip_z", "ankle_r_z")}
    return ch


@dataclasses.dataclass
class SubjectData:
    """Everything computed for one subject (trials, cycles), before the Fourier fit."""

    subject_id: str
    anthro: dict
    trials: list[TrialResult]
    static: str | None

    def cycles(self, condition: str) -> list[Cycle]:
        return [c for t in self.trials if t.condition == condition for c in t.cycles]

    @property
    def reference_cycles(self) -> list[Cycle]:
        pref = self.cycles("preferred")
        return pref if pref else self.cycles("all")


def load_subject(folder: str | pathlib.Path, subject_id: str | None = None, anthro: dict | None = None,
                 mm: MarkerMap | None = None, cfg: BuildConfig = BuildConfig(), files: Sequence[pathlib.Path] | None = None) -> SubjectData:
    folder = pathlib.Path(folder)
    mm = mm or load_marker_map()
    sid = subject_id or folder.name
    all_files = list(files) if files is not None else (trial_files(folder) if folder.is_dir() else [])
    static = [p for p in all_files if is_static(p, cfg.static_tag)]
    dynamic = [p for p in all_files if not is_static(p, cfg.static_tag)]
    if not dynamic:
        raise DataError(
            f"{folder}: subject folder has no walking trials (expected files *{'|*'.join(SUPPORTED)} other than static "
            f"'*_{cfg.static_tag}*' trials); found {[p.name for p in all_files]}"
        )
    if anthro is None:
        raise DataError(f"{folder}: no height/mass for subject {sid!r} (add it to anthropometrics.csv in the source folder)")
    offset = None
    if cfg.use_static and static:
        offset = static_offsets(read_trial(static[0]), mm)
        anthro = dict(anthro, static_offsets_deg={k: float(np.degrees(v)) for k, v in offset.items()})
    trials = [process_trial(p, mm, cfg, offset) for p in dynamic]
    sd = SubjectData(sid, anthro, trials, str(static[0]) if static and offset is not None else None)
    if not sd.reference_cycles:
        where = folder if files is None else f"subject {sid!r} (--files)"
        if trials and all(t.condition == "fast" for t in trials):
            raise DataError(
                f"{where}: only fast (_{cfg.fast_tag}_) walking trials {[p.name for p in dynamic]}; the reference is "
                f"built from preferred-speed (_C4_) or other walking trials, fast ones only add their summary"
            )
        raise DataError(f"{where}: no complete gait cycle in the walking trials {[p.name for p in dynamic]}")
    return sd


def reference_from(sd: SubjectData, harmonics: int) -> SubjectReference:
    cyc = sd.reference_cycles
    mc, delta = pooled_cycles(cyc)
    jc, hc, rms = fit_curves(mc, harmonics)
    fast = sd.cycles("fast")
    ch = characteristics(sd.anthro, cyc, mc, delta, fast)
    ch["event_sources"] = sorted({e.source for t in sd.trials for e in t.events})
    if sd.static:
        ch["angle_zero_from_static"] = pathlib.Path(sd.static).name
    srcs = [pathlib.Path(t.path).name for t in sd.trials if t.condition in (("preferred",) if sd.cycles("preferred") else ("all",))]
    ref = SubjectReference(
        subject_id=sd.subject_id, height_m=sd.anthro["height_m"], mass_kg=sd.anthro["mass_kg"],
        speed_mps=ch["speed_mps"], stride_time_s=ch["stride_time_s"], joint_coeffs=jc, height_coeffs=hc,
        characteristics=ch,
        mean_cycles={k: {"mean": np.round(v["mean"], 6).tolist(), "sd": np.round(v["sd"], 6).tolist()} for k, v in mc.items()},
        fit_rms_deg=rms, sources=srcs,
    )
    ref.validate(sd.subject_id)
    return ref


def fit_all(subjects: Sequence[SubjectData], cfg: BuildConfig = BuildConfig()) -> list[SubjectReference]:
    """References for all subjects with one harmonic count (raised from cfg.harmonics if a fit exceeds 1 deg)."""
    h = cfg.harmonics
    while True:
        refs = [reference_from(s, h) for s in subjects]
        worst = max(max(r.fit_rms_deg[j] for j in JOINTS) for r in refs)
        if worst <= RMS_LIMIT_DEG or not cfg.auto_harmonics or h >= MAX_HARMONICS:
            return refs
        h += 1


def build_references(source: str | pathlib.Path, subjects: Sequence[str] | None = None, cfg: BuildConfig = BuildConfig(),
                     mm: MarkerMap | None = None, log=None) -> list[SubjectReference]:
    source = pathlib.Path(source)
    folders = subject_folders(source, subjects)
    anthro = read_anthropometrics(source) or read_anthropometrics(source.parent)
    mm = mm or load_marker_map()
    data = []
    for sid, folder in folders.items():
        if log:
            log(f"subject {sid}: reading {folder}")
        data.append(load_subject(folder, sid, anthro.get(sid), mm, cfg))
    return fit_all(data, cfg)
