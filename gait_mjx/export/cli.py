"""``gait-mjx export`` and ``gait-mjx distill`` (heavy imports inside the handlers)."""

from __future__ import annotations

import argparse


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "export", help="export a run's whole control law (PD + feedforward + actor + limits) as one ONNX graph",
        description="One ONNX graph per physics step: observation from sensors, normalisation, actor, residual scaling, "
        "PD on the reference, the subject's feedforward, torque limits (docs/export.md). Checked under onnxruntime "
        "against the JAX law on recorded states and in closed loop on the MuJoCo C walker before it is written; "
        "a failed check writes nothing.",
    )
    p.add_argument("--run-dir", required=True, metavar="DIR", help="run folder written by gait-mjx train (or distill)")
    p.add_argument("--out", required=True, metavar="FILE.onnx", help="the graph to write; its sidecar FILE.json beside it")
    p.add_argument("--subject", metavar="ID", default=None,
                   help="bake this subject's reference and feedforward into the graph (default: they are graph inputs, "
                   "every subject's values in the sidecar)")
    p.add_argument("--check-seconds", type=float, default=10.0, metavar="S",
                   help="length of the MJX rollout and of the closed-loop run on the MuJoCo C walker (default 10)")
    p.add_argument("--hold-feedforward", action="store_true",
                   help="a run whose feedforward adapts online (env.control.feedforward_adapt_per_cycle > 0): export the "
                   "law with the ILC's feedforward held fixed (the graph has no adaptation); the checks then hold it too")
    p.set_defaults(func=_export)

    d = subparsers.add_parser(
        "distill", help="regress a smaller actor on a run's actions (evaluation + DAgger states); a new run folder",
        description="Behaviour cloning of the run's actor by a smaller one on the evaluation states and noisy "
        "training-distribution states, then DAgger iterations on the student's own states; writes a run folder "
        "usable by gait-mjx eval and export, and OUT_DIR/distill.json|md with both actors evaluated.",
    )
    d.add_argument("--run-dir", required=True, metavar="DIR", help="the teacher's run folder")
    d.add_argument("--out-dir", required=True, metavar="DIR2", help="the new run folder (absent or empty)")
    d.add_argument("--hidden", default="64,64", metavar="H1,H2", help="the student's hidden layer widths (default 64,64)")
    d.add_argument("--dagger-iterations", type=int, default=3, help="DAgger rounds after the teacher's data (default 3)")
    d.add_argument("--seconds", type=float, default=10.0, help="length of each collection rollout (default 10)")
    d.add_argument("--walkers", type=int, default=32, help="parallel walkers of the noisy and DAgger rollouts (default 32)")
    d.add_argument("--epochs", type=int, default=20, help="passes over the data after each collection (default 20)")
    d.add_argument("--seed", type=int, default=0)
    d.add_argument("--no-eval", action="store_true", help="do not evaluate teacher and student afterwards")
    d.set_defaults(func=_distill)


def _export(args: argparse.Namespace) -> int:
    from gait_mjx.export.onnx_export import check_out_path, export_run

    check_out_path(args.out)  # before anything is loaded
    export_run(args.run_dir, args.out, subject=args.subject, check_seconds=args.check_seconds, hold_feedforward=args.hold_feedforward)
    return 0


def _distill(args: argparse.Namespace) -> int:
    import pathlib

    from gait_mjx.export.distill import DistillConfig, check_out_dir, distill_run, parse_hidden

    cfg = DistillConfig(hidden=parse_hidden(args.hidden), dagger_iterations=args.dagger_iterations,
                        rollout_seconds=args.seconds, walkers=args.walkers, epochs=args.epochs, seed=args.seed)
    cfg.validate()
    check_out_dir(pathlib.Path(args.out_dir), pathlib.Path(args.run_dir))
    res = distill_run(args.run_dir, args.out_dir, cfg, evaluate_both=not args.no_eval)
    from gait_mjx.export.distill import markdown

    print(markdown(res))
    return 0
