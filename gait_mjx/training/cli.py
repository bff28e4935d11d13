"""``gait-mjx train``: train the DDPG residual of the walker; resume, time caps, run folders.

    gait-mjx train [--config NAME] [--set KEY=VALUE ...] [--subjects ID ...] [--reference FILE]
                   [--run-dir DIR] [--minutes M] [--per-subject] [--resume | --resume-if-exists]
"""

from __future__ import annotations

import argparse
import os
import pathlib
import time


class RunDirError(ValueError):
    """A run folder that cannot be used as asked (holds another run, or nothing to resume)."""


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
    p.add_argument("--minutes", type=float, metavar="M", help="wall-clock cap of this invocation; a checkpoint is left at the end")
    p.add_argument("--per-subject", action="store_true", help="independent agents, one per subject, in one program")
    g = p.add_mutually_exclusive_group()
    g.add_argument("--resume", action="store_true", help="continue the run in --run-dir (error if there is none)")
    g.add_argument("--resume-if-exists", action="store_true", help="continue the run in --run-dir if there is one, else start it")
    p.add_argument("--no-progress", action="store_true", help="no progress bar (logs still go to metrics.jsonl)")
    p.add_argument("--sweep", metavar="KEY=V1,V2,...", action="append", default=[],
                   help="train every combination of values (repeatable); scalar keys (learning rates, tau, discount, "
                   "noise) are vmapped in one program, shape-changing keys run as separate programs (gait_mjx/training/sweep.py)")
    p.add_argument("--seeds", type=int, metavar="N", help="with --sweep (or alone): N seeds ddpg.seed+0..N-1 per combination, vmapped")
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


def main(args: argparse.Namespace) -> int:
    t_launch = time.monotonic()
    import warnings

    warnings.filterwarnings("ignore", message=".*donated buffers.*")
    _enable_compile_cache()

    import jax
    import numpy as np

    from gait_mjx.config import ConfigError, apply_overrides, load_config, save_config
    from gait_mjx.data.reference import default_reference_path, load_references, save_references
    from gait_mjx.training.checkpoint import CheckpointError, Checkpointer, latest_epoch
    from gait_mjx.configs import build_config, default_config_name
    from gait_mjx.training.config import (
        TrainConfig,
        checkpoint_differences,
        config_fingerprint,
        flat_config,
        incompatible_differences,
    )
    from gait_mjx.training.logging import RunLogger
    from gait_mjx.training.loop import Budget, stop_reason, train_loop
    from gait_mjx.training.run import make_trainer

    overrides = list(args.set or [])
    if args.subjects:
        overrides.append("run.subjects=" + ",".join(args.subjects))
    if args.per_subject:
        overrides.append("run.per_subject=true")
    if args.minutes is not None and args.minutes < 0:
        raise ConfigError(f"--minutes must be >= 0, got {args.minutes}")
    if getattr(args, "sweep", None) or getattr(args, "seeds", None) is not None:
        from gait_mjx.training.sweep import run_sweep

        return run_sweep(args, overrides, t_launch)

    run_dir = pathlib.Path(args.run_dir) if args.run_dir else None
    if run_dir is None:
        if args.resume or args.resume_if_exists:
            raise RunDirError("--resume needs --run-dir DIR")
        name = args.config or default_config_name()
        run_dir = pathlib.Path("runs") / f"{name}-{time.strftime('%Y%m%d-%H%M%S')}"
    if run_dir.exists() and not run_dir.is_dir():
        raise RunDirError(f"--run-dir {run_dir} is a file, not a folder")
    cfg_path = run_dir / "config.json"
    existing_epoch = latest_epoch(run_dir) if run_dir.is_dir() else None
    existing = cfg_path.is_file() or existing_epoch is not None
    resume = bool(args.resume or (args.resume_if_exists and existing))
    if existing and not resume:
        raise RunDirError(
            f"{run_dir} already holds a training run ({'checkpoint at epoch ' + str(existing_epoch) if existing_epoch is not None else 'config.json, no checkpoint yet'}); pass --resume to continue it "
            "or choose another --run-dir (nothing was overwritten)"
        )
    if args.resume and not existing:
        raise RunDirError(f"{run_dir}: no run to resume (no config.json or checkpoints/)")

    if resume:
        if not cfg_path.is_file():
            raise RunDirError(f"{run_dir} has checkpoints but no config.json; cannot tell how it was trained")
        stored = load_config(TrainConfig, cfg_path)
        if args.config:
            cfg = build_config(args.config, overrides)
        else:
            cfg = apply_overrides(stored, overrides).validate()
        bad = incompatible_differences(stored, cfg)
        if bad:
            raise ConfigError(
                f"{run_dir} was trained with config {stored.name!r}; the requested config differs in {', '.join(bad)} "
                "(only budgets and logging may change on resume); use another --run-dir for a new run"
            )
        ref_path = run_dir / "reference.json"
        subjects = load_references(ref_path)
        if args.reference:
            given = load_references(args.reference)
            by_id = {s.subject_id: s for s in given}
            same = all(s.subject_id in by_id and np.allclose(by_id[s.subject_id].joint_coeffs, s.joint_coeffs)
                       and np.allclose(by_id[s.subject_id].height_coeffs, s.height_coeffs) for s in subjects)
            if not same:
                raise ConfigError(f"--reference {args.reference} differs from the reference {run_dir} was trained on "
                                  f"({ref_path}); use another --run-dir for a new run")
    else:
        cfg = build_config(args.config, overrides)
        ref_path = pathlib.Path(args.reference) if args.reference else default_reference_path()
        subjects = load_references(ref_path, list(cfg.run.subjects) or None)

    budget = Budget(
        total_env_steps=cfg.run.total_env_steps, max_episodes=cfg.run.max_episodes, stop_return=cfg.run.stop_return,
        window=cfg.ddpg.episode_window, minutes=cfg.run.minutes if args.minutes is None else args.minutes,
    )
    fingerprint = config_fingerprint(cfg)
    ckpt_meta = None
    if resume and existing_epoch is not None:
        ck = Checkpointer(run_dir, cfg.run.keep_checkpoints, cfg.run.checkpoint_buffer)
        try:
            ckpt_meta = ck.latest_meta()  # the newest readable meta; the state is verified when restored
        finally:
            ck.close()
        done = stop_reason(budget, int(ckpt_meta["env_steps"]), ckpt_meta.get("episodes", [0]),
                           [np.nan if x is None else x for x in ckpt_meta.get("episode_return", [None])])
        if done:
            print(f"{run_dir}: training is finished ({done}; epoch {ckpt_meta['epoch']}, {ckpt_meta['env_steps']} env steps). "
                  f"Nothing to do; evaluate it with: gait-mjx eval --run-dir {run_dir}")
            return 0
        if ckpt_meta.get("fingerprint") != fingerprint:
            saved = ckpt_meta.get("config") or {}
            keys = checkpoint_differences(saved, cfg)
            detail = f"differs in {', '.join(keys[:8])}" if saved else "differs (config.json edited, or the code's defaults changed)"
            raise CheckpointError(
                f"{run_dir}/checkpoints/{existing_epoch} was saved under another config: the config now {detail}; "
                "not resuming (use another --run-dir for a new run)"
            )

    t_build = time.monotonic()
    trainer = make_trainer(cfg, subjects)
    print(f"gait-mjx train: config {cfg.name!r}, {len(subjects)} subject(s) {[s.subject_id for s in subjects]}, "
          f"{trainer.num_trainings} training(s) x {cfg.ddpg.num_envs} walkers, backend {jax.default_backend()}, run {run_dir}")

    run_dir.mkdir(parents=True, exist_ok=True)
    save_config(cfg, cfg_path)
    if not resume or not (run_dir / "reference.json").is_file():
        save_references(run_dir / "reference.json", subjects, source=str(ref_path))

    ck = Checkpointer(run_dir, cfg.run.keep_checkpoints, cfg.run.checkpoint_buffer)
    meta = {"fingerprint": fingerprint, "config": flat_config(cfg), "config_name": cfg.name, "observation_size": trainer.observation_size,
            "action_size": trainer.action_size, "num_trainings": trainer.num_trainings,
            "subjects": [s.subject_id for s in subjects]}
    if ckpt_meta is not None:
        abstract = trainer.abstract_state()
        fresh = jax.tree.map(lambda x: jax.numpy.zeros(x.shape, x.dtype), abstract.buffer)
        ts, ckpt_meta = ck.restore(abstract, fresh_buffer=fresh)  # the newest intact checkpoint (damaged ones set aside)
        start_epoch, wall0 = int(ckpt_meta["epoch"]), float(ckpt_meta.get("wall_s", 0.0))
        print(f"resuming from epoch {start_epoch} ({ckpt_meta['env_steps']} env steps)")
    else:
        ts = trainer.init()
        start_epoch, wall0 = 0, 0.0
    print(f"compiling the training epoch (first epoch; setup {time.monotonic() - t_build:.1f} s so far) ...")
    probe = None
    if cfg.run.eval_every_epochs > 0:
        from gait_mjx.training.quality import make_quality_probe

        probe = make_quality_probe(cfg, subjects, trainer)
    logger = RunLogger(run_dir, budget.total_env_steps, trainer.env_steps(ts), progress=not args.no_progress,
                       resume_epoch=start_epoch)  # one record per epoch: later ones are redone
    try:
        res = train_loop(trainer, ts, ck, logger, budget, start_epoch=start_epoch, log_every=cfg.run.log_every_epochs,
                         checkpoint_every=cfg.run.checkpoint_every_epochs, meta=meta, wall_offset_s=wall0,
                         quality=probe, eval_every=cfg.run.eval_every_epochs, setup_s=time.monotonic() - t_launch)
    finally:
        logger.close()
        ck.close()
    state = "finished" if res.finished else "stopped"
    r = res.last.get("_episode_return")
    r = None if r is None else np.asarray(r, dtype=float)
    rtxt = "" if r is None or not np.any(np.isfinite(r)) else f", mean return of the last episodes {np.nanmean(r):.1f}"
    print(f"{state}: {res.reason} (epoch {res.epoch}, {res.env_steps} env steps{rtxt}); checkpoint in {run_dir}/checkpoints")
    if not res.finished:
        print(f"continue with: gait-mjx train --run-dir {run_dir} --resume")
    return 0
