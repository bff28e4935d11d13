"""Plain PD over its gains against the controllers of one evaluation: tracking against torque rate.

    .venv/bin/python experiments/pd_pareto.py --sweeps SWEEP.json [SWEEP.json ...] --eval METRICS.json \
        [--out FILE] [--figure FILE.png]

SWEEP.json are ``gait-mjx sweep --controllers pd`` results of plain PD at nominal mass over Kp / Kd scales
(the same subjects as the evaluation); METRICS.json is a ``gait-mjx eval`` ``metrics.json``. Per gain pair the
mean over subjects of the per-cycle hip / knee RMSE and of the torque-rate RMS (the evaluation's numbers:
drop 2 cycles, keep 10), then

* ``pd_front``: the gain pairs no other pair beats on all three (hip, knee, rate): plain PD's trade-off;
* per controller of the evaluation (policy, pd_ff, pd): the PD gain pairs that *dominate* it (no more hip
  error, no more knee error and no more torque rate, one of them less), the smoothest PD that tracks the hip
  as closely, and the closest-tracking PD that is as smooth.

A plain PD that is stiffer tracks closer here (no sensor noise, delay or actuator bandwidth in the simulation),
so "the best plain PD over gains" has no optimum inside the grid; what a controller wins over plain PD is
read off this front, at equal torque rate. Writes experiments/results/pd_pareto_<device>.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import sys
from collections import defaultdict

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import device_kind, write_results  # noqa: E402

CONTROLLERS = ("policy", "pd_ff", "pd")


def gain_points(sweeps: list[dict], subjects: list[str] | None = None) -> list[dict]:
    """One point per (base gains, kp scale, kd scale) of plain PD at mass 1: the means over ``subjects`` (every
    subject must be there, else the pair is left out) of hip / knee RMSE and torque-rate RMS; falls summed."""
    per = defaultdict(dict)
    for sw in sweeps:
        base = sw["grid"]["base_gains"]
        for r in sw["rows"]:
            if r["controller"] != "pd" or float(r["mass_scale"]) != 1.0:
                continue
            key = (base["kp_hip"] * r["kp_scale"], base["kd_hip"] * r["kd_scale"],
                   base["kp_knee"] * r["kp_scale"], base["kd_knee"] * r["kd_scale"])
            per[key][r["subject"]] = r
    want = set(subjects) if subjects else None
    points = []
    for key, rows in sorted(per.items()):
        if want is not None and not want <= set(rows):
            continue
        rs = [rows[s] for s in sorted(want or rows)]
        n = len(rs)
        points.append({"kp_hip": key[0], "kd_hip": key[1], "kp_knee": key[2], "kd_knee": key[3], "n": n,
                       "hip_rmse_rad": sum(r["rmse_rad"]["hip"][0] for r in rs) / n,
                       "knee_rmse_rad": sum(r["rmse_rad"]["knee"][0] for r in rs) / n,
                       "torque_rate_rms": sum(r["torque_rate_rms"] for r in rs) / n,
                       "falls": sum(bool(r["fell"]) for r in rs)})
    return points


OBJECTIVES = ("hip_rmse_rad", "knee_rmse_rad", "torque_rate_rms")


def dominates(a: dict, b: dict) -> bool:
    """``a`` no worse than ``b`` on every objective (hip, knee, rate) and better on one."""
    return all(a[k] <= b[k] for k in OBJECTIVES) and any(a[k] < b[k] for k in OBJECTIVES)


def front(points: list[dict]) -> list[dict]:
    """The points without a fall that no other such point dominates, by torque rate."""
    ok = [p for p in points if p["falls"] == 0]
    return sorted((p for p in ok if not any(dominates(q, p) for q in ok)), key=lambda p: p["torque_rate_rms"])


def against(points: list[dict], c: dict) -> dict:
    """Where controller ``c`` (hip, knee, rate) stands against plain PD's gain points without a fall."""
    ok = [p for p in points if p["falls"] == 0]
    as_close = [p for p in ok if p["hip_rmse_rad"] <= c["hip_rmse_rad"]]
    as_smooth = [p for p in ok if p["torque_rate_rms"] <= c["torque_rate_rms"]]
    return {"dominated_by": [p for p in ok if dominates(p, c)],
            "smoothest_pd_tracking_the_hip_as_closely": min(as_close, key=lambda p: p["torque_rate_rms"]) if as_close else None,
            "closest_pd_as_smooth": min(as_smooth, key=lambda p: p["hip_rmse_rad"] + p["knee_rmse_rad"]) if as_smooth else None}


def controllers_of(metrics: dict) -> dict:
    out = {}
    for name in CONTROLLERS:
        o = metrics["overall"].get(name)
        if o:
            out[name] = {"hip_rmse_rad": o["rmse_rad"]["hip"][0], "knee_rmse_rad": o["rmse_rad"]["knee"][0],
                         "torque_rate_rms": o["torque_rate_rms"], "falls": o["falls"]}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweeps", nargs="+", required=True, help="gait-mjx sweep JSON files of plain PD over gains")
    ap.add_argument("--eval", required=True, help="a gait-mjx eval metrics.json")
    ap.add_argument("--out", default=None)
    ap.add_argument("--figure", default=None, help="PNG of hip + knee RMSE against torque rate")
    args = ap.parse_args(argv)

    sweeps = []
    for f in args.sweeps:
        try:
            doc = json.loads(pathlib.Path(f).read_text())
            doc["grid"]["base_gains"], doc["rows"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise SystemExit(f"{f}: expected a gait-mjx sweep JSON with grid.base_gains and rows ({e})")
        sweeps.append(doc)
    try:
        metrics = json.loads(pathlib.Path(args.eval).read_text())
        ctl = controllers_of(metrics)
        subjects = [s for s, v in metrics["subjects"].items() if v.get("trained_on")]
    except (OSError, ValueError, KeyError, TypeError) as e:
        raise SystemExit(f"{args.eval}: expected a gait-mjx eval metrics.json with overall and subjects ({e})")
    points = gain_points(sweeps, subjects)
    if not points:
        raise SystemExit(f"no PD gain pair in {args.sweeps} covers the evaluation's subjects {subjects}")
    doc = {"started": datetime.datetime.now().isoformat(timespec="seconds"), "device": device_kind(),
           "subjects": subjects, "sweeps": args.sweeps, "eval": args.eval, "points": points, "pd_front": front(points),
           "controllers": {n: dict(c, **against(points, c)) for n, c in ctl.items()},
           "command": " ".join(["experiments/pd_pareto.py"] + (argv if argv is not None else sys.argv[1:]))}
    for n, c in doc["controllers"].items():
        s, a = c["smoothest_pd_tracking_the_hip_as_closely"], c["closest_pd_as_smooth"]
        print(f"{n:7s} {c['hip_rmse_rad']:.4f} / {c['knee_rmse_rad']:.4f} rad, {c['torque_rate_rms']:.0f} N*m/s; "
              f"dominated by {len(c['dominated_by'])} PD gain pairs; PD as close on the hip: "
              + (f"Kp {s['kp_hip']:.0f}/{s['kp_knee']:.0f} Kd {s['kd_hip']:.0f}/{s['kd_knee']:.0f} at {s['torque_rate_rms']:.0f} N*m/s"
                 if s else "none") + "; PD as smooth: "
              + (f"Kp {a['kp_hip']:.0f}/{a['kp_knee']:.0f} at {a['hip_rmse_rad']:.4f} / {a['knee_rmse_rad']:.4f}" if a else "none"))
    if args.figure:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt

        fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharex=True)
        for ax, joint in zip(axes, ("hip", "knee")):
            k = f"{joint}_rmse_rad"
            ax.scatter([p["torque_rate_rms"] for p in points], [p[k] for p in points], s=14, c="0.6", label="plain PD, each gain pair")
            fr = doc["pd_front"]
            ax.plot([p["torque_rate_rms"] for p in fr], [p[k] for p in fr], "-", c="0.3", lw=1, label="plain PD's front (3 objectives)")
            for n, mk in zip(ctl, ("o", "s", "^")):
                ax.scatter([ctl[n]["torque_rate_rms"]], [ctl[n][k]], marker=mk, s=60, label=n, zorder=3)
            ax.set_xscale("log")
            ax.set_yscale("log")
            ax.set_xlabel("torque-rate RMS (N*m/s)")
            ax.set_ylabel(f"{joint} RMSE (rad), mean of {len(subjects)} subjects")
            ax.grid(True, which="both", alpha=0.3)
        axes[0].legend(fontsize=7)
        fig.tight_layout()
        import io

        from gait_mjx.io_atomic import write_bytes

        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=120)
        write_bytes(args.figure, buf.getvalue())
        print(f"-> {args.figure}")
    write_results(doc, args.out, "pd_pareto", device_kind())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
