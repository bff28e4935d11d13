"""Raw environment throughput: env steps/s against batch size on the device JAX runs on, and the
MuJoCo C rate of the same walker beside it. Writes experiments/results/bench_env_<device>.json.

    # here (CPU, small batches)
    JAX_PLATFORMS=cpu .venv/bin/python experiments/bench_env.py --batch-sizes 1,8,32,128
    # on a GPU (only jax, mujoco, mujoco-mjx, brax, flax needed)
    python experiments/bench_env.py --batch-sizes 1024,4096,16384,65536,131072 --steps 100

Each timing runs ``--steps`` control steps (one jitted ``lax.scan`` of brax's wrapped env: vmap over
subjects x mass scales, EpisodeWrapper, AutoReset, uniform random actions) and takes the best of
``--repeats``; compile time is reported apart. One env step = ``sim.substeps`` physics steps (PD at the
physics rate). MuJoCo C: (a) one walker stepped by ``CWalker.control_step`` (the same control law in
NumPy, one thread, Python overhead included), (b) bare ``mj_step`` calls with fixed torques (one
thread), both as env steps/s.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import re
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def reference_subjects(reference: str | None):
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.synthetic import synthetic_subjects

    path = pathlib.Path(reference) if reference else default_reference_path()
    if path.is_file():
        return load_references(path), str(path)
    if reference:
        raise OSError(f"{reference}: no such reference file")
    return synthetic_subjects(5), "synthetic (gait_mjx.envs.synthetic)"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch-sizes", default="1,8,32,128", help="comma-separated batch sizes")
    ap.add_argument("--steps", type=int, default=50, help="control steps per timed call (one scan)")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--reference", default=None, help="reference file (default: the shipped one, else synthetic)")
    ap.add_argument("--mass-scales", default="1.0", help="comma-separated link-mass scales")
    ap.add_argument("--c-seconds", type=float, default=2.0, help="simulated seconds for the MuJoCo C rates")
    ap.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent / "results"))
    ap.add_argument("--tag", default="", help="appended to the output file name")
    ap.add_argument("--env", choices=("rehab", "default"), default="rehab",
                    help="base env config: the named configs' rig (rehab_env_config) or the env defaults (overground)")
    ap.add_argument("overrides", nargs="*", help="env config overrides key=value (e.g. sim.iterations=4)")
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import mujoco
    import numpy as np

    from gait_mjx.config import apply_overrides, to_dict
    from gait_mjx.envs.mujoco_c import CWalker
    from gait_mjx.envs.walker_env import WalkerEnv, default_env_config, wrap_for_training

    from gait_mjx.training.config import rehab_env_config

    base = rehab_env_config() if args.env == "rehab" else default_env_config()
    cfg = apply_overrides(base, args.overrides)
    subjects, ref_src = reference_subjects(args.reference)
    scales = tuple(float(x) for x in args.mass_scales.split(","))
    env = WalkerEnv(cfg, subjects, mass_scales=scales)
    dev = jax.devices()[0]
    device = getattr(dev, "device_kind", dev.platform) or dev.platform
    print(f"device: {device} ({dev.platform}); {env.n_combinations} walker combinations; reference: {ref_src}", flush=True)

    results = []
    for b in [int(x) for x in args.batch_sizes.split(",") if x.strip()]:
        venv = wrap_for_training(env, b)
        reset = jax.jit(venv.reset)

        @jax.jit
        def run(state, key):
            def body(carry, _):
                s, k = carry
                k, ka = jax.random.split(k)
                a = jax.random.uniform(ka, (b, env.action_size), minval=-1.0, maxval=1.0)
                s = venv.step(s, a)
                return (s, k), s.done.sum()

            (s, _), falls = jax.lax.scan(body, (state, key), None, length=args.steps)
            return s, falls.sum()

        t0 = time.perf_counter()
        state = reset(jax.random.split(jax.random.PRNGKey(0), b))
        jax.block_until_ready(state.obs)
        t_reset = time.perf_counter() - t0
        t0 = time.perf_counter()
        state, falls = run(state, jax.random.PRNGKey(1))
        jax.block_until_ready(state.obs)
        t_compile = time.perf_counter() - t0
        best = float("inf")
        for r in range(args.repeats):
            t0 = time.perf_counter()
            state, falls = run(state, jax.random.PRNGKey(2 + r))
            jax.block_until_ready(state.obs)
            best = min(best, time.perf_counter() - t0)
        finite = bool(np.all(np.isfinite(np.asarray(state.obs))))
        row = {
            "batch": b,
            "env_steps_per_s": b * args.steps / best,
            "physics_steps_per_s": b * args.steps * env.substeps / best,
            "ms_per_batched_step": 1e3 * best / args.steps,
            "reset_compile_s": t_reset,
            "step_compile_and_first_run_s": t_compile,
            "falls_in_last_call": int(falls),
            "finite": finite,
        }
        results.append(row)
        print(json.dumps(row), flush=True)

    # MuJoCo C, the same walker (first combination)
    cw = CWalker(env)
    s0 = jax.jit(env.reset)(jax.random.PRNGKey(0))
    n_ctrl = int(round(args.c_seconds / env.dt))
    cw.set_state(s0)
    t0 = time.perf_counter()
    for i in range(n_ctrl):
        if i % 50 == 0:
            cw.set_state(s0)  # keep it from falling for the whole run (falls are cheap, not representative)
        cw.control_step(np.zeros(env.action_size))
    c_ctrl = n_ctrl / (time.perf_counter() - t0)
    m, d = cw.model, cw.data
    cw.set_state(s0)
    d.ctrl[:] = 0.0
    n_phys = n_ctrl * env.substeps
    t0 = time.perf_counter()
    for i in range(n_phys):
        mujoco.mj_step(m, d)
    c_phys = n_phys / (time.perf_counter() - t0)
    c = {
        "control_law_env_steps_per_s_1_thread": c_ctrl,
        "bare_mj_step_physics_steps_per_s_1_thread": c_phys,
        "bare_mj_step_env_steps_per_s_1_thread": c_phys / env.substeps,
        "host_cpu_count": os.cpu_count(),
        "note": "C rates are for one thread; multiply by cores for an ideal CPU pool",
    }
    print(json.dumps({"mujoco_c": c}), flush=True)

    out_dir = pathlib.Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    slug = re.sub(r"[^A-Za-z0-9]+", "_", device).strip("_").lower() or dev.platform
    path = out_dir / f"bench_env_{slug}{('_' + args.tag) if args.tag else ''}.json"
    doc = {
        "what": "WalkerEnv raw throughput (brax training wrap, random actions) vs batch, and MuJoCo C",
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "device": device,
        "platform": dev.platform,
        "host": platform.node(),
        "versions": {"jax": jax.__version__, "mujoco": mujoco.__version__, "python": platform.python_version()},
        "reference": ref_src,
        "subjects": [s.subject_id for s in subjects],
        "mass_scales": list(scales),
        "combinations": env.n_combinations,
        "steps_per_call": args.steps,
        "repeats": args.repeats,
        "control_dt_s": env.dt,
        "substeps": env.substeps,
        "env_config": to_dict(cfg),
        "base_env": args.env,
        "overrides": args.overrides,
        "results": results,
        "mujoco_c": c,
    }
    path.write_text(json.dumps(doc, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
