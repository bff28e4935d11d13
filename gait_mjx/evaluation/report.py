"""``report.md`` and ``metrics.json`` of an evaluation: the method's numbers beside ours, and the figures.

``metrics.json`` (format ``gait_mjx.eval/1``) holds at least, for every evaluated subject and
controller (``policy`` = PD + DDPG residual, ``pd`` = the same PD with the residual off):

    subjects.<id>.<controller>.rmse_rad.<joint> = [mean, sd]   over the kept stable cycles (rad);
                                                  null when the walker had no stable cycle
        joint: hip, knee (both legs averaged per cycle), hip_r, hip_l, knee_r, knee_l
    subjects.<id>.<controller>.falls             number of nominal rollouts that fell (0 or 1 per seed)
    subjects.<id>.<controller>.torque_range_nm   {<actuator>|hip|knee: [min, max]} over the kept cycles
    subjects.<id>.<controller>.torque_rate_rms   {<actuator>|hip|knee|all: RMS of d tau/dt} (N*m/s)

plus ``rmse_deg``, ``max_error_rad``, ``time_to_below_threshold_s``, ``effort_nm2``, ``speed_mps``,
``cycles``; ``subjects.<id>.comparison`` (policy against PD, reduction in %), ``overall`` (mean +- sd over
subjects), ``robustness`` (RMSE change in % per link-mass scale), ``method`` (the article's numbers).

The sections over perturbed starts (``robustness_perturbed``, ``smoothness_perturbed``) are formatted in
``report_starts``, the walkers at other treadmill speeds (``retimed``, ``gait-mjx eval --speed-scales``) in
``report_speeds``, the table cells in ``report_format``; ``markdown`` puts every section in its place.
"""

from __future__ import annotations

import json
import pathlib
from typing import Any, Mapping

from gait_mjx.evaluation.metrics import METHOD, TRACKED, torque_rate_all
from gait_mjx.evaluation.report_format import fmt_mean_sd, fmt_num, fmt_pct
from gait_mjx.evaluation.report_speeds import speeds_section
from gait_mjx.evaluation.report_starts import perturbed_section, smoothness_row, smoothness_section
from gait_mjx.io_atomic import json_safe, write_text

FORMAT = "gait_mjx.eval/1"
JOINT_KEYS = ("hip", "knee") + TRACKED


def _signed(x: float | None, digits: int) -> str:
    return "–" if x is None else f"{x:+.{digits}f}"


def _rng(v: Any) -> str:
    return "–" if not v else f"{v[0]:.1f} .. {v[1]:.1f}"


def _rel(path: str | None, base: pathlib.Path) -> str | None:
    if not path:
        return None
    p = pathlib.Path(path)
    try:
        return str(p.relative_to(base))
    except ValueError:
        return str(p)


def markdown(results: Mapping[str, Any], out_dir: pathlib.Path) -> str:
    """The report as Markdown text (figure links relative to ``out_dir``)."""
    out_dir = pathlib.Path(out_dir)
    P = results["protocol"]
    subj = results["subjects"]
    rp = results.get("robustness_perturbed") or {}
    sm = results.get("smoothness_perturbed") or {}
    L: list[str] = []
    L.extend(intro_section(results))
    L.extend(headline_section(results))
    L.extend(notes_section(results.get("notes")))
    L.extend(table2_section(subj))
    L.extend(sampling_section(subj, P))
    L.extend(record_section(subj))
    L.extend(per_leg_section(subj))
    L.extend(generalisation_section(results.get("generalisation") or {}))
    L.extend(robustness_section(results.get("robustness") or {}))
    if rp.get("subjects"):
        L.extend(perturbed_section(rp))
    if sm.get("subjects"):
        L.extend(smoothness_section(sm))
    L.extend(speeds_section(results.get("retimed") or {}))
    L.extend(figures_section(results.get("figures") or {}, out_dir))
    L.extend(video_section(results.get("video") or {}, out_dir))
    L.extend(protocol_section(P))
    return "\n".join(L)


def intro_section(results: Mapping[str, Any]) -> list[str]:
    """The report's title and opening paragraphs: the rollouts, the rig's departures, the control gains and motors."""
    P = results["protocol"]
    L: list[str] = []
    L.append(f"# Evaluation of `{results.get('run_dir') or results.get('reference_source') or '?'}`")
    L.append("")
    L.append(
        f"Deterministic rollouts (no exploration noise, no auto-reset) of the trained policy (**PD + DDPG residual**) "
        f"and of **plain PD** (same gains, residual off) on the MJX walker; {P['duration_s']:.1f} s per rollout at "
        f"{1 / P['dt']:.0f} Hz. Gait cycles from right-foot strikes (debounced rising edges of contact); the first "
        f"{P['transient_cycles']} cycles are dropped as transient and the next {P['keep_cycles']} kept. RMSE per cycle, "
        f"then mean ± sd (sample sd) over the kept cycles; hip/knee = both legs averaged."
    )
    rig = results.get("rig") or {}
    if rig:
        L.append("")
        parts = [f"{100 * rig.get('body_weight_support_frac', 0):.0f} % body-weight support"]
        if rig.get("support_vertical_damping_ns_per_m_per_kg"):
            parts[0] += (f" with a damper in its vertical guide, {rig['support_vertical_damping_ns_per_m_per_kg']:g} N·s/m per kg "
                         "(it takes the hops of an unloaded walker; its force in % of body weight: docs/envs.md, \"The support's damper\")")
        parts.append(f"trunk harness {rig.get('trunk_harness_nm_per_rad', 0):g} N·m/rad")
        if rig.get("treadmill"):
            parts.append(f"treadmill: pelvis held fore-aft over a belt at {rig.get('belt_speed_scale', 1):g} x the subject's "
                         "speed, free vertically")
        if rig.get("foot_lifter_nm_per_rad_per_kg"):
            parts.append(f"elastic foot lifters {rig['foot_lifter_nm_per_rad_per_kg']:g} N·m/rad/kg "
                         f"(slack at {rig.get('foot_lifter_rest_angle_rad', 0):g} rad dorsiflexion)")
        L.append("The rig (a departure from the method, whose robot walks unsupported): " + "; ".join(parts) + ". "
                 "Cycles whose strike-to-strike time is off the subject's stride by more than "
                 f"{100 * P.get('stride_tolerance_frac', 0.15):.0f} % are not strides and are not kept.")
    gains = results.get("control") or {}
    if gains:
        L.append("")
        L.append("Control: " + ", ".join(f"{k} = {v:g}" if isinstance(v, (int, float)) else f"{k} = {v}"
                                         for k, v in gains.items() if not isinstance(v, bool)))
        hip_lim, knee_lim = gains.get("hip_torque_limit_nm"), gains.get("knee_torque_limit_nm")
        if isinstance(hip_lim, (int, float)) and isinstance(knee_lim, (int, float)):
            (h_lo, h_hi), (k_lo, k_hi) = METHOD["torque_range_nm"]["hip"], METHOD["torque_range_nm"]["knee"]
            L.append("")
            L.append(f"Motors: hip ±{hip_lim:g} N·m, knee ±{knee_lim:g} N·m. The method reports torques within hip "
                     f"{h_lo:g} .. {h_hi:g} and knee {k_lo:g} .. {k_hi:g} N·m; torques beyond them (the torque-range "
                     "rows) are a departure: docs/envs.md, \"The hip motor's size\".")
    L.append("")
    return L


def headline_section(results: Mapping[str, Any]) -> list[str]:
    """The report's "The method's numbers beside ours" section: the article's numbers against the overall results."""
    P = results["protocol"]
    ov = results.get("overall", {})
    L: list[str] = []
    L.append("## The method's numbers beside ours")
    L.append("")
    L.append(f"Ours: over the subjects {', '.join(ov.get('subjects') or [])} (the policy's training subjects when evaluated; "
             "held-out subjects are in the generalisation section). The article's ± is over its stable cycles; ours "
             "over subjects here, over cycles in the per-subject table.")
    L.append("")
    L.append("| quantity | method (article) | ours: PD + DDPG | ours: PD only |")
    L.append("|---|---|---|---|")

    def _n(ctrl):
        o = ov.get(ctrl) or {}
        return f" ({o.get('subjects_with_cycles', '?')} of {o.get('n', '?')} subjects)" if o.get("subjects_with_cycles") != o.get("n") else ""

    for j in ("hip", "knee"):
        mm, ms = METHOD["rmse_rad"][j]
        L.append(f"| {j} RMSE (rad), mean ± sd over subjects | {mm:.3f} ± {ms:.3f} | "
                 f"{fmt_mean_sd((ov.get('policy') or {}).get('rmse_rad', {}).get(j), 4)}{_n('policy')} | "
                 f"{fmt_mean_sd((ov.get('pd') or {}).get('rmse_rad', {}).get(j), 4)}{_n('pd')} |")
    for j in ("hip", "knee"):
        red = (ov.get("reduction_pct") or {}).get(j)
        pb = (ov.get("policy_better") or {}).get(j) or {}
        better = f" (lower in {pb['subjects']} of {pb['of']} subjects)" if pb.get("of") else ""
        L.append(f"| {j} RMSE reduction vs PD | ≈ {METHOD['reduction_vs_pd_pct']:.0f} %, every subject | {fmt_pct(red)}{better} | (baseline) |")
    for j in ("hip", "knee"):
        lo, hi = METHOD["torque_range_nm"][j]
        L.append(f"| {j} torque range (N·m), all subjects | {lo:g} .. {hi:g} | {_rng((ov.get('policy') or {}).get('torque_range_nm', {}).get(j))} | {_rng((ov.get('pd') or {}).get('torque_range_nm', {}).get(j))} |")
    L.append(f"| torque-rate RMS (N·m/s), mean over subjects | lower than PD | {fmt_num((ov.get('policy') or {}).get('torque_rate_rms'), 1)} | {fmt_num((ov.get('pd') or {}).get('torque_rate_rms'), 1)} |")
    sm = results.get("smoothness_perturbed") or {}
    if sm.get("groups"):
        L.append(smoothness_row(sm))
    L.append(f"| time until error stays < {P['error_threshold_rad']} rad (s), worst joint, mean over subjects | \"fast transient\" | {fmt_num((ov.get('policy') or {}).get('time_to_below_threshold_s'), 2)} | {fmt_num((ov.get('pd') or {}).get('time_to_below_threshold_s'), 2)} |")
    L.append(f"| time walked before a fall (s), mean (min) over subjects, of {P['duration_s']:.1f} s | 10 s | "
             f"{fmt_num((ov.get('policy') or {}).get('walked_s'), 1)} ({fmt_num((ov.get('policy') or {}).get('walked_min_s'), 1)}) | "
             f"{fmt_num((ov.get('pd') or {}).get('walked_s'), 1)} ({fmt_num((ov.get('pd') or {}).get('walked_min_s'), 1)}) |")
    L.append(f"| falls (nominal rollouts) | none in 10 s | {(ov.get('policy') or {}).get('falls', '–')} / {(ov.get('policy') or {}).get('n', '–')} | {(ov.get('pd') or {}).get('falls', '–')} / {(ov.get('pd') or {}).get('n', '–')} |")
    rob = results.get("robustness") or {}
    worst = rob.get("worst_change_pct_within_5pct") or {}
    for j in ("hip", "knee"):
        lim = METHOD["mass_robustness_max_increase_pct"][j]
        L.append(f"| {j} RMSE change under ±5 % link mass (worst subject) | < +{lim:g} % | {fmt_pct((worst.get('policy') or {}).get(j))} | {fmt_pct((worst.get('pd') or {}).get(j))} |")
    worst_rad = rob.get("worst_change_rad_within_5pct") or {}
    if worst_rad.get("policy"):
        lim, ref = METHOD["mass_robustness_max_increase_pct"], METHOD["rmse_rad"]
        L.append("| the same increase in rad (worst subject), hip / knee | "
                 + " / ".join(f"< {lim[j] / 100 * ref[j][0]:.4f}" for j in ("hip", "knee")) + " (the method's % of its own RMSE) | "
                 + " | ".join(" / ".join(_signed((worst_rad.get(c) or {}).get(j), 4) for j in ("hip", "knee")) for c in ("policy", "pd"))
                 + " |")
    rp = results.get("robustness_perturbed") or {}
    if rp.get("subjects"):
        lim = METHOD["mass_robustness_max_increase_pct"]
        pw = rp.get("worst_change_pct_within_5pct") or {}
        L.append(f"| RMSE change under ±5 % link mass over {rp.get('starts')} perturbed starts (worst subject), hip / knee | "
                 f"< +{lim['hip']:g} % / < +{lim['knee']:g} % | "
                 + " | ".join(f"{fmt_pct((pw.get(c) or {}).get('hip'))} / {fmt_pct((pw.get(c) or {}).get('knee'))}" for c in ("policy", "pd"))
                 + " |")
    if ov.get("pd_ff"):
        pf = ov["pd_ff"]
        L.append(f"| stronger baseline, PD + feedforward (ILC, no residual): hip / knee RMSE (rad) | - | "
                 f"policy {fmt_pct((ov.get('reduction_vs_pd_ff_pct') or {}).get('hip'))} / {fmt_pct((ov.get('reduction_vs_pd_ff_pct') or {}).get('knee'))} against it | "
                 f"{fmt_mean_sd((pf.get('rmse_rad') or {}).get('hip'), 4)} / {fmt_mean_sd((pf.get('rmse_rad') or {}).get('knee'), 4)} "
                 f"({fmt_pct((ov.get('pd_ff_reduction_vs_pd_pct') or {}).get('hip'))} / {fmt_pct((ov.get('pd_ff_reduction_vs_pd_pct') or {}).get('knee'))} vs PD); "
                 f"torque-rate RMS {fmt_num(pf.get('torque_rate_rms'), 1)} |")
    L.append("")
    return L


def notes_section(notes: Any) -> list[str]:
    """The report's notes as block quotes under the headline table; empty when there are none."""
    if not notes:
        return []
    return [f"> {n}" for n in notes] + [""]


def table2_section(subjects: Mapping[str, Any]) -> list[str]:
    """The report's "Policy against PD, per subject" section (the article's Table 2)."""
    L = ["## Policy against PD, per subject (the article's Table 2)", ""]
    L.append("| subject | trained on | controller | hip RMSE (rad) | knee RMSE (rad) | hip RMSE (deg) | knee RMSE (deg) | max err (rad) | torque-rate RMS (N·m/s) | effort (N²m²) | speed (m/s, subject's) | stride (s, subject's) | cycles kept | fell |")
    L.append("|---|---|---|---|---|---|---|---|---|---|---|---|---|---|")
    for sid, s in subjects.items():
        for ctrl in ("policy", "pd", "pd_ff"):  # pd_ff: PD + feedforward, where the run has one
            m = s.get(ctrl)
            if m is None:
                continue
            r = m.get("rmse_rad") or {}
            d = m.get("rmse_deg") or {}
            mx = m.get("max_error_rad") or {}
            tr = torque_rate_all(m)
            spd = m.get("speed_mps")
            ref_spd = (s.get("reference") or {}).get("speed_mps")
            fell = "yes at %.2f s" % m["fall_time_s"] if m.get("fell") else "no"
            L.append(
                f"| {sid} | {'yes' if s.get('trained_on') else '**no**'} | {ctrl} | {fmt_mean_sd(r.get('hip'), 4)} | {fmt_mean_sd(r.get('knee'), 4)} | "
                f"{fmt_mean_sd(d.get('hip'), 2)} | {fmt_mean_sd(d.get('knee'), 2)} | {fmt_num(max([v for v in mx.values() if v is not None], default=None))} | {fmt_num(tr, 1)} | "
                f"{fmt_num(m.get('effort_nm2'), 0)} | {fmt_num(spd, 2)} ({fmt_num(ref_spd, 2)}) | "
                f"{fmt_num((m.get('stride_time_s') or [None])[0], 2)} ({fmt_num((s.get('reference') or {}).get('stride_time_s'), 2)}) | "
                f"{(m.get('cycles') or {}).get('kept', 0)} | {fell} |"
            )
        c = s.get("comparison") or {}
        if c:
            rr = c.get("rmse_reduction_pct") or {}
            L.append(
                f"| {sid} | | reduction vs PD | {fmt_pct(rr.get('hip'))} | {fmt_pct(rr.get('knee'))} | | | | "
                f"{fmt_pct((c.get('torque_rate_reduction_pct') or {}).get('all'))} | {fmt_pct(c.get('effort_reduction_pct'))} | | | | |"
            )
    L.append("")
    L.append("Reduction = 100 · (1 − policy / PD): positive means the policy's value is lower.")
    L.append("")
    return L


def _span(tq: Mapping[str, Any], keys: tuple[str, ...]) -> list[float] | None:
    """The [min, max] over the torque ranges ``tq`` of those of ``keys`` it has; None when it has none."""
    ks = [k for k in keys if k in tq]
    return [min(tq[k][0] for k in ks), max(tq[k][1] for k in ks)] if ks else None


def record_section(subjects: Mapping[str, Any]) -> list[str]:
    """The report's "Whole record" section: start to end or fall, transient included (comparable when walkers fall)."""
    L = ["## Whole record (from the start to the end or the fall, transient included)", ""]
    L.append("| subject | controller | walked (s) | fell | hip RMSE (rad) | knee RMSE (rad) | hip torque (N·m) | knee torque (N·m) | torque-rate RMS (N·m/s) |")
    L.append("|---|---|---|---|---|---|---|---|---|")
    for sid, s in subjects.items():
        for ctrl in ("policy", "pd"):
            m = s.get(ctrl)
            if m is None:
                continue
            rec = m.get("record") or {}
            rr = rec.get("rmse_rad") or {}
            tq = rec.get("torque_range_nm") or {}
            L.append(
                f"| {sid} | {ctrl} | {fmt_num(rec.get('duration_s'), 2)} | {'yes' if m.get('fell') else 'no'} | {fmt_num(rr.get('hip'), 4)} | "
                f"{fmt_num(rr.get('knee'), 4)} | {_rng(_span(tq, ('hip_r', 'hip_l')))} | {_rng(_span(tq, ('knee_r', 'knee_l')))} | {fmt_num(rec.get('torque_rate_rms'), 1)} |"
            )
    L.append("")
    return L


def per_leg_section(subjects: Mapping[str, Any]) -> list[str]:
    """The report's "Per leg, torques and settling" section."""
    L = ["## Per leg, torques and settling", ""]
    L.append("| subject | controller | hip_r | hip_l | knee_r | knee_l | hip torque (N·m) | knee torque (N·m) | in method's range (hip / knee) | settle < 0.1 rad (s) hip / knee |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    for sid, s in subjects.items():
        for ctrl in ("policy", "pd"):
            m = s.get(ctrl)
            if m is None:
                continue
            r = m.get("rmse_rad") or {}
            tq = m.get("torque_range_nm") or {}
            w = m.get("torque_within_method_range") or {}
            st = m.get("time_to_below_threshold_s") or {}
            L.append(
                f"| {sid} | {ctrl} | {fmt_mean_sd(r.get('hip_r'), 4)} | {fmt_mean_sd(r.get('hip_l'), 4)} | {fmt_mean_sd(r.get('knee_r'), 4)} | {fmt_mean_sd(r.get('knee_l'), 4)} | "
                f"{_rng(tq.get('hip'))} | {_rng(tq.get('knee'))} | "
                f"{fmt_num(100 * w['hip'], 0) if 'hip' in w else '–'} % / {fmt_num(100 * w['knee'], 0) if 'knee' in w else '–'} % | "
                f"{fmt_num(st.get('hip'), 2)} / {fmt_num(st.get('knee'), 2)} |"
            )
    L.append("")
    L.append("Settling time: from the start of the rollout until the absolute error stays below the threshold for the rest of the record (– = never).")
    L.append("")
    return L


def generalisation_section(gen: Mapping[str, Any]) -> list[str]:
    """The report's "Generalisation" section (trained against held-out subjects); empty without held-out subjects."""
    if not gen.get("heldout_subjects"):
        return []
    L = ["## Generalisation: subjects the policy did not train on", ""]
    L.append(f"Trained on: {', '.join(gen.get('trained_subjects') or []) or '–'}; held out: {', '.join(gen['heldout_subjects'])}.")
    L.append("")
    L.append("| subjects | controller | hip RMSE (rad) | knee RMSE (rad) | falls | reduction vs PD hip / knee |")
    L.append("|---|---|---|---|---|---|")
    for label, key in (("trained", "trained_overall"), ("held out", "heldout_overall")):
        o = gen.get(key) or {}
        for ctrl in ("policy", "pd"):
            oc = o.get(ctrl) or {}
            red = o.get("reduction_pct") or {}
            L.append(
                f"| {label} ({oc.get('n', 0)}) | {ctrl} | {fmt_mean_sd((oc.get('rmse_rad') or {}).get('hip'), 4)} | "
                f"{fmt_mean_sd((oc.get('rmse_rad') or {}).get('knee'), 4)} | {oc.get('falls', '–')} | "
                + (f"{fmt_pct(red.get('hip'))} / {fmt_pct(red.get('knee'))}" if ctrl == "policy" else "") + " |"
            )
    L.append("")
    L.append("Mean ± sd over subjects of each subject's mean RMSE over its kept cycles (subjects without stable cycles are left out).")
    L.append("")
    return L


def robustness_section(rob: Mapping[str, Any]) -> list[str]:
    """The report's "Robustness to link-mass error" section from ``robustness``; empty without subjects."""
    if not rob.get("subjects"):
        return []
    L = ["## Robustness to link-mass error (RMSE change against scale 1.0)", ""]
    scales = [s for s in rob["mass_scales"] if float(s) != 1.0]
    L.append("| subject | controller | joint | " + " | ".join(f"×{float(s):g}" for s in scales) + " |")
    L.append("|---|---|---|" + "---|" * len(scales))
    for sid, by_ctrl in rob["subjects"].items():
        for ctrl, by_scale in by_ctrl.items():
            for j in ("hip", "knee"):
                cells = []
                for s in scales:
                    e = by_scale.get(str(float(s))) or {}
                    cell = fmt_pct((e.get("change_pct") or {}).get(j))
                    if e.get("fell"):
                        cell += " (fell)"
                    cells.append(cell)
                L.append(f"| {sid} | {ctrl} | {j} | " + " | ".join(cells) + " |")
    L.append("")
    L.append(f"The method reports less than +{METHOD['mass_robustness_max_increase_pct']['hip']:g} % (hip) and "
             f"+{METHOD['mass_robustness_max_increase_pct']['knee']:g} % (knee) at ±5 % link mass.")
    L.append("")
    return L


def figures_section(figs: Mapping[str, Any], out_dir: pathlib.Path) -> list[str]:
    """The report's "Figures" section, links relative to ``out_dir``; empty without figures."""
    if not figs:
        return []
    out_dir = pathlib.Path(out_dir)
    L = ["## Figures", ""]
    for name, p in figs.get("overall", {}).items():
        if p:
            L.append(f"### {name.replace('_', ' ')}")
            L.append(f"![{name}]({_rel(p, out_dir)})")
            L.append("")
    for sid, by_name in figs.get("subjects", {}).items():
        L.append(f"### subject {sid}")
        for name, p in by_name.items():
            if p:
                L.append(f"![{sid} {name}]({_rel(p, out_dir)})")
        L.append("")
    return L


def video_section(vid: Mapping[str, Any], out_dir: pathlib.Path) -> list[str]:
    """The report's "Video" section, a link relative to ``out_dir`` or the message why there is none; empty without."""
    if not vid:
        return []
    out_dir = pathlib.Path(out_dir)
    L = ["## Video", ""]
    if vid.get("path"):
        L.append(f"[{pathlib.Path(vid['path']).name}]({_rel(vid['path'], out_dir)}) ({vid.get('message', '')})")
    else:
        L.append(vid.get("message", "no video"))
    L.append("")
    return L


def protocol_section(protocol: Mapping[str, Any]) -> list[str]:
    """The report's closing "Protocol" section: every protocol setting as a list item."""
    return ["## Protocol", ""] + [f"- `{k}`: {v}" for k, v in protocol.items()] + [""]


def sampling_names(control_dt_s: float = 0.01, physics_dt_s: float = 0.002) -> dict[str, str]:
    """The three samplings' column names, with their rates (an older metrics file, without ``physics_dt_s`` in its
    protocol, was written at the 2 ms physics step of then)."""
    c, p = f"{1 / control_dt_s:.0f} Hz", f"{1 / physics_dt_s:.0f} Hz"
    return {"control_last": f"{c}, last physics step (the tables')", "control_mean": f"{c}, control-step mean",
            "physics": f"{p}, every physics step"}


def sampling_section(subj: Mapping[str, Any], protocol: Mapping[str, Any] | None = None) -> list[str]:
    """The report's "Torque rate by sampling" section: each subject's torque-rate RMS at the nominal mass sampled
    three ways (``torque_rate_by_sampling``), policy / PD / PD + ff, and per sampling in how many subjects the
    policy's is below PD's; the rates named from ``protocol`` (``dt``, ``physics_dt_s``). Empty when no walker has
    the extra samplings (an older metrics file)."""
    P = protocol or {}
    names = sampling_names(P.get("dt") or 0.01, P.get("physics_dt_s") or 0.002)
    rows, below = [], {k: [0, 0] for k in names}
    for sid, s in subj.items():
        by = {c: ((s.get(c) or {}).get("torque_rate_by_sampling") or {}) for c in ("policy", "pd", "pd_ff")}
        if not any(by[c].get("physics") is not None for c in by):
            continue
        cells = []
        for k in names:
            vals = [by[c].get(k) for c in ("policy", "pd", "pd_ff")]
            cells.append(" / ".join(fmt_num(v, 0) for v in vals))
            if vals[0] is not None and vals[1] is not None:
                below[k][1] += 1
                below[k][0] += int(vals[0] < vals[1])
        rows.append(f"| {sid} | {'yes' if s.get('trained_on') else '**no**'} | " + " | ".join(cells) + " |")
    if not rows:
        return []
    L = ["## Torque rate by sampling (N·m/s, nominal mass: policy / PD / PD + ff)", ""]
    L.append("The torque-rate RMS of the tables above differences the last physics step's torque of each control step at "
             "the control rate. The PD law runs at the physics rate, so the applied torque also changes within a control "
             "step; an oscillation faster than half the control rate is aliased there (and its value depends on where the "
             "samples fall). Beside it: the same of each control step's mean torque, and the rate at the physics rate "
             "itself (everything the motor is asked to do).")
    L.append("")
    L.append("| subject | trained on | " + " | ".join(names.values()) + " |")
    L.append("|---|---|" + "---|" * len(names))
    L.extend(rows)
    L.append("")
    L.append("Policy below PD: " + "; ".join(f"{names[k].split(' (')[0]} {b} of {n}" for k, (b, n) in below.items()) + ".")
    L.append("")
    return L


def write_report(results: Mapping[str, Any], out_dir: pathlib.Path) -> tuple[pathlib.Path, pathlib.Path]:
    """Write ``out_dir/metrics.json`` and ``out_dir/report.md``; returns both paths."""
    out_dir = pathlib.Path(out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    doc = {"format": FORMAT, **json_safe(dict(results))}
    jp = out_dir / "metrics.json"
    write_text(jp, json.dumps(doc, indent=1, allow_nan=False))
    mp = out_dir / "report.md"
    write_text(mp, markdown(doc, out_dir))
    return mp, jp


def check_schema(doc: Mapping[str, Any]) -> list[str]:
    """Problems with a metrics.json document against the contract (empty list = fine)."""
    problems = []
    if doc.get("format") != FORMAT:
        problems.append(f"format must be {FORMAT!r}")
    subjects = doc.get("subjects")
    if not isinstance(subjects, dict) or not subjects:
        return problems + ["subjects: missing or empty"]
    for sid, s in subjects.items():
        for ctrl in ("policy", "pd"):
            m = s.get(ctrl)
            if not isinstance(m, dict):
                problems.append(f"subjects.{sid}.{ctrl}: missing")
                continue
            for key in ("falls", "torque_range_nm", "torque_rate_rms", "rmse_rad"):
                if key not in m:
                    problems.append(f"subjects.{sid}.{ctrl}.{key}: missing")
                elif key != "falls" and not isinstance(m[key], dict):
                    problems.append(f"subjects.{sid}.{ctrl}.{key}: expected an object, got {m[key]!r}")
            r = m.get("rmse_rad") if isinstance(m.get("rmse_rad"), dict) else {}
            kept = m.get("cycles", {}).get("kept", 0) > 0
            for j in JOINT_KEYS:
                if j not in r:
                    problems.append(f"subjects.{sid}.{ctrl}.rmse_rad.{j}: missing")
                    continue
                v = r[j]
                ok = isinstance(v, list) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)
                if kept and not ok:
                    problems.append(f"subjects.{sid}.{ctrl}.rmse_rad.{j}: expected [mean, sd], got {v!r}")
                if not kept and v is not None:
                    problems.append(f"subjects.{sid}.{ctrl}.rmse_rad.{j}: no stable cycles, expected null, got {v!r}")
    return problems
