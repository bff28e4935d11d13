"""``gait-mjx eval`` and ``gait-mjx sweep`` (heavy imports inside the handlers)."""

from __future__ import annotations

import argparse
import pathlib


def _heldout_default() -> pathlib.Path:
    return pathlib.Path(__file__).resolve().parents[2] / "assets" / "references" / "heldout.json"


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--subjects", nargs="+", metavar="ID", default=None, help="subject ids to evaluate (default: all)")
    p.add_argument("--reference", metavar="FILE", default=None,
                   help="reference file whose subjects to evaluate (default: the run's own subjects)")
    p.add_argument("--mass-scales", nargs="+", type=float, metavar="K", default=None,
                   help="link-mass scales (1.0 = nominal; always added). Default: 0.9 0.95 1.0 1.05 1.1 on CPU, 0.9..1.1 in 0.025 steps on GPU")
    p.add_argument("--transient-cycles", type=int, default=2, help="gait cycles dropped at the start (default 2)")
    p.add_argument("--keep-cycles", type=int, default=10, help="stable gait cycles kept (default 10, the method's)")
    p.add_argument("--steps", type=int, default=None, help="control steps per rollout (default: enough for the cycles)")


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "eval", help="evaluate a trained run against plain PD: metrics, figures, video, report",
        description="Deterministic rollouts of the run's policy and of plain PD (same gains, residual off) for every "
        "subject x link-mass scale in one vmap; writes DIR/eval/report.md, metrics.json, figures/ and videos/.",
    )
    p.add_argument("--run-dir", required=True, metavar="DIR", help="run folder written by gait-mjx train")
    _add_common(p)
    p.add_argument("--heldout", metavar="FILE", default=str(_heldout_default()),
                   help="also evaluate the subjects of this reference file as held-out (generalisation); default "
                   "assets/references/heldout.json when it exists")
    p.add_argument("--no-heldout", action="store_true", help="do not add held-out subjects")
    p.add_argument("--out", metavar="DIR", default=None,
                   help="output folder (default RUN_DIR/eval, replaced on every eval); an existing --out DIR holding a "
                   "report is refused unless --overwrite")
    p.add_argument("--overwrite", action="store_true", help="replace the report in an existing --out DIR")
    p.add_argument("--videos", type=int, default=1, help="number of subjects to render a video of (0 = none; default 1)")
    p.add_argument("--no-figures", action="store_true", help="skip the PNG figures")
    p.add_argument("--perturbed-starts", type=int, default=3, metavar="N",
                   help="after the main rollouts, roll the training subjects out again at every mass scale under every "
                   "controller from N perturbed starts (the env config's own reset: random phase, reset noise; seeds "
                   "1..N) and report the spread over them (0 = off; default 3)")
    p.add_argument("--speed-scales", nargs="+", type=float, metavar="K", default=None,
                   help="also evaluate every subject (trained and held-out) with its reference retimed to K x its own "
                   "speed, as a treadmill gait trainer plays it slower (gait-mjx data retime; K = 1 skipped): a group of "
                   "their own at the nominal mass, in the report's section 'At other treadmill speeds', counted in "
                   "no other (e.g. --speed-scales 0.8 0.65)")
    p.set_defaults(func=_eval)

    s = subparsers.add_parser(
        "sweep", help="evaluate over subjects x mass scales x PD gains (x seeds) in one vmap",
        description="Sweep of PD gains (factors on the env's gains), link-mass scales and seeds. With --run-dir the "
        "run's policy and PD are swept; without it only PD on the named configs' env (the rig; e.g. to tune gains).",
    )
    s.add_argument("--run-dir", metavar="DIR", default=None, help="run folder (omit to sweep PD alone on the default env)")
    _add_common(s)
    s.add_argument("--kp-scales", nargs="+", type=float, default=[1.0], metavar="F", help="factors on every Kp (default 1)")
    s.add_argument("--kd-scales", nargs="+", type=float, default=[1.0], metavar="F", help="factors on every Kd (default 1)")
    s.add_argument("--seeds", nargs="+", type=int, default=[0], metavar="S", help="reset seeds (with --noisy-reset)")
    s.add_argument("--noisy-reset", action="store_true", help="use the config's reset noise (else deterministic)")
    s.add_argument("--controllers", nargs="+", choices=("policy", "pd", "pd_ff"), default=None,
                   help="default: policy pd (pd without --run-dir); pd_ff = PD + the feedforward of control.feedforward_iterations")
    s.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                   help="override an env config key, e.g. support.fraction=0.3 or control.knee_torque_limit_nm=120 (repeatable)")
    s.add_argument("--chatter-bound", type=float, default=None, metavar="NMPS",
                   help="the gain rule's chatter bound: a gain set of plain PD qualifies when every walker's torque-rate "
                   "RMS at the physics rate stays under it, less --chatter-margin, at every swept mass (N*m/s; default 2100)")
    s.add_argument("--chatter-margin", type=float, default=None, metavar="FRAC",
                   help="the fraction under --chatter-bound a gain set must stay (default 0.1: at the edge of chatter "
                   "the buzz depends on which walkers share the batch)")
    s.add_argument("--out", metavar="DIR", default=None, help="output folder (default RUN_DIR/sweep or runs/sweep)")
    s.set_defaults(func=_sweep)


class ArgumentError(ValueError):
    """A command-line value out of its range (names the flag)."""


def check_numbers(args) -> None:
    """The numeric flags of eval/sweep, before anything is loaded or compiled."""
    import math

    if args.steps is not None and args.steps < 1:
        raise ArgumentError(f"--steps {args.steps}: control steps per rollout must be >= 1 (omit it for enough for the cycles)")
    if args.transient_cycles < 0:
        raise ArgumentError(f"--transient-cycles {args.transient_cycles}: must be >= 0")
    if args.keep_cycles < 1:
        raise ArgumentError(f"--keep-cycles {args.keep_cycles}: must be >= 1")
    if getattr(args, "videos", 0) < 0:
        raise ArgumentError(f"--videos {args.videos}: must be >= 0")
    if getattr(args, "perturbed_starts", 0) < 0:
        raise ArgumentError(f"--perturbed-starts {args.perturbed_starts}: the number of perturbed starts must be >= 0 (0 = off)")
    from gait_mjx.evaluation.speeds import speed_scales_error
    from gait_mjx.evaluation.sweep import chatter_rule_error

    for problem in (chatter_rule_error(getattr(args, "chatter_bound", None), getattr(args, "chatter_margin", None)),
                    speed_scales_error(getattr(args, "speed_scales", None))):
        if problem:
            raise ArgumentError(problem)
    for flag in ("kp_scales", "kd_scales"):
        for v in getattr(args, flag, None) or ():
            if not (math.isfinite(v) and v >= 0):
                raise ArgumentError(f"--{flag.replace('_', '-')} {v}: factors on the gains must be finite and >= 0")


REPORT_FILES = ("metrics.json", "report.md")


def check_out_dir(out: pathlib.Path, overwrite: bool, flag: str = "--out") -> None:
    """An output folder may be absent or empty; one that is a file is refused, and one that holds a report
    (``REPORT_FILES``) only with ``overwrite``."""
    out = pathlib.Path(out)
    if out.exists() and not out.is_dir():
        raise ArgumentError(f"{flag} {out} is a file; expected a folder for the report (nothing was written)")
    if out.is_dir() and not overwrite and any((out / f).exists() for f in REPORT_FILES):
        raise ArgumentError(f"{flag} {out} already holds a report ({', '.join(f for f in REPORT_FILES if (out / f).exists())}); "
                            "pass --overwrite to replace it or choose another folder")


def _cycles(args):
    from gait_mjx.evaluation.metrics import CycleConfig

    return CycleConfig(transient_cycles=args.transient_cycles, keep_cycles=args.keep_cycles)


def _eval(args) -> int:
    from gait_mjx.evaluation.evaluate import eval_plan, evaluate, load_run, select_subjects
    from gait_mjx.evaluation.rollouts import check_mass_scales
    from gait_mjx.evaluation.speeds import retimed_walkers

    check_numbers(args)
    if args.mass_scales is not None:
        check_mass_scales(args.mass_scales)  # fail before loading anything
    cycles = _cycles(args)
    out = pathlib.Path(args.out) if args.out else pathlib.Path(args.run_dir) / "eval"
    # RUN_DIR/eval is the tool's own folder (replaced by every eval); a folder the user names is kept
    check_out_dir(out, overwrite=args.overwrite or not args.out)
    policy = load_run(args.run_dir)
    if args.speed_scales is not None and getattr(policy, "per_subject", False):
        raise ArgumentError(f"--speed-scales: {args.run_dir} trained one actor per subject (--per-subject), keyed by the "
                            "subject's id; evaluating a per-subject run at other speeds is not supported")
    heldout = None if args.no_heldout else args.heldout
    subjects, trained, src = select_subjects(policy, args.reference, args.subjects, heldout)
    retimed = () if args.speed_scales is None else retimed_walkers(subjects, args.speed_scales, trained)
    if out.is_dir() and any((out / f).exists() for f in REPORT_FILES):
        print(f"eval: replacing the report in {out}")
    plan = eval_plan(subjects, trained, mass_scales=args.mass_scales, cycles=cycles, n_steps=args.steps,
                     perturbed_starts=args.perturbed_starts, retimed=retimed)
    results = evaluate(policy, plan, trained, out_dir=out, figures=not args.no_figures, video=args.videos,
                       run_dir=args.run_dir, reference_source=src)
    _print_summary(results)
    return 0


def _print_summary(results) -> None:
    from gait_mjx.evaluation.report_format import fmt_mean_sd, fmt_num, fmt_pct

    print("RMSE over the kept stable cycles (mean ± sd over cycles); 'record' = over the whole usable record")
    print("subject    controller  cycles  hip RMSE (rad)     knee RMSE (rad)    record hip/knee   walked  fell  reduction hip/knee")
    walkers = {**results["subjects"], **(results.get("retimed") or {}).get("subjects", {})}  # other speeds last
    for sid, e in walkers.items():
        for ctrl in ("policy", "pd"):
            m = e[ctrl]
            r = m.get("rmse_rad") or {}
            rec = m.get("record") or {}
            rr = rec.get("rmse_rad") or {}
            red = e["comparison"]["rmse_reduction_pct"] if ctrl == "policy" else {}
            print(f"{sid:10s} {ctrl:10s}  {m['cycles']['kept']:6d}  {fmt_mean_sd(r.get('hip'), 4):17s}  {fmt_mean_sd(r.get('knee'), 4):17s}  "
                  f"{fmt_num(rr.get('hip'), 3):>6s}/{fmt_num(rr.get('knee'), 3):6s}   {fmt_num(rec.get('duration_s'), 1):>5s}s  {'yes' if m['fell'] else 'no ':4s}"
                  + (f"  {fmt_pct(red.get('hip'))} / {fmt_pct(red.get('knee'))}" if red else ""))


def _sweep(args) -> int:
    import copy

    from gait_mjx.evaluation import sweep as S
    from gait_mjx.evaluation.plan import pd_only, sweep_plan
    from gait_mjx.evaluation.rollouts import check_mass_scales

    check_numbers(args)
    check_mass_scales(args.mass_scales or [1.0])
    cycles = _cycles(args)
    if args.out and pathlib.Path(args.out).exists() and not pathlib.Path(args.out).is_dir():
        raise ArgumentError(f"--out {args.out} is a file; expected a folder for sweep.json and sweep.md (nothing was written)")
    if args.run_dir:
        from gait_mjx.evaluation.evaluate import load_run, select_subjects

        policy = load_run(args.run_dir)  # one actor, or each slot its subject's (per-subject runs)
        subjects, _, _ = select_subjects(policy, args.reference, args.subjects, None)
        controllers = args.controllers or ["policy", "pd"]
        out = pathlib.Path(args.out) if args.out else pathlib.Path(args.run_dir) / "sweep"
    else:
        from gait_mjx.data.reference import default_reference_path, load_references
        from gait_mjx.training.config import rehab_env_config

        subjects = load_references(args.reference or default_reference_path(), args.subjects)
        policy = pd_only(rehab_env_config(), subjects)  # the env the named configs train in
        controllers = args.controllers or ["pd"]
        if "policy" in controllers:
            raise S.RolloutError("controller 'policy' needs --run-dir (a trained run)")
        out = pathlib.Path(args.out) if args.out else pathlib.Path("runs") / "sweep"
    if args.set:
        from gait_mjx.config import apply_overrides

        policy = copy.copy(policy)
        policy.env_config = apply_overrides(policy.env_config, args.set)
        print(f"sweep: env config overrides {args.set}")
    plan = sweep_plan(subjects, controllers, mass_scales=args.mass_scales or [1.0], kp_scales=args.kp_scales,
                      kd_scales=args.kd_scales, seeds=args.seeds, cycles=cycles, n_steps=args.steps, noisy_reset=args.noisy_reset)
    result = S.sweep(policy, plan)
    if "pd" in controllers:
        result["gain_rule"] = S.gain_rule(result, args.chatter_bound or S.CHATTER_BOUND_NMPS, chatter_margin_frac=(
            S.CHATTER_MARGIN_FRAC if args.chatter_margin is None else args.chatter_margin))
    md, js = S.write(result, out)
    print(S.table(result))
    if result.get("gain_rule"):
        print(S.gain_rule_table(result["gain_rule"]))
    print(f"sweep: wrote {md} and {js}")
    return 0
