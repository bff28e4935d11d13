"""Agreement of the three event sources (labelled, force plate, kinematic) on a data set, and the fit of
the kinematic methods' offsets on a training split.

    python -m gait_mjx.data.agreement --source ../shared/gait-data/schreiber-moissenet-2019
    python -m gait_mjx.data.agreement --source ... --fit-shifts   # offsets from the default subjects only

Prints, per pair of sources and event kind, n / mean / sd / max |d| / fraction within 2 frames (d in
frames of the marker rate, sub-frame), over all subjects, the 5 default (train) subjects and the others
(held out).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
from typing import Sequence

import numpy as np

from gait_mjx.data.events import (SHIFT_FIELDS as SHIFTS, EventConfig, event_kinematics, force_plate_events,
                                  kinematic_candidates, kinematic_events, labelled_events, match_events)
PAIRS = (("labelled", "force_plate"), ("labelled", "kinematic"), ("force_plate", "kinematic"))


@dataclasses.dataclass
class TrialEvents:
    subject: str
    path: str
    rate_hz: float
    n_frames: int
    events: dict  # source -> list[GaitEvent]
    kev: object = None  # Kinematics used by the kinematic detector


def load_trials(source: str | pathlib.Path, subjects: Sequence[str] | None = None, cfg: EventConfig = EventConfig()) -> list[TrialEvents]:
    from gait_mjx.data import build
    from gait_mjx.data.io import read_trial
    from gait_mjx.data.kinematics import sagittal_kinematics
    from gait_mjx.data.marker_map import load_marker_map

    mm = load_marker_map()
    out = []
    for sid, folder in build.subject_folders(pathlib.Path(source), subjects).items():
        for f in build.trial_files(folder):
            if build.is_static(f):
                continue
            ms = read_trial(f)
            kin = sagittal_kinematics(ms, mm)
            kev = event_kinematics(ms, mm, cfg)
            ev = {"labelled": labelled_events(ms), "force_plate": force_plate_events(ms, kin, cfg),
                  "kinematic": kinematic_events(kev, cfg)}
            out.append(TrialEvents(sid, str(f), ms.rate_hz, kin.n_frames, ev, kev))
    return out


def differences(trials: Sequence[TrialEvents], a: str, b: str) -> dict[str, np.ndarray]:
    """b - a in frames for matched events (same kind and side within 150 ms), per kind."""
    d = {"strike": [], "off": []}
    for t in trials:
        for ea, _, x in match_events(t.events[a], t.events[b], t.rate_hz):
            d[ea.kind].append(x)
    return {k: np.asarray(v, dtype=np.float64) for k, v in d.items()}


def line(name: str, kind: str, v: np.ndarray) -> str:
    if not v.size:
        return f"{name:>26} {kind:>6}: n=  0"
    return (f"{name:>26} {kind:>6}: n={v.size:3d} mean={v.mean():+5.2f} sd={v.std():4.2f} max|d|={np.abs(v).max():4.2f} "
            f"within 2 frames={np.mean(np.abs(v) <= 2.0):4.0%} ({int(np.sum(np.abs(v) <= 2.0))}/{v.size})")


def table(trials: Sequence[TrialEvents], default_subjects: Sequence[str]) -> str:
    groups = (("all", trials), ("default (train)", [t for t in trials if t.subject in default_subjects]),
              ("held-out", [t for t in trials if t.subject not in default_subjects]))
    rows = []
    for gname, tr in groups:
        rows.append(f"-- {gname}: {len(tr)} trials, {len({t.subject for t in tr})} subjects")
        for a, b in PAIRS:
            d = differences(tr, a, b)
            for kind in ("strike", "off"):
                rows.append(line(f"{b} - {a}", kind, d[kind]))
    n_lab = sum(len(t.events["labelled"]) for t in trials)
    n_found = sum(len(match_events(t.events["labelled"], t.events["kinematic"], t.rate_hz)) for t in trials)
    rows.append(f"labelled events found by the kinematic detector: {n_found}/{n_lab}")
    return "\n".join(rows)


def fit_shifts(trials: Sequence[TrialEvents], cfg: EventConfig = EventConfig(), iterations: int = 4) -> EventConfig:
    """Offsets of each kinematic method = -(mean raw time - labelled time) over ``trials`` (iterated, since the
    clustering of estimates depends on the offsets)."""
    for _ in range(iterations):
        resid = {k: [] for k in SHIFTS}
        for t in trials:
            cands = kinematic_candidates(t.kev, cfg)
            for c in cands:
                lab = [e for e in t.events["labelled"] if e.kind == c["kind"] and e.side == c["side"]
                       and abs(e.time_s - c["time_s"]) <= 0.15]
                if not lab:
                    continue
                e = min(lab, key=lambda e: abs(e.time_s - c["time_s"]))
                for m, tm in c["methods"].items():
                    resid[(c["kind"], m)].append(tm - e.time_s)
        cfg = dataclasses.replace(cfg, **{f: round(getattr(cfg, f) - float(np.mean(resid[k])), 4)
                                          for k, f in SHIFTS.items() if resid[k]})
    return cfg


def main(argv: Sequence[str] | None = None) -> int:
    from gait_mjx.data.build import DEFAULT_SUBJECTS

    p = argparse.ArgumentParser(prog="python -m gait_mjx.data.agreement", description=__doc__.split("\n\n")[0])
    p.add_argument("--source", default=str(pathlib.Path(__file__).resolve().parents[3] / "shared" / "gait-data" / "schreiber-moissenet-2019"))
    p.add_argument("--fit-shifts", action="store_true", help="fit the kinematic offsets on the default subjects, then report")
    args = p.parse_args(argv)
    cfg = EventConfig()
    trials = load_trials(args.source, cfg=cfg)
    if args.fit_shifts:
        cfg = fit_shifts([t for t in trials if t.subject in DEFAULT_SUBJECTS], cfg)
        print("fitted on", ", ".join(DEFAULT_SUBJECTS), ":", {f: getattr(cfg, f) for f in SHIFTS.values()})
        for t in trials:
            t.events["kinematic"] = kinematic_events(t.kev, cfg)
    print(table(trials, DEFAULT_SUBJECTS))
    return 0


if __name__ == "__main__":
    sys.exit(main())
