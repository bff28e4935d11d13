"""Choose the MJX solver options (timestep / control sub-steps, Newton iterations, line-search iterations)
by a measurement: accuracy against a fine reference setting, stability, and speed.
Writes experiments/results/solver_choice_<device>.json.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/solver_choice.py

For each candidate: ``--batch`` walkers (all subjects, same reset keys for every candidate) run 1 s of the
PD law from reference-state initialisation, with the trunk harness and 30 % body-weight support so that
most stay up for the whole second. Against the reference setting (timestep 0.5 ms, 10 Newton iterations,
20 line-search iterations) it reports the RMS hip/knee angle difference over the steps where both are
up, the fall-time difference, the deepest heel/toe penetration, non-finite states, and env steps/s of the
batch on this device (best of 3 after compiling). The choice: the fastest candidate with RMS difference
< 0.02 rad, penetration within 5 mm of the reference setting's (the soft default contact, solref 0.02 s,
lets the heel/toe spheres sink ~2 cm at impacts even at 0.5 ms), and no non-finite state.
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import re
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

REFERENCE = (0.0005, 10, 20)
CANDIDATES = [
    (0.002, 1, 4),
    (0.002, 2, 2),
    (0.002, 2, 4),
    (0.002, 4, 8),
    (0.001, 2, 4),
    (0.005, 2, 4),
    (0.005, 4, 8),
]


RULE = "fastest with rms < 0.02 rad vs the reference, penetration < the reference setting's + 5 mm, finite"


def choose(rows: list[dict]) -> list[dict]:
    """Candidates passing RULE (rows[0] is the reference setting)."""
    pen0 = rows[0]["max_penetration_mm_while_up"]
    return [
        r for r in rows[1:]
        if r["finite"] and r["rms_hip_knee_diff_vs_reference_rad"] < 0.02 and r["max_penetration_mm_while_up"] < pen0 + 5.0
    ]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--batch", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=1.0)
    ap.add_argument("--reference", default=None)
    ap.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent / "results"))
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np
    from brax.envs.wrappers.training import DomainRandomizationVmapWrapper, VmapWrapper

    from gait_mjx.config import apply_overrides
    from gait_mjx.envs.walker_env import WalkerEnv, default_env_config

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    from bench_env import reference_subjects

    subjects, ref_src = reference_subjects(args.reference)
    dev = jax.devices()[0]
    device = getattr(dev, "device_kind", dev.platform) or dev.platform
    base = ["support.fraction=0.3", "support.pitch_stiffness_nm_per_rad=300", "support.pitch_damping_nms_per_rad=30",
            "control.residual_scale_nm=0"]

    def run(ts, it, ls):
        cfg = apply_overrides(default_env_config(), base + [f"sim.timestep_s={ts}", f"sim.iterations={it}", f"sim.ls_iterations={ls}"])
        env = WalkerEnv(cfg, subjects)
        rfn = env.randomization_fn(args.batch)
        venv = DomainRandomizationVmapWrapper(env, rfn) if rfn is not None else VmapWrapper(env)
        n = int(round(args.seconds / env.dt))

        @jax.jit
        def rollout(key):
            s = venv.reset(jax.random.split(key, args.batch))

            def body(s, _):
                s = venv.step(s, jnp.zeros((args.batch, env.action_size)))
                d = s.pipeline_state
                pen = jnp.min(d.site_xpos[:, env.layout.contact_sites, 2], axis=-1) - env.config.model.contact_radius_m
                return s, (s.done, d.qpos, pen)

            _, out = jax.lax.scan(body, s, None, length=n)
            return out

        t0 = time.perf_counter()
        out = jax.block_until_ready(rollout(jax.random.PRNGKey(0)))
        compile_s = time.perf_counter() - t0
        best = float("inf")
        for _ in range(3):
            t0 = time.perf_counter()
            jax.block_until_ready(rollout(jax.random.PRNGKey(0)))
            best = min(best, time.perf_counter() - t0)
        done, qpos, pen = (np.asarray(x) for x in out)
        return {"done": done, "qpos": qpos, "pen": pen, "steps_per_s": args.batch * n / best, "compile_s": compile_s, "dt": env.dt}

    ref = run(*REFERENCE)
    rows = []
    for cand in [REFERENCE] + CANDIDATES:
        r = ref if cand == REFERENCE else run(*cand)
        fell_r = ref["done"] > 0
        fell_c = r["done"] > 0
        n = fell_r.shape[0]
        first_r = np.where(fell_r.any(0), fell_r.argmax(0), n)
        first_c = np.where(fell_c.any(0), fell_c.argmax(0), n)
        both = np.arange(n)[:, None] < np.minimum(first_r, first_c)[None, :]
        hk = [3, 4, 6, 7]
        diff = (r["qpos"][..., hk] - ref["qpos"][..., hk]) ** 2
        rms = float(np.sqrt((diff.mean(-1) * both).sum() / max(both.sum(), 1)))
        up = np.arange(n)[:, None] < first_c[None, :]
        row = {
            "timestep_s": cand[0], "substeps": int(round(r["dt"] / cand[0])), "iterations": cand[1], "ls_iterations": cand[2],
            "rms_hip_knee_diff_vs_reference_rad": rms,
            "mean_abs_fall_step_diff": float(np.abs(first_r - first_c).mean()),
            "survived_fraction": float((first_c == n).mean()),
            "max_penetration_mm_while_up": float(-1e3 * np.min(np.where(up, r["pen"], 0.0))),
            "finite": bool(np.all(np.isfinite(r["qpos"]))),
            "env_steps_per_s": r["steps_per_s"],
            "compile_s": r["compile_s"],
        }
        rows.append(row)
        print(json.dumps(row), flush=True)
    ok = choose(rows)
    choice = max(ok, key=lambda r: r["env_steps_per_s"]) if ok else None
    print("choice:", json.dumps(choice))
    out_dir = pathlib.Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    slug = re.sub(r"[^A-Za-z0-9]+", "_", device).strip("_").lower()
    path = out_dir / f"solver_choice_{slug}.json"
    path.write_text(json.dumps({
        "what": "MJX solver options: accuracy vs a fine reference, stability, speed",
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "device": device, "reference_setting": REFERENCE, "batch": args.batch, "seconds": args.seconds,
        "reference": ref_src, "conditions": base, "rows": rows,
        "rule": RULE, "choice": choice,
    }, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
