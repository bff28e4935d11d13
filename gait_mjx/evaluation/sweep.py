"""``gait-mjx sweep``: evaluation over subjects x link-mass scales x PD gains (x seeds), in one vmap.

Gain sets are products of scale factors on the env's own gains (``kp_scales`` x ``kd_scales``, applied
to every actuated joint). Subjects x mass scales are the env's batching; gain sets and seeds are further
slot axes of the same compiled program: the plan (``plan.sweep_plan``) runs through ``plan.run_plan``, as
``gait-mjx eval``'s does. Seeds only matter with a noisy
reset (``noisy_reset``: the training config's reset noise, phase still 0). Results: one row per slot
with the tracking metrics, as ``sweep.json`` and a Markdown table ``sweep.md``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Any, Callable

import numpy as np

from gait_mjx.evaluation import metrics as M
from gait_mjx.evaluation.plan import EvalPlan, check_factors, run_plan, sweep_plan  # noqa: F401  (check_factors, sweep_plan: this API's)
from gait_mjx.evaluation.rollouts import RolloutError  # noqa: F401  (the errors of a sweep's options)

FORMAT = "gait_mjx.sweep/1"
def sweep(policy, plan: EvalPlan, log: Callable[[str], None] = print) -> dict[str, Any]:
    """Run the sweep ``plan`` (``sweep_plan``) of ``policy`` (a trained one, or ``plan.pd_only(env_config)``);
    returns ``{"format", "grid", "rows": [...]}``, one row per walker."""
    if plan.gain_scales is None:
        plan = dataclasses.replace(plan, gain_scales=((1.0, 1.0),))
    rows: list[dict[str, Any]] = []
    by_id = {s.subject_id: s for s in plan.subjects}
    for r in run_plan(policy, plan, log, prefix="sweep"):
        for i, slot in enumerate(r.slots):
            a, b = plan.gain_scales[slot["gains_index"]]
            subj = by_id[slot["subject_id"]]
            m = M.walker_metrics(r.walker(i), r.dt, plan.cycles, subject_speed_mps=subj.speed_mps, subject_stride_s=subj.stride_time_s)
            rows.append({
                "subject": slot["subject_id"],
                "mass_scale": slot["mass_scale"],
                "kp_scale": a,
                "kd_scale": b,
                "seed": slot["seed"],
                "controller": slot["controller"],
                "fell": m["fell"],
                "fall_time_s": m["fall_time_s"],
                "cycles_kept": m["cycles"]["kept"],
                "rmse_rad": m.get("rmse_rad"),
                "max_error_rad": m.get("max_error_rad"),
                "torque_range_nm": m.get("torque_range_nm"),
                "torque_rate_rms": (m.get("torque_rate_rms") or {}).get("all"),
                "torque_rate_by_sampling": m.get("torque_rate_by_sampling"),
                "effort_nm2": m.get("effort_nm2"),
                "speed_mps": m.get("speed_mps"),
                "walked_s": m["record"]["duration_s"],
                "record_rmse_rad": (m["record"].get("rmse_rad") or {}),
            })
    env_config = policy.env_config
    return {
        "format": FORMAT,
        "grid": {
            "subjects": [s.subject_id for s in plan.subjects], "mass_scales": list(plan.mass_scales),
            "kp_scales": list(dict.fromkeys(a for a, _ in plan.gain_scales)),
            "kd_scales": list(dict.fromkeys(b for _, b in plan.gain_scales)), "seeds": list(plan.seeds),
            "controllers": list(plan.controllers or ()),
            "base_gains": {k: getattr(env_config.control, k) for k in ("kp_hip", "kd_hip", "kp_knee", "kd_knee")},
            "env_config": _env_dict(env_config),
            "cycles": {"transient": plan.cycles.transient_cycles, "keep": plan.cycles.keep_cycles},
        },
        "rows": rows,
    }


def _env_dict(env_config) -> dict[str, Any]:
    return json.loads(json.dumps(dataclasses.asdict(env_config), default=str))


def table(result: dict[str, Any]) -> str:
    """Markdown table of a sweep result, one line per (subject, mass, kp, kd, controller), seeds pooled."""
    rows = result["rows"]
    keyf = lambda r: (r["subject"], r["mass_scale"], r["kp_scale"], r["kd_scale"], r["controller"])
    groups: dict[tuple, list] = {}
    for r in rows:
        groups.setdefault(keyf(r), []).append(r)
    L = ["| subject | mass × | kp × | kd × | controller | seeds | falls | walked (s) | hip RMSE (rad) | knee RMSE (rad) | "
         "record hip / knee RMSE (rad) | torque-rate RMS (N·m/s) | speed (m/s) |",
         "|---|---|---|---|---|---|---|---|---|---|---|---|---|"]

    def cell(vals, nd=4):
        vals = [v for v in vals if v is not None]
        if not vals:
            return "–"
        return f"{np.mean(vals):.{nd}f}" + (f" ± {np.std(vals, ddof=1):.{nd}f}" if len(vals) > 1 else "")

    for k in sorted(groups, key=lambda k: (k[0], k[4], k[1], k[2], k[3])):
        g = groups[k]
        hip = [((r["rmse_rad"] or {}).get("hip") or [None])[0] for r in g]
        knee = [((r["rmse_rad"] or {}).get("knee") or [None])[0] for r in g]
        rec_h = [(r.get("record_rmse_rad") or {}).get("hip") for r in g]
        rec_k = [(r.get("record_rmse_rad") or {}).get("knee") for r in g]
        L.append(
            f"| {k[0]} | {k[1]:g} | {k[2]:g} | {k[3]:g} | {k[4]} | {len(g)} | {sum(r['fell'] for r in g)} | "
            f"{cell([r.get('walked_s') for r in g], 2)} | {cell(hip)} | {cell(knee)} | {cell(rec_h, 3)} / {cell(rec_k, 3)} | "
            f"{cell([r['torque_rate_rms'] for r in g], 1)} | {cell([r['speed_mps'] for r in g], 2)} |"
        )
    return "\n".join(L) + "\n"


def write(result: dict[str, Any], out_dir: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    from gait_mjx.io_atomic import json_safe, write_text

    out_dir = pathlib.Path(out_dir)
    jp = out_dir / "sweep.json"
    write_text(jp, json.dumps(json_safe(result), indent=1, allow_nan=False))
    mp = out_dir / "sweep.md"
    g = result["grid"]
    write_text(
        mp,
        f"# Sweep\n\nbase gains {g['base_gains']}; cycles: drop {g['cycles']['transient']}, keep {g['cycles']['keep']}.\n\n"
        + table(result)
    )
    return mp, jp
