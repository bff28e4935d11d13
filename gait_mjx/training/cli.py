"""``gait-mjx train``: train the DDPG residual of the walker; resume, time caps, run folders.

    gait-mjx train [--config NAME] [--set KEY=VALUE ...] [--subjects ID ...] [--reference FILE]
                   [--run-dir DIR] [--minutes M] [--per-subject] [--resume | --resume-if-exists]
                   [--devices N] [--distributed]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import time


def register(subparsers) -> None:
    p = subparsers.add_parser(
        "train",
        help="train the DDPG residual (PD + learned torque) of the walker",
        description="Train DDPG over many parallel walkers. The default config is 'gpu' on a GPU, else 'cpu' "
        "(named configs: gait_mjx/configs/). A run folder holds config.json, reference.json, metrics.jsonl, "
        "TensorBoard events (tb/) and Orbax checkpoints (checkpoints/).",
    )
    p.add_argument("--config", metavar="NAME", help="named config (gait_mjx/configs/NAME.py); default: gpu on a GPU, else cpu")
    p.add_argument("--set", metavar="KEY=VALUE", action="append", default=[], help="override a config key, e.g. ddpg.batch_size=256 (repeatable)")
    p.add_argument("--subjects", metavar="ID", nargs="+", help="subject ids of the reference file (default: all)")
    p.add_argument("--reference", metavar="FILE", help="reference file (default: the shipped assets/references/default.json)")
    p.add_argument("--run-dir", metavar="DIR", help="run folder (default: runs/<config>-<time>)")
    p.add_argument("--minutes", type=float, metavar="M",
                   help="wall-clock cap of this invocation's training loop, from its first epoch (the setup before it "
                        "is not counted); a checkpoint is left at the end")
    p.add_argument("--per-subject", action="store_true", help="independent agents, one per subject, in one program")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue the run in --run-dir (error if there is none)")
    g.add_argument("--resume-if-exists", action="store_true", help="continue the run in --run-dir if there is one, else start it")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (logs still go to metrics.jsonl)")
    p.add_argument("--sweep", metavar="KEY=V1,V2,...", action="append", default=[],
                   help="train every combination of values (repeatable); scalar keys (learning rates, tau, discount, "
                   "noise) are vmapped in one program, shape-changing keys run as separate programs (gait_mjx/training/sweep.py)")
    p.add_argument("--seeds", type=int, metavar="N", help="with --sweep (or alone): N seeds ddpg.seed+0..N-1 per combination, vmapped")
    p.add_argument("--devices", type=int, metavar="N", help="use the first N visible devices (default: all): trainings "
                   "spread over groups of devices, each training's walkers and replay buffer split within a group "
                   "(docs/training.md, 'Several devices')")
    p.add_argument("--distributed", action="store_true", help="multi-host: jax.distributed.initialize() from "
                   "JAX_COORDINATOR_ADDRESS / JAX_NUM_PROCESSES / JAX_PROCESS_ID or the cluster (also GAIT_MJX_DISTRIBUTED=1)")
    p.set_defaults(func=main)


def _enable_compile_cache() -> None:
    import jax

    d = os.environ.get("GAIT_MJX_JAX_CACHE", str(pathlib.Path.home() / ".cache" / "gait_mjx" / "jax"))
    if d and d.lower() != "off":
        try:
            jax.config.update("jax_compilation_cache_dir", d)
            jax.config.update("jax_persistent_cache_min_compile_time_secs", 2.0)
        except Exception:  # older/newer jax without these options: compile every time
            pass


def _overrides(args) -> list[str]:
    """The --set items and the flags that are config keys (--subjects, --per-subject)."""
    from gait_mjx.config import ConfigError

    overrides = list(args.set or [])
    if args.subjects:
        overrides.append("run.subjects=" + ",".join(args.subjects))
    if args.per_subject:
        overrides.append("run.per_subject=true")
    if args.minutes is not None and args.minutes < 0:
        raise ConfigError(f"--minutes must be >= 0, got {args.minutes}")
    return overrides


def main(args: argparse.Namespace) -> int:
    t_launch = time.monotonic()
    import warnings

    warnings.filterwarnings("ignore", message=".*donated buffers.*")
    _enable_compile_cache()
    from gait_mjx.training.devices import check_run_dir, describe, initialize_distributed, is_primary, sync

    if initialize_distributed(getattr(args, "distributed", False)):  # before JAX touches a device
        check_run_dir(args.run_dir)

    import jax
    import numpy as np

    from gait_mjx.training.run import make_trainer
    from gait_mjx.training.run_dir import RunDir, budget_of, finished_reason

    overrides = _overrides(args)
    if getattr(args, "sweep", None) or getattr(args, "seeds", None) is not None:
        from gait_mjx.training.sweep import run_sweep

        return run_sweep(args, overrides, t_launch)
    run = RunDir.for_command(args.run_dir, args.config)
    resume = run.resume_policy(args.resume, args.resume_if_exists, named=bool(args.run_dir))
    cfg, subjects, ref_path = run.config_and_subjects(resume, args.config, overrides, args.reference)
    budget = budget_of(cfg, args.minutes)
    meta = run.resume_meta(cfg) if resume else None
    if meta is not None and (done := finished_reason(cfg, meta)):
        print(f"{run.path}: training is finished ({done}; epoch {meta['epoch']}, {meta['env_steps']} env steps). "
              f"Nothing to do; evaluate it with: gait-mjx eval --run-dir {run.path}")
        return 0

    t_build = time.monotonic()
    from gait_mjx.training.precompile import Precompile

    devices = getattr(args, "devices", None)
    pre = Precompile.start(cfg, subjects, devices)  # the check, probe and epoch compile while the ILC runs
    compiler = None if pre is None else pre.compile
    trainer = make_trainer(cfg, subjects, devices=devices, compiler=compiler)
    print(f"gait-mjx train: config {cfg.name!r}, {len(subjects)} subject(s) {[s.subject_id for s in subjects]}, "
          f"{trainer.num_trainings} training(s) x {cfg.ddpg.num_envs} walkers, backend {jax.default_backend()}, "
          f"{describe(trainer.mesh)}, run {run.path}")
    sync("gait-mjx train: run folder checked")  # every process decided on the folder as it was
    if is_primary():  # a multi-host run's inputs and logs are process 0's
        run.write_inputs(cfg, subjects, ref_path, keep_reference=resume)
    res = run.train(trainer, cfg, subjects, budget, resume_meta=meta, progress=not args.no_progress,
                    launched=t_launch, built=t_build, compiler=compiler)
    if pre is not None:
        print(pre.summary())
    state = "finished" if res.finished else "stopped"
    r = res.last.get("_episode_return")
    r = None if r is None else np.asarray(r, dtype=float)
    rtxt = "" if r is None or not np.any(np.isfinite(r)) else f", mean return of the last episodes {np.nanmean(r):.1f}"
    print(f"{state}: {res.reason} (epoch {res.epoch}, {res.env_steps} env steps{rtxt}); checkpoint in {run.path}/checkpoints")
    if not res.finished:
        print(f"continue with: gait-mjx train --run-dir {run.path} --resume")
    return 0
