"""PD + feedforward from the evaluation's perturbed starts, cycle by cycle: is a start's worse mass change a
transient or another gait?

    python experiments/perturbed_start_cycles.py [--run-dir runs/default] [--variant NAME=KEY=VALUE[,KEY=VALUE]] ...
        [--out experiments/results/perturbed_start_cycles_cpu.json]

``gait-mjx eval --perturbed-starts 3``'s layout exactly (the run's subjects x the CPU's mass scales 0.9..1.1,
seeds 1..3, the env config's own noisy reset: a walker's start key is fold_in(seed, its subject x mass
combination), so these are the eval's starts), PD + feedforward only (the residual off; the feedforward learnt by
the env as the eval learns it). Per variant (env overrides on the run's env config; "base" = none): each
walker's per-cycle hip / knee RMSE over the kept cycles, and the eval's summary, the worst change at +-5 % mass
of the mean over starts against x1's mean over starts.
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


def variant_rows(policy, subjects, overrides: list[str]):
    from gait_mjx.config import apply_overrides
    from gait_mjx.evaluation.metrics import walker_metrics
    from gait_mjx.evaluation.plan import eval_plan, perturbed_plan, run_plan

    if overrides:
        policy = dataclasses.replace(policy, env_config=apply_overrides(policy.env_config, overrides))
    plan = perturbed_plan(eval_plan(subjects, trained_ids=[s.subject_id for s in subjects], perturbed_starts=3))
    plan = dataclasses.replace(plan, controllers=("pd_ff",))
    by_id = {s.subject_id: s for s in subjects}
    rows = []
    for r in run_plan(policy, plan, print, prefix="perturbed starts, pd_ff"):
        for i, slot in enumerate(r.slots):
            s = by_id[slot["subject_id"]]
            m = walker_metrics(r.walker(i), r.dt, plan.cycles, subject_speed_mps=s.speed_mps, subject_stride_s=s.stride_time_s)
            pc = m["rmse_per_cycle_rad"]
            rows.append({"subject": slot["subject_id"], "mass_scale": slot["mass_scale"], "seed": slot["seed"],
                         "hip_per_cycle_rad": pc["hip"], "knee_per_cycle_rad": pc["knee"],
                         "hip_rad": float(np.mean(pc["hip"])), "knee_rad": float(np.mean(pc["knee"]))})
    return rows, plan.seeds


def worst_change(rows, seeds) -> dict:
    """The eval's "over perturbed starts" statistic (``evaluation.results.perturbed_robustness``, the function
    ``gait-mjx eval`` reports it with) of PD + ff's rows: per joint the worst change at the +-5 % scales of the mean
    over starts against x1's, with where it is, and x1's mean over subjects."""
    from gait_mjx.evaluation.results import perturbed_robustness

    per_start, by_seed = {}, {}
    for r in rows:  # the fields of walker_metrics that the statistic reads: rmse_rad[joint] = (mean over cycles, sd)
        by_seed.setdefault((r["subject"], r["mass_scale"], "pd_ff"), {})[r["seed"]] = {
            "rmse_rad": {"hip": (r["hip_rad"], 0.0), "knee": (r["knee_rad"], 0.0)}}
    for key, m in by_seed.items():
        per_start[key] = [m.get(sd) for sd in seeds]
    scales = sorted({r["mass_scale"] for r in rows})
    res = perturbed_robustness(per_start, scales, seeds)
    out = {}
    for joint in ("hip", "knee"):
        worst = res["worst_change_pct_within_5pct"]["pd_ff"][joint]
        where = next(f"{sid} x{ms}" for sid, by_ctrl in res["subjects"].items() for ms in (0.95, 1.05)
                     if str(ms) in by_ctrl["pd_ff"] and by_ctrl["pd_ff"][str(ms)]["change_pct"][joint] == worst)
        out[joint] = {"change_pct": float(worst), "where": where}
    out["x1_mean_over_subjects_rad"] = {
        joint: float(np.mean([by_ctrl["pd_ff"]["1.0"]["rmse_mean_rad"][joint] for by_ctrl in res["subjects"].values()]))
        for joint in ("hip", "knee")}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--run-dir", default=str(ROOT / "runs" / "default"))
    ap.add_argument("--variant", action="append", default=[],
                    help="NAME=KEY=VALUE[,KEY=VALUE...] env overrides (repeatable); 'base' (none) always runs first")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "perturbed_start_cycles_cpu.json"))
    args = ap.parse_args(argv)
    from experiments._common import write_study
    from gait_mjx.data.reference import load_references
    from gait_mjx.training.run import load_trained_policy

    variants = {"base": []}
    for v in args.variant:
        name, _, rest = v.partition("=")
        if not name or not rest:
            raise SystemExit(f"--variant {v!r}: expected NAME=KEY=VALUE[,KEY=VALUE...]")
        variants[name] = rest.split(",")
    policy = load_trained_policy(args.run_dir)
    subjects = load_references(f"{args.run_dir}/reference.json")
    summary, rows = {}, []
    for name, overrides in variants.items():
        t = time.time()
        vrows, seeds = variant_rows(policy, subjects, overrides)
        summary[name] = {"overrides": overrides, "worst_change_within_5pct": worst_change(vrows, seeds),
                         "elapsed_s": round(time.time() - t, 1)}
        rows += [{"variant": name, **r} for r in vrows]
    write_study(args.out, "gait_mjx.perturbed_start_cycles/1", "perturbed_start_cycles.py", argv, args, summary, rows)
    return 0


if __name__ == "__main__":
    sys.exit(main())
