"""Where the setup of `gait-mjx train` goes, piece by piece, on this machine (no compile cache).

    python experiments/setup_profile.py [--config gpu] [--cpu-feedforward] [--placeholder] [--out PATH]

Times: the env build (start states = the reset's compile, the ILC
on the MuJoCo C twin, the MJX check of every ILC iteration), the trainer build, the
training epoch's compile (ahead of time, ``jit.lower().compile()``) and its first run, the quality probe's
env build, and its first evaluation (compile + rollout). ``--cpu-feedforward`` also builds the env once more
with JAX's CPU device as the default (the start states and the check on the host's CPU), to compare.
``--epoch-only`` stops after the epoch; ``--start-states`` first times the ILC's start states on JAX's CPU
device and then on the default one (each a cold compile). ``--placeholder``: the env with a stand-in feedforward instead of the ILC's (``gait_mjx.training.precompile``:
the same programs), for the compile times alone; the epoch's and the probe's lowering (Python tracing) and
XLA compile are then timed apart. The environment's ``XLA_FLAGS`` and ``CUDA_MODULE_LOADING`` are recorded
(compile options to compare: run it once per setting, each in a fresh process without a compile cache).
Writes experiments/results/setup_profile_<device>.json (or ``--out``).
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from experiments._common import config_and_subjects, device_kind, write_results  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--config", default="gpu")
    ap.add_argument("--set", action="append", default=[], help="KEY=VALUE config override")
    ap.add_argument("--cpu-feedforward", action="store_true")
    ap.add_argument("--placeholder", action="store_true", help="a stand-in feedforward (no ILC): compile times alone")
    ap.add_argument("--epoch-only", action="store_true", help="stop after the training epoch (no quality probe)")
    ap.add_argument("--start-states", action="store_true", help="first time the ILC's start states (the twin's jitted "
                    "reset, every subject) on JAX's CPU device, then on the default one")
    ap.add_argument("--out")
    args = ap.parse_args()
    t_import = time.monotonic()
    import jax

    from gait_mjx.training.quality import make_quality_probe
    from gait_mjx.training.run import make_env, make_trainer

    name, cfg, subjects = config_and_subjects(args.config, args.set)
    doc: dict = {"config": name, "overrides": args.set, "device": device_kind(), "cpu_count": os.cpu_count(),
                 "import_s": round(time.monotonic() - t_import, 2), "placeholder": bool(args.placeholder),
                 "xla_flags": os.environ.get("XLA_FLAGS", ""), "cuda_module_loading": os.environ.get("CUDA_MODULE_LOADING", "")}

    def timed(key, fn, arrays: bool = False):
        """Run ``fn``, record its seconds under ``key``; ``arrays``: it returns device arrays, waited for."""
        t = time.monotonic()
        out = fn()
        if arrays:
            jax.block_until_ready(out)
        doc[key] = round(time.monotonic() - t, 2)
        print(f"{key}: {doc[key]} s", flush=True)
        return out

    if args.cpu_feedforward:
        with jax.default_device(jax.devices("cpu")[0]):
            env_cpu = timed("env_build_cpu_device_s", lambda: make_env(cfg, subjects))
        doc["feedforward_cpu_device_s"] = {k: round(v, 2) for k, v in env_cpu.feedforward_timing_s.items()}
        del env_cpu
    if args.start_states:  # where the ILC's start states are cheapest to compute (the first thing the setup waits for)
        from gait_mjx.training.precompile import placeholder_env

        pl = placeholder_env(cfg, subjects)
        twin, nominal = pl.feedforward_twin(), [pl.nominal_combination(i) for i in range(len(subjects))]
        for dev_name, dev in (("cpu", jax.devices("cpu")[0]), ("default", jax.devices()[0])):
            with jax.default_device(dev):
                timed(f"start_states_{dev_name}_s", lambda: pl.feedforward_start_states(nominal, twin))
    if args.placeholder:
        from gait_mjx.training.precompile import placeholder_env

        env = timed("env_build_s", lambda: placeholder_env(cfg, subjects))
    else:
        env = timed("env_build_s", lambda: make_env(cfg, subjects))
        doc["feedforward_s"] = {k: round(v, 2) for k, v in env.feedforward_timing_s.items()}
    trainer = timed("trainer_build_s", lambda: make_trainer(cfg, subjects, env=env))
    if args.placeholder:  # lowering (tracing) and XLA's compile apart
        lowered = timed("epoch_lower_s", trainer.lower_epoch)
        compiled = timed("epoch_xla_compile_s", lowered.compile)
        trainer.compile_epoch(lambda name, low, key=None: compiled)
        doc["epoch_compile_s"] = round(doc["epoch_lower_s"] + doc["epoch_xla_compile_s"], 2)
    else:
        doc["epoch_compile_s"] = round(trainer.compile_epoch(), 2)  # ahead of time, from the state's shapes
    print(f"epoch_compile_s: {doc['epoch_compile_s']} s", flush=True)
    ts = timed("init_s", lambda: trainer.init(), arrays=True)
    ts, _ = timed("first_epoch_s", lambda: trainer.epoch(ts), arrays=True)  # the compiled epoch's first run
    ts, _ = timed("second_epoch_s", lambda: trainer.epoch(ts), arrays=True)  # (the epoch donates its input state)
    if args.epoch_only:
        print(doc, flush=True)
        write_results(doc, args.out, "setup_profile", doc["device"])
        return
    probe = timed("probe_build_s", lambda: make_quality_probe(cfg, subjects, trainer))
    if args.placeholder:
        p_low = timed("probe_lower_s", lambda: probe.lower(ts.actor_params, ts.normalizer))
        p_exe = timed("probe_xla_compile_s", p_low.compile)
        probe.compile(ts.actor_params, ts.normalizer, lambda name, low, key=None: p_exe)
    t = time.monotonic()
    q = probe.evaluate(ts)
    doc["probe_first_eval_s"] = round(time.monotonic() - t, 2)
    t = time.monotonic()
    probe.evaluate(ts, pd=False)
    doc["probe_second_eval_s"] = round(time.monotonic() - t, 2)
    doc["probe_pd"] = {k: v for k, v in q.record.items() if k in ("quality_pd/hip_rmse_rad", "quality_pd/knee_rmse_rad")}
    print(doc, flush=True)
    write_results(doc, args.out, "setup_profile", doc["device"])


if __name__ == "__main__":
    main()
