"""Does a subject's rollout depend on which walkers share its vmapped batch? One subject at mass x1 (policy and plain
PD), evaluated alone (2 walkers) and beside every subject x mass scale of the run (the eval's batch of the training
subjects, 3 x 5 x 2 walkers), from the eval's deterministic start.

    python experiments/batch_dependence.py RUN_DIR [--subject 2014007] [--mass-scales K ...]
        [--out experiments/results/batch_dependence_cpu.json]

Per controller: the first control step at which the two rollouts differ in any bit (joint angles, applied torque),
the largest difference, and the evaluation's numbers (hip / knee per-cycle RMSE, torque-rate RMS at the tables'
sampling) from each batch.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--subject", default="2014007")
    ap.add_argument("--mass-scales", type=float, nargs="+", default=None, help="default: the eval's (plan.default_mass_scales)")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "batch_dependence_cpu.json"))
    args = ap.parse_args(argv)
    from experiments._common import write_study
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation import rollouts as RO
    from gait_mjx.evaluation.metrics import CycleConfig, mean_rmse, torque_rate_all, walker_metrics
    from gait_mjx.evaluation.plan import default_mass_scales, plan_env_config
    from gait_mjx.training.run import load_trained_policy

    policy = load_trained_policy(args.run_dir)
    subjects = list(policy.subjects)
    ids = [s.subject_id for s in subjects]
    if args.subject not in ids:
        raise SystemExit(f"--subject {args.subject!r}: the run's subjects are {ids}")
    env = WalkerEnv(plan_env_config(policy.env_config, "deterministic"), subjects,
                    tuple(args.mass_scales) if args.mass_scales else default_mass_scales())
    cycles = CycleConfig()
    steps = RO.rollout_steps([s.stride_time_s for s in subjects], env.dt, cycles)
    mine = [c for c, (si, k) in enumerate(env.combinations) if ids[si] == args.subject and k == 1.0]
    if not mine:
        raise SystemExit(f"--mass-scales {args.mass_scales}: include 1.0 (the subject is compared at the nominal mass)")
    factory = RO.policy_act_factory(policy)
    batches = {"alone": mine, "beside_all": list(range(env.n_combinations))}
    out = {name: RO.run_rollouts(env, None, steps, controllers=("policy", "pd"), act_factory=factory, combinations=c)
           for name, c in batches.items()}
    s = subjects[ids.index(args.subject)]
    summary, rows = {"subject": args.subject, "steps": steps, "walkers": {k: 2 * len(v) for k, v in batches.items()}}, []
    for ctrl in ("policy", "pd"):
        sig = {name: r.walker(r.index(args.subject, 1.0, ctrl)) for name, r in out.items()}
        a, b = sig["alone"], sig["beside_all"]
        differs = np.flatnonzero(np.any((a["q"] != b["q"]).reshape(steps, -1), axis=1)
                                 | np.any((a["torque_nm"] != b["torque_nm"]).reshape(steps, -1), axis=1))
        row = {"controller": ctrl, "first_differing_step": int(differs[0]) if differs.size else None,
               "max_abs_q_diff_rad": float(np.max(np.abs(a["q"] - b["q"]))),
               "max_abs_torque_diff_nm": float(np.max(np.abs(a["torque_nm"] - b["torque_nm"])))}
        for name, w in sig.items():
            m = walker_metrics(w, env.dt, cycles, subject_speed_mps=s.speed_mps, subject_stride_s=s.stride_time_s)
            row[name] = {"torque_rate": torque_rate_all(m), "hip_rad": mean_rmse(m, "hip"),
                         "knee_rad": mean_rmse(m, "knee")}
        rows.append(row)
        summary[ctrl] = row
    write_study(args.out, "gait_mjx.batch_dependence/1", "batch_dependence.py", argv, args, summary, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
