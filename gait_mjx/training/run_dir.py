"""A run folder as an object: its paths, the config and reference it holds, the rules for starting or resuming a
run in it, and its checkpoints' metadata. ``gait-mjx train`` (and each program of a sweep) is built on it:

    run = RunDir.for_command(args.run_dir, args.config)        # runs/<config>-<time> without --run-dir
    resume = run.resume_policy(args.resume, args.resume_if_exists)
    cfg, subjects, ref_path = run.config_and_subjects(resume, args.config, overrides, args.reference)
    meta = run.resume_meta(cfg) if resume else None              # the newest checkpoint's meta, this config's
    run.write_inputs(cfg, subjects, ref_path)                    # config.json, reference.json
    result = run.train(trainer, cfg, subjects, budget_of(cfg), resume_meta=meta)

A folder holds ``config.json``, ``reference.json``, ``metrics.jsonl``, ``tb/`` and ``checkpoints/`` (Orbax,
``gait_mjx.training.checkpoint``). Every refusal is a one-line ``RunDirError`` / ``ConfigError`` /
``CheckpointError`` raised before anything is written.
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any, Sequence


class RunDirError(ValueError):
    """A run folder that cannot be used as asked (holds another run, or nothing to resume)."""


def budget_of(cfg, minutes: float | None = None):
    """The stopping rules of ``cfg.run`` (``minutes``: the command line's wall cap, else the config's)."""
    from gait_mjx.training.loop import Budget

    return Budget(total_env_steps=cfg.run.total_env_steps, max_episodes=cfg.run.max_episodes,
                  stop_return=cfg.run.stop_return, window=cfg.ddpg.episode_window,
                  minutes=cfg.run.minutes if minutes is None else minutes)


def run_meta(cfg, trainer, subjects: Sequence, **extra: Any) -> dict[str, Any]:
    """What every checkpoint of a run keeps besides the state (the loop adds epoch, steps, wall time)."""
    from gait_mjx.training.config import config_fingerprint, flat_config
    from gait_mjx.training.devices import mesh_record

    return {"fingerprint": config_fingerprint(cfg), "config": flat_config(cfg), "config_name": cfg.name,
            "observation_size": trainer.observation_size, "action_size": trainer.action_size,
            "num_trainings": trainer.num_trainings, **mesh_record(getattr(trainer, "mesh", None)), **extra,
            "subjects": [s.subject_id for s in subjects]}


@dataclasses.dataclass(frozen=True)
class RunDir:
    path: pathlib.Path

    def __post_init__(self):
        object.__setattr__(self, "path", pathlib.Path(self.path))

    @classmethod
    def for_command(cls, run_dir: str | None, config_name: str | None, prefix: str = "") -> "RunDir":
        """``run_dir``, or a new ``runs/<prefix><config>-<time>`` (the default config's name without one)."""
        if run_dir:
            return cls(pathlib.Path(run_dir))
        from gait_mjx.configs import default_config_name

        name = config_name or default_config_name()
        return cls(pathlib.Path("runs") / f"{prefix}{name}-{time.strftime('%Y%m%d-%H%M%S')}")

    @property
    def config_path(self) -> pathlib.Path:
        return self.path / "config.json"

    @property
    def reference_path(self) -> pathlib.Path:
        return self.path / "reference.json"

    def latest_epoch(self) -> int | None:
        """The newest checkpoint's epoch (None without one)."""
        from gait_mjx.training.checkpoint import latest_epoch

        return latest_epoch(self.path) if self.path.is_dir() else None

    # ------------------------------------------------------------------ the rules
    def resume_policy(self, resume: bool, resume_if_exists: bool, named: bool = True) -> bool:
        """Whether the command continues the run here (``--resume``, ``--resume-if-exists``); RunDirError for a
        folder that holds another run (without ``--resume``), or nothing to resume. ``named``: the folder
        was given (``--run-dir``); a default one cannot be resumed."""
        if not named and (resume or resume_if_exists):
            raise RunDirError("--resume needs --run-dir DIR")
        if self.path.exists() and not self.path.is_dir():
            raise RunDirError(f"--run-dir {self.path} is a file, not a folder")
        epoch = self.latest_epoch()
        existing = self.config_path.is_file() or epoch is not None
        wanted = bool(resume or (resume_if_exists and existing))
        if existing and not wanted:
            held = f"checkpoint at epoch {epoch}" if epoch is not None else "config.json, no checkpoint yet"
            raise RunDirError(f"{self.path} already holds a training run ({held}); pass --resume to continue it "
                              "or choose another --run-dir (nothing was overwritten)")
        if resume and not existing:
            raise RunDirError(f"{self.path}: no run to resume (no config.json or checkpoints/)")
        return wanted

    def config_and_subjects(self, resume: bool, config_name: str | None, overrides: Sequence[str],
                            reference: str | None = None):
        """(TrainConfig, subjects, reference path) of a new run (the named config, the reference file) or of
        the run here (its config.json with the overrides, which may change only ``RESUMABLE_KEYS``, and its
        reference.json, which a given ``reference`` must equal)."""
        from gait_mjx.config import ConfigError, apply_overrides, load_config
        from gait_mjx.configs import build_config
        from gait_mjx.data.reference import default_reference_path, load_references
        from gait_mjx.training.config import TrainConfig, incompatible_differences

        if not resume:
            cfg = build_config(config_name, list(overrides))
            ref_path = pathlib.Path(reference) if reference else default_reference_path()
            return cfg, load_references(ref_path, list(cfg.run.subjects) or None), ref_path
        if not self.config_path.is_file():
            raise RunDirError(f"{self.path} has checkpoints but no config.json; cannot tell how it was trained")
        stored = load_config(TrainConfig, self.config_path)
        cfg = build_config(config_name, list(overrides)) if config_name else apply_overrides(stored, list(overrides)).validate()
        bad = incompatible_differences(stored, cfg)
        if bad:
            raise ConfigError(
                f"{self.path} was trained with config {stored.name!r}; the requested config differs in {', '.join(bad)} "
                "(only budgets and logging may change on resume); use another --run-dir for a new run"
            )
        subjects = load_references(self.reference_path)
        if reference and not _same_subjects(load_references(reference), subjects):
            raise ConfigError(f"--reference {reference} differs from the reference {self.path} was trained on "
                              f"({self.reference_path}); use another --run-dir for a new run")
        return cfg, subjects, self.reference_path

    def resume_meta(self, cfg) -> dict | None:
        """The newest readable checkpoint meta (the state is verified when restored), None without checkpoints;
        CheckpointError when it was saved under a config that differs from ``cfg`` beyond ``RESUMABLE_KEYS``."""
        from gait_mjx.training.checkpoint import CheckpointError, Checkpointer
        from gait_mjx.training.config import checkpoint_differences, config_fingerprint

        epoch = self.latest_epoch()
        if epoch is None:
            return None
        ck = Checkpointer(self.path, cfg.run.keep_checkpoints, cfg.run.checkpoint_buffer)
        try:
            meta = ck.read_meta()
        finally:
            ck.close()
        if meta.get("fingerprint") != config_fingerprint(cfg) and finished_reason(cfg, meta) is None:
            saved = meta.get("config") or {}
            keys = checkpoint_differences(saved, cfg)
            detail = f"differs in {', '.join(keys[:8])}" if saved else "differs (config.json edited, or the code's defaults changed)"
            raise CheckpointError(f"{self.path}/checkpoints/{epoch} was saved under another config: the config now {detail}; "
                                  "not resuming (use another --run-dir for a new run)")
        return meta

    # ------------------------------------------------------------------ writing and training
    def write_inputs(self, cfg, subjects: Sequence, ref_path: pathlib.Path, keep_reference: bool = False) -> None:
        """config.json (always: a resumed run's budgets may change) and reference.json (unless ``keep_reference``
        and it is there)."""
        from gait_mjx.config import save_config
        from gait_mjx.data.reference import save_references

        self.path.mkdir(parents=True, exist_ok=True)
        save_config(cfg, self.config_path)
        if not (keep_reference and self.reference_path.is_file()):
            save_references(self.reference_path, subjects, source=str(ref_path))

    def checkpointer(self, cfg):
        from gait_mjx.training.checkpoint import Checkpointer

        return Checkpointer(self.path, cfg.run.keep_checkpoints, cfg.run.checkpoint_buffer)

    def train(self, trainer, cfg, subjects: Sequence, budget, *, resume_meta: dict | None = None, ts=None,
              meta: dict | None = None, progress: bool = True, launched: float | None = None,
              built: float | None = None, log=print, compiler=None):
        """Train here until a stopping rule (``gait_mjx.training.loop.train_loop``): from the newest intact
        checkpoint when ``resume_meta`` is given, else from ``ts`` (default ``trainer.init()``), with the
        in-training quality probe of ``run.eval_every_epochs``. ``launched``: ``time.monotonic()`` when the
        work of this run began (its log's ``setup_s`` counts from there); ``built``: when building the trainer
        began (announces the compilation with the setup time so far); ``compiler``: the probe's first
        compile goes through it (``gait_mjx.training.precompile``). Returns the LoopResult."""
        from gait_mjx.training.devices import is_primary
        from gait_mjx.training.logging import RunLogger
        from gait_mjx.training.loop import train_loop
        from gait_mjx.training.quality import make_quality_probe

        ck = self.checkpointer(cfg)
        try:
            if resume_meta is not None:
                abstract = trainer.abstract_state()  # on a mesh: the shardings the checkpoint is restored into
                ts, saved = ck.restore(abstract, fresh_buffer=trainer.empty_buffer())  # the newest intact one (damaged set aside)
                start_epoch, wall0 = int(saved["epoch"]), float(saved.get("wall_s", 0.0))
                log(f"resuming from epoch {start_epoch} ({saved['env_steps']} env steps)")
            else:
                t_init = time.monotonic()
                ts = trainer.init() if ts is None else ts
                start_epoch, wall0 = 0, 0.0
                if launched is not None:
                    import jax

                    jax.block_until_ready(ts)
                    log(f"setup: trainer built {t_init - launched:.1f} s after launch, state initialised in "
                        f"{time.monotonic() - t_init:.1f} s")
            if built is not None:
                ff = getattr(getattr(trainer, "env", None), "feedforward_timing_s", None) or {}
                if ff:  # where the setup went: the feedforward's learning is most of it on a GPU host
                    log("feedforward: " + ", ".join(f"{k[:-2]} {v:.1f} s" for k, v in ff.items())
                        + " (ILC on the C twin; check on the MJX walker, its compile included)")
                log(f"compiling the training epoch (first epoch; setup {time.monotonic() - built:.1f} s so far) ...")
            t_probe = time.monotonic()
            probe = make_quality_probe(cfg, subjects, trainer) if cfg.run.eval_every_epochs > 0 else None
            if probe is not None:
                probe.set_compiler(compiler)
                if launched is not None:
                    log(f"setup: quality probe built in {time.monotonic() - t_probe:.1f} s")
            if is_primary():
                logger = RunLogger(self.path, budget.total_env_steps, trainer.env_steps(ts), progress=progress,
                                   resume_epoch=start_epoch)  # one record per epoch: later ones are redone
            else:  # the other processes of a multi-host run train and checkpoint alongside, silently
                logger = _SilentLogger()
            if launched is not None and built is not None:
                log(f"setup: the loop starts {time.monotonic() - launched:.1f} s after launch")
            try:
                return train_loop(trainer, ts, ck, logger, budget, start_epoch=start_epoch, log_every=cfg.run.log_every_epochs,
                                  checkpoint_every=cfg.run.checkpoint_every_epochs, meta=meta or run_meta(cfg, trainer, subjects),
                                  wall_offset_s=wall0, quality=probe, eval_every=cfg.run.eval_every_epochs,
                                  setup_s=0.0 if launched is None else time.monotonic() - launched)
            finally:
                logger.close()
        finally:
            ck.close()


class _SilentLogger:
    """RunLogger's interface, writing nothing (processes other than 0 of a multi-host run)."""

    def log(self, record, per_training=None) -> None:
        pass

    def progress(self, env_steps_delta, record) -> None:
        pass

    def write(self, text: str) -> None:
        pass

    def close(self) -> None:
        pass


def _same_subjects(given: Sequence, trained: Sequence) -> bool:
    import numpy as np

    by_id = {s.subject_id: s for s in given}
    return all(s.subject_id in by_id and np.allclose(by_id[s.subject_id].joint_coeffs, s.joint_coeffs)
               and np.allclose(by_id[s.subject_id].height_coeffs, s.height_coeffs) for s in trained)


def finished_reason(cfg, meta: dict) -> str | None:
    """Why the run whose newest checkpoint has ``meta`` is finished under ``cfg``'s budget, or None."""
    import numpy as np

    from gait_mjx.training.loop import stop_reason

    return stop_reason(budget_of(cfg), int(meta["env_steps"]), meta.get("episodes", [0]),
                       [np.nan if x is None else x for x in meta.get("episode_return", [None])])
