"""``gait-mjx sweep``: evaluation over subjects x link-mass scales x PD gains (x seeds), in one vmap.

Gain sets are products of scale factors on the env's own gains (``kp_scales`` x ``kd_scales``, applied
to every actuated joint). Subjects x mass scales are the env's batching; gain sets and seeds are further
slot axes of the same compiled program: the plan (``plan.sweep_plan``) runs through ``plan.run_plan``, as
``gait-mjx eval``'s does. Seeds only matter with a noisy
reset (``noisy_reset``: the training config's reset noise, phase still 0). Results: one row per slot
with the tracking metrics, as ``sweep.json`` and a Markdown table ``sweep.md``.

The baseline's gain rule (:func:`gain_rule`, issue 11's "which PD is the baseline"): of the gain sets swept with
plain PD, the best is the one with the lowest RMSE at the nominal mass among those under which no walker falls and
none chatters at any swept mass and seed, chatter judged at the physics rate (every walker's torque-rate RMS there
under ``chatter_bound_nmps`` less a margin, ``chatter_margin_frac``: at the edge the buzz depends on the batch;
docs/envs.md "A finer grid and the physics-rate criterion move it", "Judged at every mass the robustness test applies"). Sweeping the
masses the evaluation tests (``--mass-scales 0.95 1 1.05``) makes the rule hold where the robustness test looks:
a lighter link lowers the delayed loop's margin, so gains at the edge of chatter at x1 buzz at x0.95.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Any, Callable

import numpy as np

from gait_mjx.evaluation import metrics as M
from gait_mjx.evaluation.plan import EvalPlan, check_factors, run_plan, sweep_plan  # noqa: F401  (check_factors, sweep_plan: this API's)
from gait_mjx.evaluation.rollouts import RolloutError  # noqa: F401  (the errors of a sweep's options)

FORMAT = "gait_mjx.sweep/1"
CHATTER_BOUND_NMPS = 2100.0  # 5 x 420 N*m/s, the bound first set on the tables' rate, now at the physics rate
# A set qualifies only this fraction under the bound: at the edge of chatter the buzz's size depends on which walkers
# share the vmapped program (the same gains read 2,018 and 2,144 N*m/s in two batches, 6 %; docs/envs.md)
CHATTER_MARGIN_FRAC = 0.1


def chatter_rule_error(chatter_bound_nmps: float | None, chatter_margin_frac: float | None) -> str | None:
    """What is wrong with a gain rule's chatter bound or margin (None = not given, fine), as a one-line message naming
    the option, or None when both are usable (``gait-mjx sweep`` and ``experiments/gain_rule.py`` refuse with it)."""
    if chatter_bound_nmps is not None and not (math.isfinite(chatter_bound_nmps) and chatter_bound_nmps > 0):
        return f"--chatter-bound {chatter_bound_nmps}: the chatter bound must be a finite torque rate > 0 (N*m/s)"
    if chatter_margin_frac is not None and not (math.isfinite(chatter_margin_frac) and 0 <= chatter_margin_frac < 1):
        return f"--chatter-margin {chatter_margin_frac}: the margin is a fraction of the bound, 0 <= FRAC < 1"
    return None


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
                "torque_rate_rms": M.torque_rate_all(m),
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


def _physics_rate(row: dict[str, Any]) -> float | None:
    return (row.get("torque_rate_by_sampling") or {}).get("physics")


def gain_rule(result: dict[str, Any], chatter_bound_nmps: float = CHATTER_BOUND_NMPS, controller: str = "pd",
              chatter_margin_frac: float = CHATTER_MARGIN_FRAC) -> dict[str, Any]:
    """The gain rule on a sweep result's ``controller`` rows (module docstring): per gain set (kp x, kd x), hip
    and knee RMSE at mass 1.0 (mean over subjects of the seeds' mean), the largest physics-rate torque-rate RMS
    over every subject, mass and seed and where it was, the falls and walkers without a stable cycle, whether
    it qualifies (no fall, every walker with stable cycles, every physics-rate rate known and under the bound less
    ``chatter_margin_frac`` of it) and why not; ``best``: the qualifying set with the lowest mean of hip and knee RMSE, or None."""
    limit = chatter_bound_nmps * (1.0 - chatter_margin_frac)
    base = (result.get("grid") or {}).get("base_gains") or {}
    groups: dict[tuple[float, float], list] = {}
    for r in result["rows"]:
        if r["controller"] == controller:
            groups.setdefault((r["kp_scale"], r["kd_scale"]), []).append(r)
    sets = []
    for (a, b), rows in sorted(groups.items()):
        nominal: dict[str, list] = {}
        for r in rows:
            if r["mass_scale"] == 1.0:
                nominal.setdefault(r["subject"], []).append(r)
        rates = [(_physics_rate(r), r) for r in rows]
        known = [(v, r) for v, r in rates if v is not None]
        worst = max(known, key=lambda vr: vr[0]) if known else None
        falls = sum(bool(r["fell"]) for r in rows)
        no_cycles = sum(M.mean_rmse(r, "hip") is None for r in rows)
        why = []
        if falls:
            why.append(f"{falls} of {len(rows)} walkers fell")
        if no_cycles:
            why.append(f"{no_cycles} of {len(rows)} walkers without a stable cycle")
        if len(known) < len(rows):
            why.append(f"{len(rows) - len(known)} walkers without a physics-rate torque rate")
        if worst is not None and worst[0] >= limit:
            why.append(f"chatter: {worst[0]:.0f} N*m/s at the physics rate ({worst[1]['subject']} at mass x{worst[1]['mass_scale']:g}; "
                       f"limit {limit:.0f})")
        if not nominal:
            why.append("no walker at mass 1.0")
        joint = {}
        for j in ("hip", "knee"):
            per_subject = [[M.mean_rmse(r, j) for r in rs] for rs in nominal.values()]
            joint[j] = (float(np.mean([np.mean(v) for v in per_subject]))
                        if per_subject and all(None not in v for v in per_subject) else None)
        sets.append({
            "kp_scale": a, "kd_scale": b,
            "gains": {k: v * (a if k.startswith("kp") else b) for k, v in base.items()},
            "hip_rmse_rad": joint["hip"], "knee_rmse_rad": joint["knee"],
            "max_physics_rate_nmps": worst[0] if worst else None,
            "max_at": {"subject": worst[1]["subject"], "mass_scale": worst[1]["mass_scale"]} if worst else None,
            "falls": falls, "no_cycles": no_cycles, "walkers": len(rows),
            "qualifies": not why, "why_not": "; ".join(why),
        })
    ok = [g for g in sets if g["qualifies"]]
    best = min(ok, key=lambda g: 0.5 * (g["hip_rmse_rad"] + g["knee_rmse_rad"])) if ok else None
    masses = sorted({r["mass_scale"] for rs in groups.values() for r in rs})
    return {"controller": controller, "chatter_bound_nmps": chatter_bound_nmps, "chatter_margin_frac": chatter_margin_frac,
            "chatter_limit_nmps": limit, "sampling": "physics",
            "mass_scales": masses, "score": "mean of hip and knee RMSE at mass 1.0 (mean over subjects)",
            "sets": sets, "best": best}


def gain_rule_table(rule: dict[str, Any]) -> str:
    """Markdown section of :func:`gain_rule`'s result: one line per gain set, the best in bold."""
    masses = ", ".join(f"x{m:g}" for m in rule["mass_scales"])
    limit = rule.get("chatter_limit_nmps", rule["chatter_bound_nmps"])
    L = [f"## The gain rule ({rule['controller']}; chatter bound {rule['chatter_bound_nmps']:.0f} N·m/s at the physics rate, "
         f"qualifying under {limit:.0f} (a margin of {100 * rule.get('chatter_margin_frac', 0.0):g} %), masses {masses})", "",
         "| kp × | kd × | gains (N·m/rad, N·m·s/rad) | hip / knee RMSE at x1 (rad) | max physics-rate torque rate (N·m/s) | qualifies |",
         "|---|---|---|---|---|---|"]
    best = rule["best"]
    for g in rule["sets"]:
        gains = ", ".join(f"{k} {v:g}" for k, v in g["gains"].items())
        rm = (f"{g['hip_rmse_rad']:.4f} / {g['knee_rmse_rad']:.4f}" if g["hip_rmse_rad"] is not None and g["knee_rmse_rad"] is not None
              else "–")
        rate = (f"{g['max_physics_rate_nmps']:.0f} ({g['max_at']['subject']} x{g['max_at']['mass_scale']:g})"
                if g["max_physics_rate_nmps"] is not None else "–")
        a, b = (f"**{x:g}**" if g is best else f"{x:g}" for x in (g["kp_scale"], g["kd_scale"]))
        L.append(f"| {a} | {b} | {gains} | {rm} | {rate} | {'yes' if g['qualifies'] else 'no: ' + g['why_not']} |")
    L.append("")
    L.append(f"Best: kp x{best['kp_scale']:g}, kd x{best['kd_scale']:g}." if best else "Best: none of the swept gain sets qualifies.")
    return "\n".join(L) + "\n"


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
        + table(result) + ("\n" + gain_rule_table(result["gain_rule"]) if result.get("gain_rule") else "")
    )
    return mp, jp
