"""Per-walker metrics -> the evaluation's results dict: per subject, policy against PD, overall, robustness,
generalisation (the schema ``metrics.json`` and ``report.md`` are written from).

    results = assemble(records, subjects, trained_ids, scales, cycles)   # records[(id, mass_scale, ctrl)]
"""

from __future__ import annotations

import dataclasses
import datetime as _dt
import json
from typing import Any, Sequence

import numpy as np

from gait_mjx.evaluation import metrics as M

NOMINAL = 1.0


@dataclasses.dataclass
class Record:
    """One walker's recorded signals (NumPy [T, ...]), its control period, its MuJoCo model, its metrics."""

    signals: dict[str, np.ndarray]
    dt: float
    model: Any = None
    metrics: dict[str, Any] | None = None
    height_coeffs: np.ndarray | None = None  # the env's reference heights (what its reward compares), if it has them


def assemble(
    records: dict[tuple[str, float, str], Record],
    subjects: Sequence,
    trained_ids: Sequence[str],
    scales: Sequence[float],
    cycles: M.CycleConfig = M.CycleConfig(),
    run_dir=None,
    reference_source: str = "",
) -> dict[str, Any]:
    """Metrics of every record -> the results dict (per subject, comparison, overall, robustness,
    generalisation). ``records[(subject_id, mass_scale, controller)]``; every subject needs the nominal
    scale 1.0 for both controllers."""
    trained_ids = set(trained_ids)
    dt = next(iter(records.values())).dt
    results: dict[str, Any] = {
        "created_utc": _dt.datetime.now(_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%SZ"),
        "run_dir": None if run_dir is None else str(run_dir),
        "reference_source": reference_source,
        "protocol": {
            "dt": dt,
            "duration_s": max(len(r.signals["q"]) * r.dt for r in records.values()),
            "transient_cycles": cycles.transient_cycles,
            "keep_cycles": cycles.keep_cycles,
            "error_threshold_rad": cycles.error_threshold_rad,
            "strike_debounce": {"min_off_s": cycles.min_off_s, "min_on_s": cycles.min_on_s, "min_interval_s": cycles.min_interval_s},
            "stride_tolerance_frac": cycles.stride_tolerance_frac,
            "mass_scales": list(scales),
            "pd_baseline": "same env, same gains and torque limits, residual action zero (= control.residual_scale_nm 0)",
        },
        "method": _method_doc(),
        "subjects": {},
        "notes": [],
    }
    add_metrics(records, subjects, cycles)

    # nominal: per subject ("pd_ff", PD + feedforward without the residual, where the env has a feedforward)
    ctrls = controllers_of(records)
    no_cycles: list[str] = []
    for s in subjects:
        sid = s.subject_id
        entry: dict[str, Any] = {
            "trained_on": sid in trained_ids,
            "reference": {"speed_mps": s.speed_mps, "stride_time_s": s.stride_time_s, "height_m": s.height_m, "mass_kg": s.mass_kg},
            **controller_entries(records, sid, ctrls),
        }
        results["subjects"][sid] = entry
        notes, fell = subject_notes(s, entry, cycles)
        results["notes"].extend(notes)
        no_cycles.extend(fell)
    if no_cycles:
        results["notes"].append(no_cycles_note(no_cycles))
    trained_entries = {k: v for k, v in results["subjects"].items() if v["trained_on"]}
    results["overall"] = _overall(trained_entries or results["subjects"])
    results["overall"]["subjects"] = sorted(trained_entries or results["subjects"])
    results["robustness"] = _robustness(records, subjects, scales)
    results["generalisation"] = {
        "trained_subjects": sorted(trained_ids),
        "heldout_subjects": [s.subject_id for s in subjects if s.subject_id not in trained_ids],
    }
    if results["generalisation"]["heldout_subjects"]:
        results["generalisation"]["heldout_overall"] = _overall(
            {k: v for k, v in results["subjects"].items() if not v["trained_on"]}
        )
        results["generalisation"]["trained_overall"] = _overall({k: v for k, v in results["subjects"].items() if v["trained_on"]})

    return results


def add_metrics(records: dict[tuple[str, float, str], Record], subjects: Sequence, cycles: M.CycleConfig) -> None:
    """Set every record's ``metrics`` (``metrics.walker_metrics`` against its subject's speed and stride, ``subjects``
    holding every subject of ``records``)."""
    by_id = {s.subject_id: s for s in subjects}
    for (sid, _, _), rec in records.items():
        rec.metrics = M.walker_metrics(rec.signals, rec.dt, cycles, subject_speed_mps=by_id[sid].speed_mps,
                                        subject_stride_s=by_id[sid].stride_time_s)


def controllers_of(records: dict[tuple[str, float, str], Record]) -> tuple[str, ...]:
    """The controllers of ``records``: policy and plain PD, and PD + feedforward ("pd_ff") where any walker has it."""
    return ("policy", "pd") + (("pd_ff",) if any(k[2] == "pd_ff" for k in records) else ())


def controller_entries(records: dict[tuple[str, float, str], Record], sid: str, ctrls: Sequence[str]) -> dict[str, Any]:
    """One subject's per-controller part of its results entry at the nominal mass (its records' ``metrics`` already
    computed): each controller's metrics with ``falls``, then ``comparison`` (policy against PD) and, with PD +
    feedforward, ``comparison_pd_ff``."""
    entry: dict[str, Any] = {}
    for ctrl in ctrls:
        m = dict(records[(sid, NOMINAL, ctrl)].metrics)
        m["falls"] = int(m["fell"])
        entry[ctrl] = m
    entry["comparison"] = _compare(entry["policy"], entry["pd"])
    if "pd_ff" in entry:
        entry["comparison_pd_ff"] = _compare(entry["policy"], entry["pd_ff"])
    return entry


def subject_notes(s, entry: dict[str, Any], cycles: M.CycleConfig) -> tuple[list[str], list[str]]:
    """The report's notes on one subject's policy and plain PD walkers (``entry``: its results entry): off the
    subject's speed, cycles that are not strides, too few stable cycles. Returns (notes, the walkers that fell
    before a stable cycle, for ``no_cycles_note``)."""
    sid = s.subject_id
    notes: list[str] = []
    no_cycles: list[str] = []
    for ctrl in ("policy", "pd"):
        m = entry[ctrl]
        ratio = m.get("speed_ratio")
        if ratio is not None and not (0.5 <= ratio <= 1.5):
            notes.append(
                f"{sid} / {ctrl}: walks at {m['speed_mps']:.2f} m/s against the subject's {s.speed_mps:.2f} m/s "
                f"({100 * ratio:.0f} %) - not the subject's gait, whatever its tracking numbers say"
            )
        ns = m["cycles"].get("not_strides", 0)
        if ns:
            durs = ", ".join(f"{x:.2f}" for x in m["cycles"]["not_stride_durations_s"][:6])
            notes.append(
                f"{sid} / {ctrl}: {ns} cycle(s) of {durs} s are not strides (the subject's stride is "
                f"{s.stride_time_s:.2f} s +- {100 * cycles.stride_tolerance_frac:.0f} %): not counted as stable cycles"
            )
        if not m["cycles"]["enough"]:
            if m["cycles"]["kept"] == 0 and m["fell"]:
                no_cycles.append(f"{sid} {ctrl} ({m['fall_time_s']:.2f} s)")
                continue
            why = f"fell at {m['fall_time_s']:.2f} s" if m["fell"] else "too few foot strikes"
            notes.append(
                f"{sid} / {ctrl}: {m['cycles']['kept']} of {cycles.keep_cycles} stable cycles ({why}); its numbers "
                f"are over the cycles found" + ("" if m["cycles"]["kept"] else " - none, so no tracking numbers")
            )
    return notes, no_cycles


def no_cycles_note(no_cycles: Sequence[str], see: str = "the whole-record table") -> str:
    """The one note naming every walker that fell before a stable cycle (``subject_notes``' second list), pointing
    the reader at ``see``."""
    return f"fell before a stable cycle (no tracking numbers; see {see}): " + ", ".join(no_cycles)


def _method_doc() -> dict[str, Any]:
    d = json.loads(json.dumps(M.METHOD))
    return d


def _compare(p: dict, b: dict) -> dict[str, Any]:
    out: dict[str, Any] = {"rmse_reduction_pct": {}, "torque_rate_reduction_pct": {}}
    for j in ("hip", "knee") + M.TRACKED:
        out["rmse_reduction_pct"][j] = M.reduction_pct(M.mean_rmse(p, j), M.mean_rmse(b, j))
    tp, tb = p.get("torque_rate_rms") or {}, b.get("torque_rate_rms") or {}
    for k in tp:
        out["torque_rate_reduction_pct"][k] = M.reduction_pct(tp.get(k), tb.get(k))
    out["effort_reduction_pct"] = M.reduction_pct(p.get("effort_nm2"), b.get("effort_nm2"))
    return out


def _overall(subjects: dict[str, Any]) -> dict[str, Any]:
    out: dict[str, Any] = {}
    ctrls = ("policy", "pd") + (("pd_ff",) if all("pd_ff" in v for v in subjects.values()) and subjects else ())
    for ctrl in ctrls:
        ms = [v[ctrl] for v in subjects.values()]
        o: dict[str, Any] = {"n": len(ms), "falls": int(sum(m["falls"] for m in ms))}
        o["rmse_rad"] = {j: M.pooled_mean_sd([(m.get("rmse_rad") or {}).get(j) for m in ms]) for j in ("hip", "knee") + M.TRACKED}
        o["subjects_with_cycles"] = sum(1 for m in ms if (m.get("rmse_rad") or {}).get("hip") is not None)
        rng: dict[str, list[float]] = {}
        for m in ms:
            for k, v in (m.get("torque_range_nm") or {}).items():
                if v is None:
                    continue
                rng[k] = [min(rng[k][0], v[0]), max(rng[k][1], v[1])] if k in rng else list(v)
        o["torque_range_nm"] = rng
        rates = [r for r in map(M.torque_rate_all, ms) if r is not None]
        o["torque_rate_rms"] = float(np.mean(rates)) if rates else None
        eff = [m.get("effort_nm2") for m in ms if m.get("effort_nm2") is not None]
        o["effort_nm2"] = float(np.mean(eff)) if eff else None
        st = []
        for m in ms:
            v = (m.get("time_to_below_threshold_s") or {})
            h, k = v.get("hip"), v.get("knee")
            st.append(None if h is None or k is None else max(h, k))
        o["time_to_below_threshold_s"] = None if (not st or any(x is None for x in st)) else float(np.mean(st))
        walked = [(m.get("record") or {}).get("duration_s") for m in ms]
        walked = [w for w in walked if w is not None]
        o["walked_s"] = float(np.mean(walked)) if walked else None
        o["walked_min_s"] = float(np.min(walked)) if walked else None
        out[ctrl] = o
    # policy against PD over the subjects where both have stable cycles (paired)
    out["reduction_pct"], out["policy_better"] = {}, {}
    for j in ("hip", "knee"):
        pairs = [(M.mean_rmse(v["policy"], j), M.mean_rmse(v["pd"], j)) for v in subjects.values()]
        pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
        out["reduction_pct"][j] = M.reduction_pct(float(np.mean([a for a, _ in pairs])), float(np.mean([b for _, b in pairs]))) if pairs else None
        out["policy_better"][j] = {"subjects": sum(a < b for a, b in pairs), "of": len(pairs)}
    out["torque_rate_reduction_pct"] = M.reduction_pct(out["policy"]["torque_rate_rms"], out["pd"]["torque_rate_rms"])
    if "pd_ff" in out:  # the same against the stronger baseline, and that baseline against plain PD
        out["reduction_vs_pd_ff_pct"], out["pd_ff_reduction_vs_pd_pct"] = {}, {}
        for j in ("hip", "knee"):
            for key, (a_c, b_c) in (("reduction_vs_pd_ff_pct", ("policy", "pd_ff")), ("pd_ff_reduction_vs_pd_pct", ("pd_ff", "pd"))):
                pairs = [(M.mean_rmse(v[a_c], j), M.mean_rmse(v[b_c], j)) for v in subjects.values()]
                pairs = [(a, b) for a, b in pairs if a is not None and b is not None]
                out[key][j] = M.reduction_pct(float(np.mean([a for a, _ in pairs])), float(np.mean([b for _, b in pairs]))) if pairs else None
    return out


def _robustness(records, subjects, scales) -> dict[str, Any]:
    out: dict[str, Any] = {"mass_scales": list(scales), "subjects": {}}
    worst: dict[str, dict[str, float | None]] = {"policy": {}, "pd": {}}
    worst_rad: dict[str, dict[str, float | None]] = {"policy": {}, "pd": {}}
    if len(scales) < 2:
        return out
    for s in subjects:
        sid = s.subject_id
        if not all((sid, k, "policy") in records for k in scales):
            continue  # a held-out subject, run at the nominal scale only
        out["subjects"][sid] = {}
        for ctrl in ("policy", "pd"):
            nominal = records[(sid, NOMINAL, ctrl)].metrics
            row = {}
            for k in scales:
                m = records[(sid, k, ctrl)].metrics
                e = {
                    "rmse_rad": {j: M.mean_rmse(m, j) for j in ("hip", "knee")},
                    "fell": bool(m["fell"]),
                    "cycles_kept": m["cycles"]["kept"],
                }
                e["change_pct"] = {j: M.change_pct(e["rmse_rad"][j], M.mean_rmse(nominal, j)) for j in ("hip", "knee")}
                e["change_rad"] = {j: _change_rad(e["rmse_rad"][j], M.mean_rmse(nominal, j)) for j in ("hip", "knee")}
                row[str(float(k))] = e
                M.track_worst_mass_change(worst[ctrl], k, e["change_pct"])
                M.track_worst_mass_change(worst_rad[ctrl], k, e["change_rad"])
            out["subjects"][sid][ctrl] = row
    out["worst_change_pct_within_5pct"] = worst
    out["worst_change_rad_within_5pct"] = worst_rad  # the same increase in rad (the method's % of its own 0.028 / 0.035)
    lim = M.METHOD["mass_robustness_max_increase_pct"]
    out["policy_within_method_bounds"] = {
        j: (None if worst["policy"].get(j) is None else bool(worst["policy"][j] < lim[j])) for j in ("hip", "knee")
    }
    return out


def _change_rad(value: float | None, nominal: float | None) -> float | None:
    """``value - nominal`` (rad; inf where ``value`` is, as ``change_pct``), None if either is unknown or the nominal not finite."""
    if value is None or nominal is None or not np.isfinite(nominal):
        return None
    return float(value - nominal)


SENSITIVE_SD_FRAC = 0.10  # sd over perturbed starts above this fraction of the mean: the gait depends on the start


def perturbed_robustness(per_start: dict[tuple[str, float, str], Sequence[dict | None]], scales: Sequence[float],
                         seeds: Sequence[int], sensitive_sd_frac: float = SENSITIVE_SD_FRAC) -> dict[str, Any]:
    """Robustness to link mass over perturbed starts, from per-start walker metrics (pure).

    ``per_start[(subject_id, mass_scale, controller)]``: the ``metrics.walker_metrics`` of each start, in the
    order of ``seeds``. Per (subject, controller, scale) and joint (hip, knee): the per-start mean per-cycle RMSE
    (None: no stable cycle), its mean and sample sd (ddof 1; 0 for one value) over the starts with stable
    cycles, the same of the torque-rate RMS (``torque_rate_rms_*``, N*m/s, all actuated joints), the starts that
    fell and those without stable cycles, the change in % of the mean against the mean at scale 1.0 (the change of
    the means, not the mean of per-start changes), and whether the sd exceeds ``sensitive_sd_frac`` of the mean
    (the gait depends on the start). ``worst_change_pct_within_5pct``: the largest change at the ±5 % scales over
    the subjects, per controller."""
    joints = ("hip", "knee")
    keys = list(per_start)
    ctrls = [c for c in ("policy", "pd", "pd_ff") if any(k[2] == c for k in keys)]
    sids = list(dict.fromkeys(k[0] for k in keys))
    out: dict[str, Any] = {"starts": len(seeds), "seeds": [int(x) for x in seeds], "mass_scales": [float(k) for k in scales],
                           "sensitive_sd_frac": sensitive_sd_frac, "subjects": {}}
    worst: dict[str, dict[str, float | None]] = {c: {} for c in ctrls}
    sensitive: list[dict[str, Any]] = []

    def summary(ms: Sequence[dict | None]) -> dict[str, Any]:
        ms = [m or {} for m in ms]
        e: dict[str, Any] = {"starts": len(ms), "rmse_per_start_rad": {}, "rmse_mean_rad": {}, "rmse_sd_rad": {}}
        for j in joints:
            vals = [M.mean_rmse(m, j) for m in ms]
            e["rmse_per_start_rad"][j] = vals
            e["rmse_mean_rad"][j], e["rmse_sd_rad"][j] = _mean_sd_over_starts(vals)
        rates = [M.torque_rate_all(m) for m in ms]  # N*m/s; None: no stable cycle
        e["torque_rate_rms_per_start"] = rates
        e["torque_rate_rms_mean"], e["torque_rate_rms_sd"] = _mean_sd_over_starts(rates)
        e["falls"] = sum(1 for m in ms if m.get("fell"))
        e["no_cycles"] = sum(1 for m in ms if not (m.get("cycles") or {}).get("kept"))
        e["sensitive"] = {j: bool(e["rmse_mean_rad"][j] is not None and e["rmse_mean_rad"][j] > 0
                                  and e["rmse_sd_rad"][j] > sensitive_sd_frac * e["rmse_mean_rad"][j]) for j in joints}
        return e

    for sid in sids:
        by_ctrl: dict[str, Any] = {}
        for ctrl in ctrls:
            row = {str(float(k)): summary(per_start[(sid, k, ctrl)]) for k in scales if (sid, k, ctrl) in per_start}
            if not row:
                continue
            nominal = row.get(str(float(NOMINAL))) or {}
            for k in scales:
                e = row.get(str(float(k)))
                if e is None:
                    continue
                e["change_pct"] = {j: M.change_pct(e["rmse_mean_rad"][j], (nominal.get("rmse_mean_rad") or {}).get(j)) for j in joints}
                M.track_worst_mass_change(worst[ctrl], k, e["change_pct"])
                flagged = [j for j in joints if e["sensitive"][j]]
                if flagged:
                    sensitive.append({"subject": sid, "mass_scale": float(k), "controller": ctrl, "joints": flagged})
            by_ctrl[ctrl] = row
        out["subjects"][sid] = by_ctrl
    out["worst_change_pct_within_5pct"] = worst
    out["sensitive"] = sensitive
    return out


def _mean_sd_over_starts(values: Sequence[float | None]) -> tuple[float | None, float | None]:
    """Mean and sample sd of the starts' values that exist (None: none does); identical starts give exactly their
    value and sd 0 (not rounding's 1e-18)."""
    ok = np.asarray([v for v in values if v is not None], np.float64)
    if not ok.size:
        return None, None
    if np.all(ok == ok[0]):
        return float(ok[0]), 0.0
    mean, sd = M.mean_sd(ok)
    return float(mean), float(sd)


def smoothness_over_starts(groups: Sequence[tuple[str, dict[str, Any] | None]]) -> dict[str, Any]:
    """The torque-rate RMS at the nominal mass over perturbed starts, per subject and controller (pure).

    ``groups``: (name, ``perturbed_robustness`` output or None) pairs, e.g. ("trained", ...), ("heldout", ...).
    Per subject: each controller's mean, sd and per-start values over the starts at scale 1.0, and whether the
    policy's and PD + feedforward's means are below plain PD's (None where a mean is missing), with the policy's
    reduction against PD in % (positive: smoother) and ``policy_vs_pd_within_spread``: the two means differ by less
    than the larger of their sds over the starts (the starts cannot tell them apart; None without both). Per group:
    the number of subjects, of those below PD, and of those within the spread. One deterministic start can fall on
    either side of PD where the starts spread more than the controllers differ (2014015 on the rig: PD 741-813 N*m/s
    over 4 starts, the sampling's aliasing of a physics-rate buzz, docs/evaluation.md)."""
    out: dict[str, Any] = {"subjects": {}, "groups": {}}
    for name, rp in groups:
        if not rp or not rp.get("subjects"):
            continue
        g = {"subjects": 0, "policy_below_pd": 0, "pd_ff_below_pd": 0, "policy_vs_pd_within_spread": 0, "starts": rp.get("starts")}
        for sid, by_ctrl in rp["subjects"].items():
            row: dict[str, Any] = {"group": name}
            for ctrl, by_scale in by_ctrl.items():
                e = by_scale.get(str(float(NOMINAL))) or {}
                row[ctrl] = {"mean": e.get("torque_rate_rms_mean"), "sd": e.get("torque_rate_rms_sd"),
                             "per_start": e.get("torque_rate_rms_per_start")}
            pd = (row.get("pd") or {}).get("mean")
            for ctrl in ("policy", "pd_ff"):
                mine = (row.get(ctrl) or {}).get("mean")
                below = None if mine is None or pd is None else bool(mine < pd)
                row[f"{ctrl}_below_pd"] = below
                g[f"{ctrl}_below_pd"] += int(bool(below))
            row["policy_reduction_vs_pd_pct"] = M.reduction_pct((row.get("policy") or {}).get("mean"), pd)
            pol = row.get("policy") or {}
            sds = [x for x in (pol.get("sd"), (row.get("pd") or {}).get("sd")) if x is not None]
            within = None if pol.get("mean") is None or pd is None or not sds else bool(abs(pol["mean"] - pd) < max(sds))
            row["policy_vs_pd_within_spread"] = within
            g["policy_vs_pd_within_spread"] += int(bool(within))
            g["subjects"] += 1
            out["subjects"][sid] = row
        out["groups"][name] = g
    return out
