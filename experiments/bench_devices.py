"""Training throughput on 1..N devices at a fixed per-device walker count (weak scaling), one row per count.

    .venv/bin/python experiments/bench_devices.py [--config cpu] [--walkers-per-device 8] [--batch-per-device 64]
        [--buffer-per-device 75000] [--counts 1,2,4] [--epochs 5] [--set KEY=VALUE ...] [--host-devices 4]
        [--same-total-reference] [--out FILE]

For each device count n the walker trainer is built as ``gait-mjx train --devices n`` builds it
(``make_trainer(devices=n)``: one training, walkers and replay buffer split over n devices, parameters
replicated, gradients averaged), with n x the per-device walkers, mini-batch and replay capacity, so every
device does the same work at every n. It compiles one epoch (timed apart), fills the buffer to
``learning_starts`` (= the global mini-batch), then times ``--epochs`` epochs: env steps/s, gradient updates/s
(each over the n-times larger batch), transitions sampled per s, and the scaling efficiency
``env_steps_per_s(n) / (n * env_steps_per_s(1))``. ``--same-total-reference`` adds one device at the largest
count's sizes (what splitting the same work costs). Writes experiments/results/bench_devices_<device>.json,
``num_devices`` in every row.

``--host-devices K`` (CPU only) sets ``XLA_FLAGS=--xla_force_host_platform_device_count=K`` before JAX starts:
K "devices" that share this machine's cores. Such rows measure what partitioning costs (collectives,
per-device dispatch) on one CPU, not a scaling: the file says so (``host_devices_forced``).
"""

from __future__ import annotations

import argparse
import os
import pathlib
import platform
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def bench_one(cfg, subjects, n: int, epochs: int) -> dict:
    import jax
    import numpy as np

    from gait_mjx.agents.ddpg.sharding import to_host
    from gait_mjx.training.run import make_trainer

    t0 = time.perf_counter()
    trainer = make_trainer(cfg, subjects, devices=n)
    ts = trainer.init()
    jax.block_until_ready(ts)
    t_build = time.perf_counter() - t0
    t0 = time.perf_counter()
    ts, m = trainer.epoch(ts)
    jax.block_until_ready(m)
    t_compile = time.perf_counter() - t0
    warm = 1
    while int(np.min(to_host(ts.buffer.size))) < max(cfg.ddpg.learning_starts, cfg.ddpg.batch_size) and warm < 1000:
        ts, m = trainer.epoch(ts)
        warm += 1
    ts, m = trainer.epoch(ts)  # one epoch with updates before the clock (the update branch's first run)
    jax.block_until_ready(ts)
    u0 = int(np.sum(to_host(ts.updates)))
    t0 = time.perf_counter()
    for _ in range(epochs):
        ts, m = trainer.epoch(ts)
    jax.block_until_ready(ts)
    dt = time.perf_counter() - t0
    u1 = int(np.sum(to_host(ts.updates)))
    env_steps = epochs * cfg.ddpg.steps_per_epoch * cfg.ddpg.num_envs * trainer.num_trainings
    ups = (u1 - u0) / dt
    return {
        "num_devices": n, "mesh": None if trainer.mesh is None else dict(trainer.mesh.shape),
        "num_envs": cfg.ddpg.num_envs, "walkers_per_device": cfg.ddpg.num_envs // n, "batch_size": cfg.ddpg.batch_size,
        "buffer_size": cfg.ddpg.buffer_size, "updates_per_step": cfg.ddpg.updates_per_step,
        "steps_per_epoch": cfg.ddpg.steps_per_epoch, "timed_epochs": epochs, "warm_epochs": warm + 1,
        "build_s": round(t_build, 3), "compile_s": round(t_compile, 3), "epoch_s": round(dt / epochs, 4),
        "env_steps_per_s": env_steps / dt, "updates_per_s": ups, "transitions_sampled_per_s": ups * cfg.ddpg.batch_size,
        "updates_in_timed_epochs": u1 - u0,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--config", default=None, help="named config (default: gpu on a GPU, else cpu)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="config override (repeatable)")
    ap.add_argument("--walkers-per-device", type=int, default=8)
    ap.add_argument("--batch-per-device", type=int, default=64)
    ap.add_argument("--buffer-per-device", type=int, default=75_000)
    ap.add_argument("--counts", default=None, help="device counts, e.g. 1,2,4,8 (default: 1..all visible)")
    ap.add_argument("--epochs", type=int, default=5, help="timed epochs per count")
    ap.add_argument("--host-devices", type=int, default=None, help="CPU: force this many host devices (XLA_FLAGS)")
    ap.add_argument("--same-total-reference", action="store_true",
                    help="also time one device at the largest count's walkers, batch and buffer (row 'reference'): "
                    "what splitting the same work costs, apart from doing more of it")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    forced = args.host_devices is not None
    if forced:
        if "jax" in sys.modules:
            raise SystemExit("--host-devices must be applied before JAX starts")
        os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={args.host_devices}").strip()

    import jax

    from experiments._common import config_and_subjects, device_kind, write_results

    devices = jax.devices()
    counts = [int(c) for c in args.counts.split(",")] if args.counts else list(range(1, len(devices) + 1))
    kind = device_kind()
    rows = []
    name = None
    for n in counts:
        W, B, C = args.walkers_per_device * n, args.batch_per_device * n, args.buffer_per_device * n
        overrides = [*args.set, f"ddpg.num_envs={W}", f"ddpg.batch_size={B}", f"ddpg.buffer_size={C}",
                     f"ddpg.learning_starts={B}"]
        name, cfg, subjects = config_and_subjects(args.config, overrides)
        row = bench_one(cfg, subjects, n, args.epochs)
        rows.append(row)
        print(f"{n} device(s): {W} walkers, batch {B}: {row['env_steps_per_s']:.0f} env steps/s, "
              f"{row['updates_per_s']:.1f} updates/s (compile {row['compile_s']:.1f} s)", flush=True)
    if args.same_total_reference and counts:
        n = max(counts)
        overrides = [*args.set, f"ddpg.num_envs={args.walkers_per_device * n}", f"ddpg.batch_size={args.batch_per_device * n}",
                     f"ddpg.buffer_size={args.buffer_per_device * n}", f"ddpg.learning_starts={args.batch_per_device * n}"]
        name, cfg, subjects = config_and_subjects(args.config, overrides)
        ref = bench_one(cfg, subjects, 1, args.epochs)
        ref["reference"] = f"one device with the {n}-device row's walkers, batch and buffer"
        print(f"reference, 1 device: {cfg.ddpg.num_envs} walkers, batch {cfg.ddpg.batch_size}: "
              f"{ref['env_steps_per_s']:.0f} env steps/s, {ref['updates_per_s']:.1f} updates/s", flush=True)
    else:
        ref = None
    base = next((r for r in rows if r["num_devices"] == 1), None)
    for r in rows:
        r["efficiency_env_steps"] = None if base is None else r["env_steps_per_s"] / (r["num_devices"] * base["env_steps_per_s"])
        r["efficiency_samples"] = None if base is None else (
            r["transitions_sampled_per_s"] / (r["num_devices"] * base["transitions_sampled_per_s"]))
    platform_name = devices[0].platform
    note = ("CPU host devices forced by XLA_FLAGS=--xla_force_host_platform_device_count: they share this machine's "
            f"{os.cpu_count()} cores, so these rows measure the partitioned program's overhead on one CPU (collectives, "
            "per-device dispatch), NOT a multi-device scaling") if (forced and platform_name == "cpu") else (
            f"{len(devices)} {kind} device(s) of one host" if jax.process_count() == 1 else
            f"{len(devices)} {kind} device(s) over {jax.process_count()} processes")
    doc = {"what": "weak scaling of gait-mjx train: fixed walkers, mini-batch and replay per device",
           "device": kind, "platform": platform_name, "visible_devices": len(devices), "host_devices_forced": forced,
           "note": note, "config": name, "overrides": args.set, "walkers_per_device": args.walkers_per_device,
           "batch_per_device": args.batch_per_device, "buffer_per_device": args.buffer_per_device,
           "jax": jax.__version__, "python": platform.python_version(), "cpu_count": os.cpu_count(),
           "load_avg_1_5_15": list(os.getloadavg()) if hasattr(os, "getloadavg") else None, "rows": rows,
           "same_total_reference": ref}
    write_results(doc, args.out, "bench_devices", "cpu" if platform_name == "cpu" else kind)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
