"""The outer training loop (plain Python): epochs, stopping rules, logging and checkpoints.

It works with any :class:`gait_mjx.agents.ddpg.train.DDPGTrainer`; ``gait_mjx.training.cli`` builds the
walker's trainer and run folder around it.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any

import jax
import numpy as np

from gait_mjx.agents.ddpg.sharding import to_host, tree_to_host
from gait_mjx.training.checkpoint import Checkpointer
from gait_mjx.training.logging import RunLogger, summarize


@dataclasses.dataclass(frozen=True)
class Budget:
    total_env_steps: int = 0  # per training; 0 = none
    max_episodes: int = 0  # completed episodes per training; 0 = none
    stop_return: float | None = None  # mean over the last `window` episodes
    window: int = 100
    minutes: float = 0.0  # wall cap of this invocation's loop, from its first epoch (setup not counted); 0 = none


class DivergedError(ValueError):
    """Training produced a non-finite loss: the run stops without saving that state."""


LOSS_KEYS = ("critic_loss", "actor_loss")


def non_finite_losses(metrics: dict, updated: bool) -> list[str]:
    """The LOSS_KEYS of an epoch's host metrics that hold NaN/inf for some training; none before the first
    update (the losses are NaN by design while the buffer fills)."""
    if not updated:
        return []
    return [k for k in LOSS_KEYS if k in metrics and not np.all(np.isfinite(np.asarray(metrics[k], np.float64)))]


@dataclasses.dataclass
class LoopResult:
    ts: Any
    epoch: int
    env_steps: int
    finished: bool
    reason: str
    wall_s: float
    last: dict


def stop_reason(b: Budget, env_steps: int, episodes, episode_return) -> str | None:
    """Why the run is finished (for every training), or None. ``episodes``/``episode_return``: per training."""
    episodes = np.atleast_1d(np.asarray(episodes, dtype=np.float64))
    ret = np.atleast_1d(np.asarray(episode_return, dtype=np.float64))
    if b.stop_return is not None:
        ok = (episodes >= b.window) & np.isfinite(ret) & (ret > b.stop_return)
        if np.all(ok):
            return f"mean return of the last {b.window} episodes {np.mean(ret):.1f} > {b.stop_return:g}"
    if b.max_episodes and np.all(episodes >= b.max_episodes):
        return f"{int(np.min(episodes))} episodes >= max_episodes {b.max_episodes}"
    if b.total_env_steps and env_steps >= b.total_env_steps:
        return f"{env_steps} env steps >= total_env_steps {b.total_env_steps}"
    return None


def _host(m: dict) -> dict:
    return tree_to_host(dict(m))


def train_loop(trainer, ts, checkpointer: Checkpointer, logger: RunLogger, budget: Budget, *, start_epoch: int,
               log_every: int = 1, checkpoint_every: int = 20, meta: dict | None = None,
               wall_offset_s: float = 0.0, quality=None, eval_every: int = 0, setup_s: float = 0.0) -> LoopResult:
    """Run epochs until a stopping rule, the time cap, or Ctrl-C; a checkpoint is saved in every case.

    ``quality`` (a :class:`gait_mjx.training.quality.QualityProbe`): the actor's quality every ``eval_every``
    epochs and plain PD's once (from the first of those rollouts, which run PD beside the actor; at the start
    when ``eval_every`` is 0), logged with the epoch's record (``quality/*``, ``quality_pd/*``,
    ``quality/wall_s`` when it was known, ``setup_s`` = the invocation's time before this loop); the run
    stops when the probe's target is reached. ``wall_s`` includes the evaluations."""
    meta = dict(meta or {})
    per_epoch = trainer.cfg.steps_per_epoch * trainer.cfg.num_envs * trainer.benv.action_repeat
    epoch = start_epoch
    epoch_base = start_epoch - int(np.max(to_host(ts.epoch)))  # 0 unless the state's counter was reset
    env_steps = trainer.env_steps(ts)
    t0 = time.monotonic()
    t_last, steps_last, upd_last = t0, env_steps, int(np.max(to_host(ts.updates)))
    upd_prev = upd_last  # updates before this epoch (losses are checked once there are updates)
    last: dict = {}
    reason, finished = "", False
    pending: dict = {}  # quality keys for the next logged record
    pd_pending = False  # plain PD's quality is still to be logged, from the first evaluation of the actor
    if quality is not None:
        import jax as _jax

        pending = {"setup_s": round(setup_s, 3), "device": getattr(_jax.devices()[0], "device_kind", "cpu")}
        if eval_every > 0:
            # every evaluation rolls plain PD out beside the actor, so the first one in the loop gives PD's quality
            # too: one evaluation (a sequential rollout of the probe's length) less before the first quality
            pd_pending = True
        else:
            q0 = quality.evaluate(ts)  # plain PD's quality (the untrained actor's is not logged); compiles the probe
            pending.update({**{k: v for k, v in q0.record.items() if k.startswith("quality_pd/")},
                            "quality_pd/eval_s": q0.record["quality/eval_s"]})
            t_last = time.monotonic()  # throughput excludes the evaluation

    def save(finished: bool, reason: str):
        if any(getattr(x, "is_deleted", lambda: False)() for x in jax.tree.leaves(ts)):
            logger.write("the state was donated to an unfinished epoch; the last saved checkpoint stays the latest")
            return
        epoch = int(np.max(to_host(ts.epoch))) + epoch_base
        env_steps = trainer.env_steps(ts)
        ep, ret = last.get("_episodes", 0), last.get("_episode_return", float("nan"))
        checkpointer.save(epoch, ts, {
            **meta, "epoch": epoch, "env_steps": env_steps, "finished": finished, "reason": reason,
            "wall_s": wall_offset_s + time.monotonic() - t0, "includes_buffer": checkpointer.include_buffer,
            "episodes": np.atleast_1d(ep).tolist(), "episode_return": [None if not np.isfinite(x) else float(x) for x in np.atleast_1d(ret)],
        })

    try:
        while True:
            ts, m = trainer.epoch(ts)
            epoch += 1
            env_steps += per_epoch
            hm = _host(m)
            now = time.monotonic()
            updates = int(np.max(to_host(ts.updates)))
            bad = non_finite_losses(hm, updates > upd_prev)
            if bad:  # this state is not saved: the last good checkpoint stays the latest
                good = checkpointer.latest_epoch()
                raise DivergedError(
                    f"epoch {epoch}: non-finite {', '.join(bad)}: training diverged (lower ddpg.actor_lr/critic_lr or "
                    f"check the rewards); stopped without saving this state; the last good checkpoint is "
                    + (f"epoch {good} (resume with --resume)" if good is not None else "none (no checkpoint was saved yet)"))
            upd_prev = updates
            last = {"_episodes": hm["episodes"], "_episode_return": hm["episode_return"]}
            reason = stop_reason(budget, env_steps, hm["episodes"], hm["episode_return"])
            over_time = budget.minutes > 0 and (now - t0) >= budget.minutes * 60.0
            q = None
            if quality is not None and eval_every > 0 and epoch % eval_every == 0:
                q = quality.evaluate(ts, pd=pd_pending)
                pd_pending = False
                t_q = time.monotonic()
                pending = {**pending, **q.record, "quality/wall_s": round(wall_offset_s + t_q - t0, 3),
                           "setup_s": round(setup_s, 3)}
                if q.reached and not reason:
                    reason = (f"quality target reached: hip {q.record['quality/hip_rmse_rad']:.4f} rad, "
                              f"knee {q.record['quality/knee_rmse_rad']:.4f} rad, no fall")
            if epoch % max(1, log_every) == 0 or reason or over_time or q is not None:
                means, per = summarize(hm)
                dt = max(now - t_last, 1e-9)
                rec = {"epoch": epoch, "env_steps": env_steps, "updates": updates,
                       "wall_s": round(wall_offset_s + now - t0, 3),
                       "env_steps_per_s": (env_steps - steps_last) / dt,
                       "updates_per_s": (updates - upd_last) / dt, **means}
                if pending:
                    rec.update(pending)
                    if q is not None and q.per_training:
                        per = {**per, **q.per_training}
                    pending = {}
                logger.log(rec, per)
                logger.progress(env_steps - steps_last, rec)
                t_last, steps_last, upd_last = (time.monotonic() if q is not None else now), env_steps, updates
            if reason:
                finished = True
                break
            if over_time:
                reason = f"time cap of {budget.minutes:g} min reached"
                break
            if checkpoint_every and epoch % checkpoint_every == 0:
                save(False, "periodic")
    except KeyboardInterrupt:
        logger.write(f"interrupted at epoch {epoch}: saving a checkpoint")
        save(False, "interrupted")
        raise
    save(finished, reason)
    return LoopResult(ts, epoch, env_steps, finished, reason, wall_offset_s + time.monotonic() - t0, last)
