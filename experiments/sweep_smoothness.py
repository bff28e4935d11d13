"""Per member of one or more `gait-mjx train --sweep` runs: each subject's final in-loop torque-rate RMS against its
program's plain PD, how many subjects are smoother, and (with `run.eval_mass_scales`) the worst change at +-5 % link
mass; pooled per value of the swept keys over every sweep given (seeds of several calls side by side), with each
subject's median rate, its plain PD's and the members below it (``per_subject``).

    python experiments/sweep_smoothness.py SWEEP_DIR [SWEEP_DIR ...] [--subject 2014015]
        [--out experiments/results/sweep_smoothness_gpu.json]

Reads `SWEEP_DIR/sweep.json` (the programs and members) and each program's `metrics.jsonl` (its last record with
the in-loop quality, and plain PD's numbers from the first one that has them). A program's plain PD is its own:
programs differ in their compiled env, and at the edge of the delayed loop's chatter that moves plain PD's
rate by a few percent.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import statistics
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def program_rows(sweep_dir: pathlib.Path, subject: str) -> list[dict]:
    from gait_mjx.training.logging import read_records
    from gait_mjx.training.sweep import member_value

    doc = json.loads((sweep_dir / "sweep.json").read_text())
    rows = []
    for prog in doc["programs"]:
        pdir = sweep_dir / f"program_{prog['index']}"
        recs = read_records(pdir, torn_last_ok=True)
        last = [r for r in recs if "quality/hip_rmse_rad" in r]
        pd = next((r for r in recs if "quality_pd/hip_rmse_rad" in r), None)
        if not last or pd is None:
            raise SystemExit(f"{pdir / 'metrics.jsonl'}: no in-loop quality record (run.eval_every_epochs > 0 needed)")
        last = last[-1]
        subjects = sorted({k.split("/")[1] for k in last if k.startswith("quality/") and k.endswith("/torque_rate_rms")
                           and k.count("/") == 2})
        pd_rate = {s: pd[f"quality_pd/{s}/torque_rate_rms"] for s in subjects}
        members = [m for m in doc["members"] if m["program"] == prog["index"]]
        for m in members:
            def v(key):
                return member_value(last, key, m["member"], len(members))

            rate = {s: v(f"quality/{s}/torque_rate_rms") for s in subjects}
            rows.append({"sweep": sweep_dir.name, "program": prog["index"], "values": m["values"], "seed": m["seed"],
                         "epoch": last["epoch"], "env_steps": last.get("env_steps"),
                         "hip_rmse_rad": v("quality/hip_rmse_rad"), "knee_rmse_rad": v("quality/knee_rmse_rad"),
                         "torque_rate_rms": rate, "pd_torque_rate_rms": pd_rate,
                         "smoother_than_pd": sum(rate[s] < pd_rate[s] for s in subjects), "subjects": len(subjects),
                         f"{subject}_below_pd": rate.get(subject, math.nan) < pd_rate.get(subject, math.nan),
                         "mass_worst_hip_pct": v("quality/mass_worst_hip_pct"),
                         "mass_worst_knee_pct": v("quality/mass_worst_knee_pct"),
                         "mass_falls": v("quality/mass_falls"),
                         "pd_mass_worst_hip_pct": float(pd.get("quality_pd/mass_worst_hip_pct", math.nan))})
    return rows


def per_subject(rows: list[dict]) -> dict:
    """Per subject over ``rows`` (members): the median and range of its final rate, its programs' plain PD (median),
    and how many members are below their own program's plain PD."""
    out = {}
    for s in rows[0]["torque_rate_rms"]:
        rate = [r["torque_rate_rms"][s] for r in rows]
        out[s] = {"rate_median": statistics.median(rate), "rate_range": [min(rate), max(rate)],
                  "pd_rate_median": statistics.median(r["pd_torque_rate_rms"][s] for r in rows),
                  "members_below_pd": sum(r["torque_rate_rms"][s] < r["pd_torque_rate_rms"][s] for r in rows)}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("sweep_dirs", nargs="+")
    ap.add_argument("--subject", default="2014015", help="the subject whose rate against plain PD is summarised")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "sweep_smoothness_gpu.json"))
    args = ap.parse_args(argv)
    from experiments._common import write_study
    from gait_mjx.evaluation.metrics import METHOD

    hip_limit = METHOD["mass_robustness_max_increase_pct"]["hip"]  # the method's +8 %, as gait-mjx eval judges it

    rows = [r for d in args.sweep_dirs for r in program_rows(pathlib.Path(d), args.subject)]
    groups: dict[str, list[dict]] = {}
    for r in rows:
        groups.setdefault(json.dumps(r["values"], sort_keys=True), []).append(r)
    summary = {"subject": args.subject, "groups": []}
    for key, rs in groups.items():
        sub = [r["torque_rate_rms"][args.subject] for r in rs]
        hips = [r["mass_worst_hip_pct"] for r in rs if math.isfinite(r["mass_worst_hip_pct"])]
        knees = [r["mass_worst_knee_pct"] for r in rs if math.isfinite(r["mass_worst_knee_pct"])]
        summary["groups"].append({
            "values": json.loads(key), "members": len(rs),
            "members_smoother_on_every_subject": sum(r["smoother_than_pd"] == r["subjects"] for r in rs),
            f"members_{args.subject}_below_pd": sum(bool(r[f"{args.subject}_below_pd"]) for r in rs),
            f"{args.subject}_rate_median": statistics.median(sub),
            f"{args.subject}_rate_range": [min(sub), max(sub)],
            "mean_rate": statistics.fmean(statistics.fmean(r["torque_rate_rms"].values()) for r in rs),
            "hip_rmse_rad_mean": statistics.fmean(r["hip_rmse_rad"] for r in rs),
            "knee_rmse_rad_mean": statistics.fmean(r["knee_rmse_rad"] for r in rs),
            "members_with_mass": len(hips),
            "mass_worst_hip_pct_median": statistics.median(hips) if hips else None,
            "mass_worst_hip_pct_range": [min(hips), max(hips)] if hips else None,
            "members_mass_hip_within_8pct": sum(h < hip_limit for h in hips) if hips else None,
            "mass_worst_knee_pct_max": max(knees) if knees else None,
            "per_subject": per_subject(rs),
        })
    write_study(args.out, "gait_mjx.sweep_smoothness/1", "sweep_smoothness.py", argv, args, summary, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
