"""Torque-rate RMS of trained runs over perturbed starts at the nominal mass: does a run's policy change the torque
more slowly than plain PD, start for start and on average?

    python experiments/torque_rate_over_starts.py --run NAME=RUN_DIR [--run ...] [--starts 4] [--reference FILE]
        [--out experiments/results/torque_rate_over_starts_cpu.json]

Per run: its own subjects (or ``--reference``'s) at mass x1 from ``--starts`` starts of the run's env config's own
reset (seeds 1..N: random phase and reset noise, ``gait-mjx eval --perturbed-starts``'s starts), under the policy,
plain PD and PD + feedforward (the feedforward learnt by the env as the eval learns it); per walker the torque-rate
RMS at the three samplings of ``walker_metrics``' ``torque_rate_by_sampling`` and the tracking, then per subject and
controller the mean and sd over the starts, and whether the policy's mean is below PD's
(``evaluation.results.smoothness_over_starts``, the eval's statistic, on the tables' sampling).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def run_rows(run_dir: str, reference: str | None, starts: int):
    from gait_mjx.data.reference import load_references
    from gait_mjx.evaluation.metrics import mean_rmse, walker_metrics
    from gait_mjx.evaluation.plan import eval_plan, run_plan
    from gait_mjx.evaluation.results import perturbed_robustness, smoothness_over_starts
    from gait_mjx.training.run import load_trained_policy

    policy = load_trained_policy(run_dir)
    subjects = load_references(reference or f"{run_dir}/reference.json")
    plan = dataclasses.replace(eval_plan(subjects, trained_ids=[s.subject_id for s in subjects], mass_scales=(1.0,)),
                               seeds=tuple(range(1, starts + 1)), reset="training", record_qpos=False)
    by_id = {s.subject_id: s for s in subjects}
    rows, per_start = [], {}
    for r in run_plan(policy, plan, print, prefix=f"torque rate over starts, {run_dir}"):
        for i, slot in enumerate(r.slots):
            s = by_id[slot["subject_id"]]
            m = walker_metrics(r.walker(i), r.dt, plan.cycles, subject_speed_mps=s.speed_mps, subject_stride_s=s.stride_time_s)
            per_start.setdefault((slot["subject_id"], 1.0, slot["controller"]), {})[slot["seed"]] = m
            rows.append({"subject": slot["subject_id"], "controller": slot["controller"], "seed": slot["seed"],
                         "torque_rate_by_sampling": m["torque_rate_by_sampling"],
                         "hip_rad": mean_rmse(m, "hip"), "knee_rad": mean_rmse(m, "knee")})
    rp = perturbed_robustness({k: [v[sd] for sd in plan.seeds] for k, v in per_start.items()}, (1.0,), plan.seeds)
    summary = smoothness_over_starts([("run", rp)])
    for sid, row in summary["subjects"].items():  # the other two samplings' means over the starts
        for ctrl in ("policy", "pd", "pd_ff"):
            if ctrl in row:
                for k in ("control_mean", "physics"):
                    vals = [x["torque_rate_by_sampling"][k] for x in rows if x["subject"] == sid and x["controller"] == ctrl
                            and x["torque_rate_by_sampling"][k] is not None]
                    row[ctrl][f"{k}_mean"] = float(np.mean(vals)) if vals else None
    return summary, rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run", action="append", required=True, metavar="NAME=RUN_DIR", help="a trained run (repeatable)")
    ap.add_argument("--starts", type=int, default=4)
    ap.add_argument("--reference", default=None, help="subjects to roll out (default: each run's own reference.json)")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "torque_rate_over_starts_cpu.json"))
    args = ap.parse_args(argv)
    if args.starts < 1:
        raise SystemExit(f"--starts {args.starts}: give at least one start")
    from experiments._common import write_study

    summary, rows = {}, []
    for spec in args.run:
        name, _, run_dir = spec.partition("=")
        if not name or not run_dir:
            raise SystemExit(f"--run {spec!r}: expected NAME=RUN_DIR")
        t = time.time()
        s, r = run_rows(run_dir, args.reference, args.starts)
        summary[name] = {"run_dir": run_dir, **s, "elapsed_s": round(time.time() - t, 1)}
        rows += [{"run": name, **x} for x in r]
    write_study(args.out, "gait_mjx.torque_rate_over_starts/1", "torque_rate_over_starts.py", argv, args, summary, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
