"""``gait-mjx eval --speed-scales K [K ...]``: the evaluated subjects at other treadmill speeds.

A treadmill gait trainer plays a subject's recorded pattern at the belt speed a therapist sets, often slower than
the subject walked. With the flag, every subject evaluated (the training ones and the held-out ones) is evaluated
again with its reference retimed at each K (``gait_mjx.data.reference.retimed``, as ``gait-mjx data retime`` does:
the joint and height patterns over the gait phase kept, the stride time divided by K, the speed multiplied by it;
id ``<id>@<K>x``). K = 1 is skipped: the subject already runs at its own speed.

These walkers are the same people played slower, not new people, so they are a group of their own
(``results["retimed"]``): they count neither in the training subjects' means (``overall``), nor in the
generalisation's held-out group, nor in the perturbed starts. They run at the nominal link mass only, from the
main rollouts' start, in rollouts of their own (``plan.speeds_plan``), so that no other number of the evaluation
depends on them.

    walkers = retimed_walkers(subjects, (0.8, 0.65), trained_ids)   # every subject at 0.8, then every one at 0.65
    plan = eval_plan(subjects, trained_ids, retimed=walkers)
    group = speeds_results(records, walkers, trained_ids, cycles)   # what results["retimed"] holds
"""

from __future__ import annotations

import math
from typing import Any, Sequence

from gait_mjx.data.reference import RETIMED_SEPARATOR, retimed
from gait_mjx.evaluation import metrics as M
from gait_mjx.evaluation.plan import NOMINAL, EvaluationError
from gait_mjx.evaluation.results import Record, add_metrics, controller_entries, controllers_of, no_cycles_note, subject_notes

FLAG = "--speed-scales"
GROUPS = ("trained", "heldout")  # the source subject's group: one the policy trained on, or one held out


def speed_scales_error(values: Sequence[float] | None) -> str | None:
    """What is wrong with the ``--speed-scales`` values, as one line (None: nothing, or the flag not given). Each
    must be finite and > 0, and one of them other than 1. Whether a scale keeps every subject's stride time and
    speed in range depends on the subjects (``retimed_walkers``)."""
    if values is None:
        return None
    if not len(values):
        return f"{FLAG}: give at least one speed scale K (the subject's speed x K), e.g. {FLAG} 0.8 0.65"
    for v in values:
        if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
            return f"{FLAG} {v!r}: a speed scale must be a finite number > 0 (the subject's speed x K; 1 = its own speed)"
    if all(float(v) == 1.0 for v in values):
        return (f"{FLAG} 1: no scale other than 1 (the subjects already run at their own speed); give the slower or "
                f"faster ones, e.g. {FLAG} 0.8 0.65")
    return None


def check_speed_scales(values: Sequence[float]) -> tuple[float, ...]:
    """The speed scales other than 1, each once, in the order given; ``speed_scales_error``'s line otherwise."""
    problem = speed_scales_error(values)
    if problem:
        raise EvaluationError(problem)
    return tuple(dict.fromkeys(float(v) for v in values if float(v) != 1.0))


def retimed_walkers(subjects: Sequence, speed_scales: Sequence[float], trained_ids: Sequence[str] = ()) -> tuple:
    """Every subject of ``subjects`` retimed at every scale of ``speed_scales`` other than 1 (``retimed``), scale by
    scale in the order given (every subject at the first scale, then at the next). Refuses subjects that are
    already retimed (ids with ``@``: the run trained on, or the held-out file holds, gaits at other speeds) and a
    scale that takes a subject's stride time or speed out of the reference's ranges, naming the flag."""
    scales = check_speed_scales(speed_scales)
    done = [s.subject_id for s in subjects if RETIMED_SEPARATOR in s.subject_id]
    if done:
        where = ("the run trained on gaits at other speeds already; evaluate it without " + FLAG) \
            if set(done) & set(trained_ids) else \
            ("the held-out or --reference subjects hold gaits at other speeds already; drop them (--no-heldout, or "
             "a file of subjects at their own speed)")
        shown = ", ".join(done[:4]) + (f" and {len(done) - 4} more" if len(done) > 4 else "")
        raise EvaluationError(f"{FLAG}: subjects {shown} are already retimed ('{RETIMED_SEPARATOR}' in the id): {where}")
    return tuple(retimed(s, k, where=FLAG) for k in scales for s in subjects)


def against_pd(entry: dict[str, Any]) -> dict[str, Any]:
    """A walker's policy against plain PD (``entry``: its controller entries): the policy's mean RMSE below PD's
    per joint and on both, its torque-rate RMS below PD's (smoother), and PD + feedforward's where it runs (None
    where a number is missing)."""
    def below(a, b):
        return None if a is None or b is None else bool(a < b)

    pol, pd = entry["policy"], entry["pd"]
    joints = {j: below(M.mean_rmse(pol, j), M.mean_rmse(pd, j)) for j in ("hip", "knee")}
    out: dict[str, Any] = {
        "policy_below_pd": joints,
        "policy_below_pd_both": None if None in joints.values() else all(joints.values()),
        "policy_smoother": below(M.torque_rate_all(pol), M.torque_rate_all(pd)),
    }
    if "pd_ff" in entry:
        out["pd_ff_smoother"] = below(M.torque_rate_all(entry["pd_ff"]), M.torque_rate_all(pd))
    return out


def counts(entries: Sequence[dict[str, Any]]) -> dict[str, Any]:
    """How many of ``entries`` (retimed walkers' entries) have the policy below plain PD on both joints, and smoother
    than it (and PD + feedforward smoother, where it runs), each of how many that have both numbers."""
    def tally(key):
        vals = [e["against_pd"].get(key) for e in entries]
        return sum(v is True for v in vals), sum(v is not None for v in vals)

    out: dict[str, Any] = {"walkers": len(entries)}
    for key in ("policy_below_pd_both", "policy_smoother") + (("pd_ff_smoother",) if entries and all(
            "pd_ff_smoother" in e["against_pd"] for e in entries) else ()):
        out[key], out[f"{key}_of"] = tally(key)
    return out


def speeds_results(records: dict[tuple[str, float, str], Record], walkers: Sequence, trained_ids: Sequence[str],
                   cycles: M.CycleConfig = M.CycleConfig()) -> dict[str, Any]:
    """The retimed walkers' results group (pure, from their records at the nominal mass; sets the records' metrics).

    ``subjects.<id>``: the source subject and its group, the scale, the retimed and measured speed and stride time
    (``reference``), each controller's metrics and the comparisons as in ``results["subjects"]``, and ``against_pd``.
    ``by_scale.<K>``: ``counts`` over every walker at K (``all``) and per source group. ``notes``: the notes of
    ``results.subject_notes`` on these walkers."""
    add_metrics(records, walkers, cycles)
    ctrls = controllers_of(records)
    trained = set(trained_ids)
    group: dict[str, Any] = {
        "what": "the evaluated subjects' own references retimed (the stride time divided by the speed scale), not new "
                "people; at the nominal link mass only; not counted in overall, generalisation or the perturbed starts",
        "speed_scales": [], "mass_scale": NOMINAL,
        "duration_s": max(len(r.signals["q"]) * r.dt for r in records.values()),
        "subjects": {}, "by_scale": {}, "notes": [],
    }
    no_cycles: list[str] = []
    for w in walkers:
        rt = w.characteristics["retimed"]
        src = rt["source_subject_id"]
        entry: dict[str, Any] = {
            "source_subject_id": src, "source_group": "trained" if src in trained else "heldout",
            "speed_scale": float(rt["speed_scale"]),
            "reference": {"speed_mps": w.speed_mps, "stride_time_s": w.stride_time_s,
                          "measured_speed_mps": rt["measured_speed_mps"], "measured_stride_time_s": rt["measured_stride_time_s"],
                          "height_m": w.height_m, "mass_kg": w.mass_kg},
            **controller_entries(records, w.subject_id, ctrls),
        }
        entry["against_pd"] = against_pd(entry)
        group["subjects"][w.subject_id] = entry
        notes, fell = subject_notes(w, entry, cycles)
        group["notes"].extend(notes)
        no_cycles.extend(fell)
    if no_cycles:
        group["notes"].append(no_cycles_note(no_cycles, see="the fell column"))
    entries = list(group["subjects"].values())
    group["speed_scales"] = list(dict.fromkeys(e["speed_scale"] for e in entries))
    for k in group["speed_scales"]:
        at_k = [e for e in entries if e["speed_scale"] == k]
        by = {"all": counts(at_k)}
        for g in GROUPS:
            if any(e["source_group"] == g for e in at_k):
                by[g] = counts([e for e in at_k if e["source_group"] == g])
        group["by_scale"][str(k)] = by
    return group
