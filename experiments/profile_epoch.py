"""Where a DDPG training epoch spends its time: each part of one agent step timed on its own.

    .venv/bin/python experiments/profile_epoch.py [--config gpu] [--set KEY=VALUE ...] [--steps 50] [--out FILE]

For the config's walkers and batch, each part below is one jitted ``lax.scan`` of ``--steps`` iterations,
compiled first (compile time reported apart), then timed as the best of ``--repeats`` calls:

* ``env_step``   the batched env step alone (zero actions, no resets);
* ``reset``      one fresh reset of every walker (the auto-reset computes one when any walker is done);
* ``collect``    the training epoch with no gradient updates (actor, noise, env, auto-reset, replay insert);
* ``updates``    ``updates_per_step`` gradient updates per iteration on a filled buffer, without the env;
* ``epoch``      the full training epoch as ``gait-mjx train`` runs it.

Per agent step: epoch ~ collect + updates if nothing else costs; collect ~ env_step (+ reset) if collection
has no overhead. Writes JSON (milliseconds per agent step of all walkers, rates) to --out or
experiments/results/profile_epoch_<config>_<device>.json.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def _report(name: str, part: dict) -> None:
    print(f"{name}: " + ", ".join(f"{k} {v:.4g}" if isinstance(v, float) else f"{k} {v}" for k, v in part.items()), flush=True)


def _time(fn, args, repeats: int) -> tuple[float, float]:
    """(compile + first call s, best of ``repeats`` calls s) of a jitted fn."""
    import jax

    t0 = time.perf_counter()
    jax.block_until_ready(fn(*args))
    first = time.perf_counter() - t0
    best = float("inf")
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - t0)
    return first, best


def profile(cfg, subjects, steps: int, repeats: int) -> dict:
    import jax
    import jax.numpy as jnp
    import numpy as np

    from gait_mjx.training.run import make_trainer

    d = cfg.ddpg
    ready = max(d.learning_starts, d.batch_size)
    cfg_epoch = dataclasses.replace(cfg, ddpg=dataclasses.replace(d, steps_per_epoch=steps))
    cfg_collect = dataclasses.replace(cfg, ddpg=dataclasses.replace(d, steps_per_epoch=steps, updates_per_step=0))
    trainer = make_trainer(cfg_epoch, subjects)
    collector = make_trainer(cfg_collect, subjects)
    benv, sys_v, n = trainer.benv, trainer.sys_v, d.num_envs
    out: dict = {"steps_per_call": steps, "num_envs": n, "batch_size": d.batch_size,
                 "updates_per_step": d.updates_per_step, "buffer_size": d.buffer_size}

    # env step alone
    s0 = jax.jit(benv.reset)(sys_v, jax.random.PRNGKey(0))
    zeros = jnp.zeros((n, trainer.action_size), jnp.float32)

    @jax.jit
    def env_scan(sys_v, s):
        def f(s, _):
            ns = benv.step(sys_v, s, zeros)
            return ns.replace(done=jnp.zeros_like(ns.done)), ns.reward

        return jax.lax.scan(f, s, None, length=steps)[1]

    c, b = _time(env_scan, (sys_v, s0), repeats)
    out["env_step"] = {"compile_s": c, "ms_per_step": 1e3 * b / steps}
    _report("env_step", out["env_step"])

    @jax.jit
    def reset_scan(sys_v, key):
        def f(acc, k):
            return acc + jnp.sum(benv.reset(sys_v, k).obs), None

        return jax.lax.scan(f, jnp.zeros(()), jax.random.split(key, steps))[0]

    c, b = _time(reset_scan, (sys_v, jax.random.PRNGKey(1)), repeats)
    out["reset"] = {"compile_s": c, "ms_per_step": 1e3 * b / steps}
    _report("reset", out["reset"])

    # collection: fill the buffer past learning_starts with the no-update epoch (also times it)
    ts = collector.init()
    t0 = time.perf_counter()
    ts, _ = collector.epoch(ts)
    jax.block_until_ready(ts)
    c = time.perf_counter() - t0
    best = float("inf")
    k = 0
    while k < repeats or int(ts.buffer.size) < ready:
        t0 = time.perf_counter()
        ts, _ = collector.epoch(ts)
        jax.block_until_ready(ts)
        best = min(best, time.perf_counter() - t0)
        k += 1
    out["collect"] = {"compile_s": c, "ms_per_step": 1e3 * best / steps, "epochs_run": k + 1}
    _report("collect", out["collect"])

    # gradient updates alone, on the filled buffer
    K = max(d.updates_per_step, 1)
    upd_trainer = trainer if d.updates_per_step > 0 else make_trainer(
        dataclasses.replace(cfg_epoch, ddpg=dataclasses.replace(cfg_epoch.ddpg, updates_per_step=1)), subjects)

    fields = upd_trainer.LEARNER_FIELDS

    def upd_scan(ts, key):
        # carries only the learner (as the epoch does); the buffer is a loop invariant
        def f(learner, k):
            nts, info = upd_trainer.gradient_updates(ts.replace(**learner), k)
            return {f: getattr(nts, f) for f in fields}, info["critic_loss"]

        learner, loss = jax.lax.scan(f, {f: getattr(ts, f) for f in fields}, jax.random.split(key, steps))
        return learner["updates"], loss

    upd = jax.jit(upd_scan)
    c, b = _time(upd, (ts, jax.random.PRNGKey(2)), repeats)
    out["updates"] = {"compile_s": c, "ms_per_step": 1e3 * b / steps, "ms_per_update": 1e3 * b / (steps * K),
                      "updates_per_step": K}
    _report("updates", out["updates"])

    # the full epoch
    if d.updates_per_step > 0:
        t0 = time.perf_counter()
        ts, m = trainer.epoch(ts)
        jax.block_until_ready(ts)
        c = time.perf_counter() - t0
        best = float("inf")
        for _ in range(repeats):
            t0 = time.perf_counter()
            ts, m = trainer.epoch(ts)
            jax.block_until_ready(ts)
            best = min(best, time.perf_counter() - t0)
        out["epoch"] = {"compile_s": c, "ms_per_step": 1e3 * best / steps,
                        "critic_loss": float(np.asarray(m["critic_loss"]))}
        _report("epoch", out["epoch"])
    ms = {k: v["ms_per_step"] for k, v in out.items() if isinstance(v, dict) and "ms_per_step" in v}
    step_ms = ms.get("epoch", ms["collect"])
    out["summary"] = {
        "env_steps_per_s": 1e3 * n / step_ms,
        "updates_per_s": 1e3 * d.updates_per_step / step_ms,
        "raw_env_steps_per_s": 1e3 * n / ms["env_step"],
        "collect_overhead_ms": ms["collect"] - ms["env_step"],
        "epoch_minus_collect_minus_updates_ms": (ms["epoch"] - ms["collect"] - ms["updates"]) if "epoch" in ms else None,
    }
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default=None, help="named config (default: gpu on a GPU, else cpu)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    ap.add_argument("--steps", type=int, default=50, help="agent steps per timed call")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default=None, help="JSON file to write")
    a = ap.parse_args(argv)

    import jax

    from experiments._common import config_and_subjects, device_kind, write_results

    name, cfg, subjects = config_and_subjects(a.config, a.set)
    device = device_kind()
    res = {"config": name, "overrides": a.set, "backend": jax.default_backend(), "device": device,
           "jax": jax.__version__, "time": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
           **profile(cfg, subjects, a.steps, a.repeats)}
    print(json.dumps(res, indent=1), flush=True)
    write_results(res, a.out, f"profile_epoch_{name}", device)
    return 0


if __name__ == "__main__":
    sys.exit(main())
