"""The report's section "At other treadmill speeds" (``gait-mjx eval --speed-scales K ...``) from ``results["retimed"]``
(``speeds.speeds_results``): one row per retimed walker (source subject, K), then a summary line per K.
``report.markdown`` places it; without the flag there is no such group and no section."""

from __future__ import annotations

from typing import Any, Mapping

from gait_mjx.evaluation.metrics import mean_rmse, torque_rate_all
from gait_mjx.evaluation.report_format import fmt_num, fmt_pct

GROUP_NAMES = {"trained": "training subjects", "heldout": "held-out"}


def _pair(a: Any, b: Any, nd: int) -> str:
    return f"{fmt_num(a, nd)} / {fmt_num(b, nd)}"


def _yes_no(x: bool | None) -> str:
    return "–" if x is None else ("yes" if x else "**no**")


def _fell(entry: Mapping[str, Any], ctrls: tuple[str, ...]) -> str:
    fell = [f"{c} at {entry[c]['fall_time_s']:.2f} s" for c in ctrls if (entry.get(c) or {}).get("fell")]
    return ", ".join(fell) or "no"


def speeds_row(sid: str, e: Mapping[str, Any], with_ff: bool) -> str:
    """One retimed walker's row (``e``: its entry in ``results["retimed"]["subjects"]``)."""
    pol, pd = e.get("policy") or {}, e.get("pd") or {}
    ref = e.get("reference") or {}
    red = (e.get("comparison") or {}).get("rmse_reduction_pct") or {}
    ctrls = ("policy", "pd") + (("pd_ff",) if with_ff else ())
    rates = " / ".join(fmt_num(torque_rate_all(e.get(c) or {}), 0) for c in ctrls)
    src = e.get("source_subject_id", sid) + (" (held out)" if e.get("source_group") == "heldout" else "")
    return (f"| {src} | {e.get('speed_scale', 0):g} | {fmt_num(ref.get('speed_mps'), 2)} | {fmt_num(ref.get('stride_time_s'), 2)} | "
            f"{_pair(mean_rmse(pol, 'hip'), mean_rmse(pol, 'knee'), 4)} | {_pair(mean_rmse(pd, 'hip'), mean_rmse(pd, 'knee'), 4)} | "
            f"{fmt_pct(red.get('hip'))} / {fmt_pct(red.get('knee'))} | {rates} | "
            f"{_yes_no((e.get('against_pd') or {}).get('policy_smoother'))} | {_fell(e, ctrls)} |")


def _count(c: Mapping[str, Any], key: str, name: str) -> str:
    n, of, walkers = c.get(key, 0), c.get(f"{key}_of", 0), c.get("walkers", 0)
    return f"{n} of {of} {name}" + (f" ({walkers - of} without the numbers)" if of < walkers else "")


def speeds_summary(k: str, by: Mapping[str, Mapping[str, Any]]) -> str:
    """The summary line of scale ``k`` (``by``: its ``by_scale`` entry): in how many walkers of each source group the
    policy is below plain PD on both joints, and smoother than plain PD (and PD + feedforward, where it runs)."""
    groups = [(g, by[g]) for g in GROUP_NAMES if g in by] or [("all", by.get("all") or {})]

    def cell(key):
        return " and ".join(_count(c, key, GROUP_NAMES.get(g, "walkers")) for g, c in groups)

    line = (f"- ×{float(k):g}: the policy below plain PD on both joints in {cell('policy_below_pd_both')}; "
            f"smoother than plain PD in {cell('policy_smoother')}")
    if all("pd_ff_smoother" in c for _, c in groups):
        line += f" (PD + ff smoother than plain PD: {cell('pd_ff_smoother')})"
    return line + "."


def speeds_section(group: Mapping[str, Any]) -> list[str]:
    """The report's "At other treadmill speeds" section from ``results["retimed"]``; empty without walkers."""
    subj = group.get("subjects") or {}
    if not subj:
        return []
    with_ff = all("pd_ff" in e for e in subj.values())
    present = {e.get("source_group") for e in subj.values()}
    who = {frozenset({"trained"}): "the training subjects", frozenset({"heldout"}): "the held-out subjects"}.get(
        frozenset(present), "the training subjects and the held-out ones")
    scales = [f"×{float(k):g}" for k in group.get("speed_scales") or []]
    scales_text = " and ".join(filter(None, (", ".join(scales[:-1]), scales[-1] if scales else "")))
    L = ["## At other treadmill speeds (the subjects above, retimed; nominal mass)", ""]
    L.append(
        f"The subjects evaluated above - {who} - played at {scales_text} their own speed, as a treadmill gait "
        "trainer plays a recorded pattern at the belt speed a therapist sets: **not new people**, each walker is a "
        "subject's own reference retimed as `gait-mjx data retime` does (the joint and height patterns over the gait "
        "phase kept, the stride time divided by K, the speed multiplied by it; a time scaling of the measured gait, "
        "not a measured slow gait). At the nominal link mass only (no robustness to link mass is claimed at these "
        f"speeds), from the main rollouts' start, {fmt_num(group.get('duration_s'), 1)} s each, in rollouts of their "
        "own" + (" (PD + ff's feedforward learnt for the retimed stride)" if with_ff else "") + ". They count in none "
        "of the sections above: not in the method's table (the training subjects' means), the generalisation's "
        "held-out group or the perturbed starts.")
    L.append("")
    L.append("| source subject | K | belt speed (m/s) | stride time (s) | policy hip / knee RMSE (rad) | plain PD hip / knee RMSE (rad) | "
             "reduction vs PD hip / knee | torque-rate RMS (N·m/s) policy / PD" + (" / PD + ff" if with_ff else "")
             + " | policy smoother than PD | fell |")
    L.append("|---|---|---|---|---|---|---|---|---|---|")
    L.extend(speeds_row(sid, e, with_ff) for sid, e in subj.items())
    L.append("")
    L.append("RMSE: the mean per-cycle RMSE over the kept cycles, both legs averaged; reduction = 100 · (1 − policy / PD); "
             "torque-rate RMS at the tables' sampling (all actuated joints, over the kept cycles); smoother: the policy's "
             "below plain PD's.")
    L.append("")
    L.extend(speeds_summary(k, by) for k, by in (group.get("by_scale") or {}).items())
    L.append("")
    if group.get("notes"):
        L.extend(f"> {n}" for n in group["notes"])
        L.append("")
    return L
