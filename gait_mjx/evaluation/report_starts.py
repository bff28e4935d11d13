"""The report's sections computed over several perturbed starts (``gait-mjx eval --perturbed-starts N``):
"Robustness over perturbed starts" from ``robustness_perturbed`` (the link-mass change of the mean over the
starts, its sd, the walkers whose gait depends on the start), "Smoothness over perturbed starts" from
``smoothness_perturbed`` (the torque-rate RMS at the nominal mass over the starts) and that one's row of the
method's table. ``report.markdown`` places them."""

from __future__ import annotations

from typing import Any, Mapping

from gait_mjx.evaluation.report_format import fmt_num, fmt_pct


def perturbed_reset_text(reset: Mapping[str, Any]) -> str:
    """How the perturbed starts were perturbed, from ``robustness_perturbed.reset``."""
    noise = [f"±{reset[k]:g} {u} on the joint {what}" for k, u, what in
             (("noise_q_rad", "rad", "angles"), ("noise_dq_radps", "rad/s", "rates")) if reset.get(k)]
    if not reset.get("random_phase") and not noise:
        return "phase 0 without noise: the env config's reset is deterministic, so every start is the same"
    phase = "a random gait phase" if reset.get("random_phase") else "phase 0 (right foot strike)"
    return phase + (f", uniform noise of up to {' and '.join(noise)}" if noise else ", no noise")


def perturbed_section(rp: Mapping[str, Any]) -> list[str]:
    """The report's "Robustness over perturbed starts" section from ``robustness_perturbed``."""
    n = rp.get("starts")
    seeds = rp.get("seeds") or []
    frac = rp.get("sensitive_sd_frac", 0.1)
    scales = [float(s) for s in rp.get("mass_scales") or [] if float(s) != 1.0]
    L = ["## Robustness over perturbed starts (change of the mean over starts against scale 1.0)", ""]
    L.append(
        f"The training subjects at every link-mass scale under every controller, rolled out again from {n} perturbed "
        f"starts: the env config's own reset with seeds {', '.join(str(x) for x in seeds)} "
        f"({perturbed_reset_text(rp.get('reset') or {})}), {fmt_num(rp.get('duration_s'), 1)} s each; the tables above "
        "use one start (phase 0, no noise). Per start the mean per-cycle RMSE over its kept cycles, then mean and sd "
        "(sample sd) over the starts with stable cycles; the change is that of the mean against the mean at ×1.0.")
    L.append("")
    L.append("| subject | controller | joint | ×1 (mean over starts) | " + " | ".join(f"×{s:g}" for s in scales) + " |")
    L.append("|---|---|---|---|" + "---|" * len(scales))

    def flags(e):
        f = [f"{what} {e[k]}/{e.get('starts')}" for k, what in (("falls", "fell"), ("no_cycles", "no stable cycles")) if e.get(k)]
        return f" ({', '.join(f)})" if f else ""

    for sid, by_ctrl in (rp.get("subjects") or {}).items():
        for ctrl, by_scale in by_ctrl.items():
            for j in ("hip", "knee"):
                nom = by_scale.get("1.0") or {}
                cells = [f"{fmt_num((nom.get('rmse_mean_rad') or {}).get(j), 4)} rad (sd {fmt_num((nom.get('rmse_sd_rad') or {}).get(j), 4)} rad)"
                         + flags(nom) if nom else "–"]
                for s in scales:
                    e = by_scale.get(str(s)) or {}
                    cells.append(f"{fmt_pct((e.get('change_pct') or {}).get(j))} (sd {fmt_num((e.get('rmse_sd_rad') or {}).get(j), 4)} rad)"
                                 + flags(e) if e else "–")
                L.append(f"| {sid} | {ctrl} | {j} | " + " | ".join(cells) + " |")
    L.append("")
    sens = rp.get("sensitive") or []
    if sens:
        items = []
        for x in sens:
            e = ((rp["subjects"].get(x["subject"]) or {}).get(x["controller"]) or {}).get(str(float(x["mass_scale"]))) or {}
            js = ", ".join(f"{j} {fmt_num((e.get('rmse_mean_rad') or {}).get(j), 4)} ± {fmt_num((e.get('rmse_sd_rad') or {}).get(j), 4)} rad"
                           for j in x["joints"])
            items.append(f"{x['subject']} / {x['controller']} / ×{float(x['mass_scale']):g} ({js})")
        L.append(f"> sensitive: its gait depends on the start (sd over the starts above {100 * frac:g} % of the mean): "
                 + "; ".join(items))
    else:
        L.append(f"No subject x mass x controller is sensitive to the start: every sd over the starts is within "
                 f"{100 * frac:g} % of its mean.")
    L.append("")
    return L


GROUP_NAMES = {"trained": "training subjects", "heldout": "held-out"}


def smoothness_row(sm: Mapping[str, Any]) -> str:
    """The method table's row of ``smoothness_perturbed``: in how many subjects of each group the policy's (and PD +
    feedforward's) torque-rate RMS, as a mean over the perturbed starts, is below plain PD's."""
    groups = sm.get("groups") or {}
    starts = next((g.get("starts") for g in groups.values() if g.get("starts")), None)
    cells = []
    for ctrl in ("policy", "pd_ff"):
        cells.append(", ".join(f"{g.get(f'{ctrl}_below_pd')} of {g.get('subjects')} {GROUP_NAMES.get(name, name)}"
                               for name, g in groups.items()))
    spread = sum(int(g.get("policy_vs_pd_within_spread") or 0) for g in groups.values())
    return (f"| torque-rate RMS over {starts} perturbed starts at ×1 mass: subjects whose mean is below PD's | every subject | "
            f"{cells[0]} ({spread} within the spread of the starts) | (baseline; PD + ff: {cells[1]}) |")


def smoothness_section(sm: Mapping[str, Any]) -> list[str]:
    """The report's "Smoothness over perturbed starts" section from ``smoothness_perturbed``."""
    L = ["## Smoothness over perturbed starts (torque-rate RMS at the nominal mass)", ""]
    L.append("The torque-rate RMS (N·m/s, all actuated joints, over the kept cycles) of each subject at ×1 mass from the "
             "perturbed starts above (training subjects) and, in rollouts of their own, from the same starts for the "
             "held-out subjects: mean ± sd over the starts, then each start. The per-subject table above uses one start "
             "(phase 0, no noise); where the starts spread more than the controllers differ, that one start can fall on "
             "either side of PD, and the mean over starts is the comparison to read.")
    L.append("")
    L.append("| subject | trained on | policy | PD | PD + ff | policy vs PD (mean) | per start: policy / PD |")
    L.append("|---|---|---|---|---|---|---|")

    def ms(e):
        e = e or {}
        return "–" if e.get("mean") is None else f"{e['mean']:.1f} ± {fmt_num(e.get('sd'), 1)}"

    for sid, row in (sm.get("subjects") or {}).items():
        pol, pd = row.get("policy") or {}, row.get("pd") or {}
        per = " · ".join(f"{fmt_num(a, 0)} / {fmt_num(b, 0)}" for a, b in zip(pol.get("per_start") or [], pd.get("per_start") or []))
        mark = "" if row.get("policy_below_pd") is not False else " (rougher)"
        if row.get("policy_vs_pd_within_spread"):
            mark += " (within the spread)"
        L.append(f"| {sid} | {'yes' if row.get('group') == 'trained' else '**no**'} | {ms(pol)} | {ms(pd)} | {ms(row.get('pd_ff'))} | "
                 f"{fmt_pct(row.get('policy_reduction_vs_pd_pct'))}{mark} | {per} |")
    L.append("")
    L.append("policy vs PD = 100 · (1 − policy / PD) of the means: positive means the policy's torque changes more slowly; "
             "\"within the spread\": the means differ by less than the larger sd over the starts.")
    L.append("")
    return L
