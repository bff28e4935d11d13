"""``gait-mjx data build|show|retime|angles``: references from motion capture, their table and figures, the same gaits at
other treadmill speeds, per-frame angles."""

from __future__ import annotations

import argparse
import pathlib


def _add_processing_args(p: argparse.ArgumentParser) -> None:
    p.add_argument("--marker-map", metavar="FILE.json", help="JSON {role: [marker names]} over the built-in map (docs/data.md)")
    p.add_argument("--marker", action="append", default=[], metavar="ROLE=NAME[,NAME]", help="override one marker-map role (repeatable)")
    p.add_argument("--cutoff", type=float, default=6.0, help="low-pass cutoff in Hz (zero-lag Butterworth; default 6)")
    p.add_argument("--order", type=int, default=4, help="Butterworth order (run forward and backward; default 4)")
    p.add_argument("--max-gap", type=int, default=10, help="longest marker gap filled, in frames (default 10)")
    p.add_argument("--events", default="auto", choices=("auto", "labelled", "force_plate", "kinematic", "detected"),
                   help="gait-event source (detected: force plates where a foot is on one, kinematics elsewhere; "
                        "auto: labelled if the file has events, else detected)")
    p.add_argument("--no-static", action="store_true", help="do not zero hip/ankle/trunk on the static trial")


def register(subparsers) -> None:
    p = subparsers.add_parser("data", help="gait data: build references, show them, per-frame angles")
    sub = p.add_subparsers(dest="data_command", required=True)

    b = sub.add_parser("build", help="build reference gaits from motion-capture trials")
    b.add_argument("--source", required=True, help="data folder: one folder per subject, or one subject's folder of trials")
    b.add_argument("--subjects", nargs="*", default=None, help="subject folder names (default: all)")
    b.add_argument("--files", nargs="*", default=None, help="trial files of ONE subject (instead of subject folders)")
    b.add_argument("--subject-id", default=None, help="subject id for --files")
    b.add_argument("--height", type=float, default=None, help="height in m (with --files, or without anthropometrics.csv)")
    b.add_argument("--mass", type=float, default=None, help="mass in kg (with --files, or without anthropometrics.csv)")
    b.add_argument("--harmonics", type=int, default=6, help="Fourier harmonics (default 6; raised for all subjects until every fit is within 1 deg RMS)")
    b.add_argument("--fixed-harmonics", action="store_true", help="never raise --harmonics")
    b.add_argument("--out", required=True, help="reference file to write (JSON)")
    _add_processing_args(b)
    b.set_defaults(func=_build)

    s = sub.add_parser("show", help="print the Table-1 characteristics of a reference file and write figures")
    s.add_argument("file", help="reference file (JSON)")
    s.add_argument("--figures", default=None, metavar="DIR", help="write PNG figures (angles +-1 sd, heights) here")
    s.add_argument("--dpi", type=int, default=110, help="figure resolution (default 110)")
    s.set_defaults(func=_show)

    r = sub.add_parser("retime", help="a reference file's subjects played at other treadmill speeds (the pattern time-scaled)")
    r.add_argument("file", help="reference file (JSON)")
    r.add_argument("--speed-scales", type=float, nargs="+", required=True, metavar="K",
                   help="speed factors (1 keeps a subject as it is; 0.65 plays its pattern at 65 %% of its speed, the "
                        "stride time / 0.65: a treadmill gait trainer's slower belt)")
    r.add_argument("--subjects", nargs="*", default=None, help="subject ids to retime (default: all)")
    r.add_argument("--out", required=True, help="reference file to write (JSON): every subject at every scale")
    r.set_defaults(func=_retime)

    a = sub.add_parser("angles", help="per-frame sagittal angles of one trial as CSV (degrees)")
    a.add_argument("trial", help="trial file (.c3d, .trc, .csv)")
    a.add_argument("--out", required=True, help="CSV to write: time_s, hip/knee/ankle per side, trunk, Eq. 1-3 (deg)")
    a.add_argument("--static", default=None, help="static standing trial to zero hip/ankle/trunk")
    a.add_argument("--units", default=None, choices=("mm", "cm", "m"), help="marker units if the file does not say")
    a.add_argument("--rate", type=float, default=None, help="marker rate in Hz (CSV without a time column)")
    _add_processing_args(a)
    a.set_defaults(func=_angles)


_FLAGS = {"cutoff_hz": "--cutoff", "order": "--order", "max_gap_frames": "--max-gap"}  # FilterConfig field -> flag


def _configs(args):
    from gait_mjx.data.build import BuildConfig
    from gait_mjx.data.events import EventConfig
    from gait_mjx.data.filtering import FilterConfig
    from gait_mjx.data.marker_map import load_marker_map

    filt = FilterConfig(cutoff_hz=args.cutoff, order=args.order, max_gap_frames=args.max_gap)
    filt.validate("", label=lambda key: f"{_FLAGS[key]} ({key})")
    mm = load_marker_map(args.marker_map, args.marker)
    cfg = BuildConfig(
        harmonics=getattr(args, "harmonics", 6), auto_harmonics=not getattr(args, "fixed_harmonics", False),
        filt=filt,
        events=EventConfig(source=args.events), use_static=not args.no_static,
    )
    return mm, cfg


def _build(args) -> int:
    from gait_mjx.data import build
    from gait_mjx.data.markers import DataError
    from gait_mjx.data.reference import save_references
    from gait_mjx.io_atomic import refuse_input_as_output

    mm, cfg = _configs(args)
    src = pathlib.Path(args.source)
    if args.files and not args.subject_id:
        raise DataError("--files needs --subject-id ID (the subject of those trials; it names the reference and "
                        "its row of anthropometrics.csv)")
    if args.files:
        refuse_input_as_output(args.out, [src / f for f in args.files] + list(args.files), "--out")
    if args.files:
        anthro = build.read_anthropometrics(src) if src.is_dir() else {}
        sid = args.subject_id
        a = anthro.get(sid)
        if args.height is not None and args.mass is not None:
            a = dict(a or {}, height_m=args.height, mass_kg=args.mass)
        files = [pathlib.Path(f) if pathlib.Path(f).is_absolute() or pathlib.Path(f).exists() else src / f for f in args.files]
        missing = [str(f) for f in files if not f.is_file()]
        if missing:
            raise DataError(f"--files: no such trial file(s) {missing}")
        data = [build.load_subject(files[0].parent, sid, a, mm, cfg, files=files)]
        refs = build.fit_all(data, cfg)
    else:
        folders = build.subject_folders(src, args.subjects)
        anthro = build.read_anthropometrics(src) or build.read_anthropometrics(src.parent)
        data = []
        for sid, folder in folders.items():
            a = anthro.get(sid)
            if a is None and args.height is not None and args.mass is not None:
                a = {"height_m": args.height, "mass_kg": args.mass}
            print(f"subject {sid}: {folder}")
            data.append(build.load_subject(folder, sid, a, mm, cfg))
        refs = build.fit_all(data, cfg)
    save_references(args.out, refs, harmonics=refs[0].harmonics, built_by="gait-mjx data build",
                    settings={"cutoff_hz": args.cutoff, "order": args.order, "max_gap_frames": args.max_gap,
                              "events": args.events, "static_zero": not args.no_static,
                              "reference_trials": "preferred speed (_C4_) when present, else all walking trials",
                              "marker_map": {k: list(v) for k, v in mm.items()}})
    worst = max(max(r.fit_rms_deg[j] for j in build.JOINTS) for r in refs)
    print(f"wrote {args.out}: {len(refs)} subjects, {refs[0].harmonics} harmonics, worst joint fit {worst:.2f} deg RMS")
    return 0


def _show(args) -> int:
    from gait_mjx.data.characteristics import table
    from gait_mjx.data.reference import load_references

    refs = load_references(args.file)
    print(table(refs))
    if args.figures:
        from gait_mjx.data.plots import write_figures

        for f in write_figures(refs, args.figures, dpi=args.dpi):
            print(f"figure: {f}")
    return 0


def _retime(args) -> int:
    import json

    from gait_mjx.data.reference import load_references, retimed_references, save_references
    from gait_mjx.io_atomic import refuse_input_as_output

    refuse_input_as_output(args.out, [args.file], "--out")
    refs = load_references(args.file, args.subjects)
    out = retimed_references(refs, args.speed_scales, where=f"{args.file}: --speed-scales")
    attribution = json.loads(pathlib.Path(args.file).read_text()).get("attribution", "")
    scales = " ".join(f"{k:g}" for k in args.speed_scales)
    save_references(args.out, out, attribution=f"{attribution} Retimed by gait-mjx data retime (speed scales {scales}: "
                                                f"each pattern over the gait phase kept, its stride time divided by the scale).",
                    harmonics=out[0].harmonics, built_by="gait-mjx data retime",
                    settings={"source": str(args.file), "speed_scales": [float(k) for k in args.speed_scales]})
    print(f"wrote {args.out}: {len(out)} subjects ({len(refs)} x {len(args.speed_scales)} speed scales)")
    return 0


def _angles(args) -> int:
    import itertools

    import numpy as np

    from gait_mjx.io_atomic import refuse_input_as_output, write_lines

    from gait_mjx.data.io import read_trial
    from gait_mjx.data.kinematics import ANGLE_NAMES, EQ_NAMES, sagittal_kinematics, static_offsets

    mm, cfg = _configs(args)
    refuse_input_as_output(args.out, [args.trial, args.static], "--out")
    ms = read_trial(args.trial, units=args.units, rate_hz=args.rate)
    off = None
    if args.static and not args.no_static:
        off = static_offsets(read_trial(args.static, units=args.units), mm)
    kin = sagittal_kinematics(ms, mm, cfg.filt, off)
    names = list(ANGLE_NAMES) + list(EQ_NAMES)
    out = pathlib.Path(args.out)
    rows = (f"{t:.4f}," + ",".join(f"{np.degrees(kin.angles[n][i]):.3f}" for n in names) for i, t in enumerate(kin.time_s))
    write_lines(out, itertools.chain(["time_s," + ",".join(f"{n}_deg" for n in names)], rows))
    print(f"wrote {out}: {kin.n_frames} frames at {kin.rate_hz:g} Hz, walking direction {np.round(kin.forward_axis, 3).tolist()}")
    return 0
