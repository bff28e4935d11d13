"""Throughput of the DDPG training epoch: environment steps/s and gradient updates/s for a config.

    .venv/bin/python experiments/bench_train.py [--config gpu] [--set KEY=VALUE ...] [--epochs 5]
        [--sweep-updates 1,4,8] [--out FILE]

Builds the walker trainer exactly as `gait-mjx train` does (shipped subjects, the config's walkers),
compiles one epoch (timed apart), then times --epochs epochs after the replay buffer holds
learning_starts transitions (so updates run). With --sweep-updates it repeats the measurement for each
updates_per_step value (one compile each), which is how the gpu config's ratio was chosen. Writes JSON to
experiments/results/bench_train_<config>_<device>.json (device kind in the name and the file).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import platform
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def bench(cfg, subjects, epochs: int) -> dict:
    import jax
    import numpy as np

    from gait_mjx.training.run import make_trainer

    t0 = time.perf_counter()
    trainer = make_trainer(cfg, subjects)
    ts = trainer.init()
    jax.block_until_ready(ts)
    t_init = time.perf_counter() - t0
    per_epoch_env = cfg.ddpg.steps_per_epoch * cfg.ddpg.num_envs * trainer.num_trainings
    t0 = time.perf_counter()
    ts, m = trainer.epoch(ts)
    jax.block_until_ready(m)
    t_compile = time.perf_counter() - t0
    # fill the buffer up to learning_starts so the timed epochs include updates
    warm = 0
    while int(np.min(jax.device_get(ts.buffer.size))) < max(cfg.ddpg.learning_starts, cfg.ddpg.batch_size) and warm < 1000:
        ts, m = trainer.epoch(ts)
        warm += 1
    jax.block_until_ready(ts)
    u0 = int(np.sum(jax.device_get(ts.updates)))
    t0 = time.perf_counter()
    for _ in range(epochs):
        ts, m = trainer.epoch(ts)
    jax.block_until_ready(ts)
    dt = time.perf_counter() - t0
    u1 = int(np.sum(jax.device_get(ts.updates)))
    return {
        "updates_per_step": cfg.ddpg.updates_per_step,
        "num_envs": cfg.ddpg.num_envs,
        "num_trainings": trainer.num_trainings,
        "batch_size": cfg.ddpg.batch_size,
        "steps_per_epoch": cfg.ddpg.steps_per_epoch,
        "init_s": t_init,
        "first_epoch_s (compile + run)": t_compile,
        "warmup_epochs": warm,
        "timed_epochs": epochs,
        "timed_s": dt,
        "env_steps_per_s": epochs * per_epoch_env / dt,
        "updates_per_s": (u1 - u0) / dt,
        "transitions_per_update": per_epoch_env / max((u1 - u0) / max(epochs, 1), 1e-9),
        "last_metrics": {k: float(np.mean(np.asarray(v))) for k, v in jax.device_get(m).items()},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="named config (default: gpu on a GPU, else cpu)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--epochs", type=int, default=5)
    ap.add_argument("--sweep-updates", default="", help="comma-separated updates_per_step values to compare")
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)

    import jax

    from experiments._common import config_and_subjects, device_kind, write_results

    name, cfg, subjects = config_and_subjects(a.config, a.set)
    device = device_kind()
    values = [int(x) for x in a.sweep_updates.split(",") if x.strip()] or [cfg.ddpg.updates_per_step]
    runs = []
    for k in values:
        c = dataclasses.replace(cfg, ddpg=dataclasses.replace(cfg.ddpg, updates_per_step=k))
        r = bench(c, subjects, a.epochs)
        runs.append(r)
        print(f"updates_per_step {k}: {r['env_steps_per_s']:.0f} env steps/s, {r['updates_per_s']:.1f} updates/s "
              f"(compile+first epoch {r['first_epoch_s (compile + run)']:.1f} s)", flush=True)
    res = {
        "config": name, "overrides": a.set, "backend": jax.default_backend(), "device": device,
        "device_count": jax.device_count(), "host": platform.node(), "cpu_count": __import__("os").cpu_count(),
        "jax": jax.__version__, "subjects": [s.subject_id for s in subjects], "runs": runs,
        "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
    }
    write_results(res, a.out, f"bench_train_{name}", device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
