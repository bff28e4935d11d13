"""Trunk-harness stiffness against the bent-over gait: PD + feedforward from perturbed starts, and at phase 0.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/harness_stiffness.py [--settings 300:30,1000:100,3000:300]
        [--seeds 6] [--subjects ID ...]

For each (stiffness N*m/rad : damping N*m*s/rad) of the trunk harness (``env.support.pitch_*``), on the named
configs' rig otherwise:

* the feedforward is learnt as the env learns it (ILC on the C twin at nominal mass, the MJX check);
* at phase 0 (the evaluation's deterministic reset), plain PD and PD + feedforward with a zero residual run
  12 s on the MuJoCo C twin: hip / knee RMSE after 2 s and the torque-rate RMS (control-rate samples, as
  ``gait-mjx eval``);
* from ``--seeds`` perturbed starts per subject and link-mass scale (0.95 / 1 / 1.05: the training env's own
  reset, a random phase and reset noise, as ``gait-mjx eval --perturbed-starts``), PD + feedforward runs
  16.7 s on the MJX walker: hip / knee RMSE after 3 s and the largest trunk pitch. A start is *bad* when its
  hip RMSE exceeds 0.05 rad or it falls: the walker has left the gait (at 300 N*m/rad: bent forward at the
  trunk by ~0.45 rad, hips at their torque limit, still walking).

Writes experiments/results/harness_stiffness_<device>.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import device_kind, results_path, score_pd_ff  # noqa: E402

BAD_HIP_RMSE_RAD = 0.05
MASS_SCALES = (0.95, 1.0, 1.05)


def parse_settings(text: str) -> list[tuple[float, float]]:
    out = []
    for item in text.split(","):
        try:
            k, c = (float(x) for x in item.split(":"))
        except ValueError:
            raise SystemExit(f"--settings: expected STIFFNESS:DAMPING,..., got {item!r}")
        out.append((k, c))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--settings", default="300:30,1000:100,3000:300")
    ap.add_argument("--seeds", type=int, default=6, help="perturbed starts per subject and mass scale")
    ap.add_argument("--subjects", nargs="+", default=None, help="subject ids (default: the shipped default set)")
    ap.add_argument("--out", default=None, help="output JSON (default experiments/results/harness_stiffness_<device>.json)")
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np

    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.rollouts import eval_env_config
    from gait_mjx.training.config import rehab_env_config

    subjects = load_references(default_reference_path(), args.subjects)
    results = []
    for k, c in parse_settings(args.settings):
        cfg = apply_overrides(rehab_env_config(), [f"support.pitch_stiffness_nm_per_rad={k}",
                                                   f"support.pitch_damping_nms_per_rad={c}"])
        t0 = time.monotonic()
        env = WalkerEnv(cfg, subjects, MASS_SCALES)
        learn_s = time.monotonic() - t0
        plain = WalkerEnv(apply_overrides(eval_env_config(cfg), ["control.feedforward_iterations=0"]), subjects, (1.0,))
        starts = plain.feedforward_start_states(range(len(subjects)), twin=plain)  # the evaluation's phase-0 reset
        phase0 = []
        for ci, s in enumerate(subjects):
            row = {"subject": s.subject_id, "ilc_kept_iteration": env.feedforward_results[s.subject_id].best_iteration}
            for name, ff in (("pd", None), ("pd_ff", env.feedforward_coeffs[s.subject_id])):
                row[name] = score_pd_ff(plain, ci, starts[ci], ff, seconds=12.0, transient_s=2.0)
            phase0.append(row)
            print(json.dumps({"stiffness": k, **row}), flush=True)

        slots = [(ci, seed) for ci in range(len(env.combinations)) for seed in range(1, args.seeds + 1)]
        sys_v = jax.tree.map(lambda *x: jnp.stack(x), *[env.combination_sys(ci) for ci, _ in slots])
        keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(seed), ci) for ci, seed in slots])
        state = jax.jit(jax.vmap(env.reset_with_sys))(sys_v, keys)
        hk, hr = env.layout.tracked_qpos, env.layout.tracked_ref
        zero = jnp.zeros((len(slots), env.action_size), jnp.float32)

        def body(st, _):
            ns = jax.vmap(env.step_with_sys)(sys_v, st, zero)
            e = ns.pipeline_state.qpos[:, hk] - ns.info["q_ref"][:, hr]
            return ns, (jnp.square(e), ns.pipeline_state.qpos[:, 2], ns.done)

        steps, skip = int(round(16.7 / env.dt)), int(round(3.0 / env.dt))
        _, (sq, pitch, done) = jax.jit(lambda s: jax.lax.scan(body, s, None, length=steps))(state)
        sq, pitch, done = np.asarray(sq), np.asarray(pitch), np.asarray(done)
        starts = []
        for j, (ci, seed) in enumerate(slots):
            si, scale = env.combinations[ci]
            rm = np.sqrt(sq[skip:, j].mean(axis=0))
            hip, knee, fell = float(rm[[0, 2]].mean()), float(rm[[1, 3]].mean()), bool(done[:, j].max() > 0)
            starts.append({"subject": env.subjects[si].subject_id, "mass_scale": scale, "seed": seed, "hip_rmse_rad": hip,
                           "knee_rmse_rad": knee, "max_abs_trunk_pitch_rad": float(np.abs(pitch[skip:, j]).max()),
                           "fell": fell, "bad": bool(fell or hip > BAD_HIP_RMSE_RAD)})
        bad = [s for s in starts if s["bad"]]
        print(f"harness {k}:{c}: bad starts {len(bad)} of {len(starts)}: "
              f"{[(s['subject'], s['mass_scale'], s['seed'], round(s['hip_rmse_rad'], 3)) for s in bad]}", flush=True)
        results.append({"stiffness_nm_per_rad": k, "damping_nms_per_rad": c, "learn_s": learn_s, "phase0": phase0,
                        "perturbed_starts": starts, "bad_starts": len(bad)})

    out = pathlib.Path(args.out) if args.out else results_path("harness_stiffness", device_kind())
    out.parent.mkdir(parents=True, exist_ok=True)
    from gait_mjx.io_atomic import write_text

    write_text(out, json.dumps({
        "what": "trunk-harness stiffness: PD + feedforward (zero residual) at phase 0 on the C twin and from "
                "perturbed starts on the MJX walker",
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "mass_scales": list(MASS_SCALES), "seeds": args.seeds, "bad_hip_rmse_rad": BAD_HIP_RMSE_RAD,
        "settings": results}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
