"""The evaluation of a run: rollouts -> metrics -> comparison, robustness, generalisation -> figures, video, report.

    results = evaluate(policy, eval_plan(subjects, trained_ids), trained_ids, out_dir=run_dir / "eval")

``policy`` is anything with ``act(obs) -> action`` (batched, jit-able), ``observation_size``,
``env_config`` and ``subjects`` - the trainer's ``TrainedPolicy`` (``load_run``) or a test policy
(``SimplePolicy``). Subjects the policy did not train on (``trained_ids``) are its generalisation test.
The plan (``gait_mjx.evaluation.plan``: subjects x link-mass scales x {policy, pd, pd_ff}) runs in one vmap
per harmonic count (one compile), through ``plan.run_plan`` as ``gait-mjx sweep``'s does. The metrics of the
rollouts become the results dict in ``results.py`` (``assemble``).
"""

from __future__ import annotations

import dataclasses
import pathlib
import time
from typing import Any, Callable, Sequence

import numpy as np

from gait_mjx.evaluation.plan import (  # noqa: F401  (EvaluationError, SimplePolicy, default_mass_scales: this API's)
    EvalPlan,
    EvaluationError,
    SimplePolicy,
    default_mass_scales,
    eval_plan,
    feedforward_adapt_of,
    feedforward_of,
    heldout_perturbed_plan,
    perturbed_plan,
    plan_env_config,
    run_plan,
    speeds_plan,
)
from gait_mjx.evaluation.results import NOMINAL, Record, assemble, perturbed_robustness, smoothness_over_starts  # noqa: F401  (Record: part of this API)
from gait_mjx.evaluation.speeds import speeds_results


# ----------------------------------------------------------------------------------------------
# run folders


def find_checkpoints(run_dir: pathlib.Path) -> list[pathlib.Path]:
    """Checkpoint step folders under run_dir/checkpoints (Orbax: one numbered folder per saved step)."""
    ck = pathlib.Path(run_dir) / "checkpoints"
    if not ck.is_dir():
        return []
    return sorted((p for p in ck.iterdir() if p.is_dir() and p.name.split("_")[-1].isdigit() and any(p.iterdir())),
                  key=lambda p: int(p.name.split("_")[-1]))


def load_run(run_dir: str | pathlib.Path):
    """The trained policy of ``run_dir`` (``gait_mjx.training.run.load_trained_policy``), with clear errors."""
    run_dir = pathlib.Path(run_dir)
    if not run_dir.is_dir():
        raise EvaluationError(f"{run_dir}: no such run folder (train one first: make train, or gait-mjx train --run-dir {run_dir})")
    if not find_checkpoints(run_dir):
        raise EvaluationError(
            f"{run_dir}: no checkpoint under {run_dir / 'checkpoints'} (the run has not saved one yet; train longer or "
            f"point --run-dir at a finished run)"
        )
    try:
        from gait_mjx.training.run import load_trained_policy
    except ImportError as e:
        raise EvaluationError(f"cannot load a trained policy: the trainer (gait_mjx.training.run) is not available ({e})") from e
    return load_trained_policy(run_dir)


def select_subjects(policy, reference: str | pathlib.Path | None, subject_ids: Sequence[str] | None, heldout: str | pathlib.Path | None):
    """The subjects to evaluate: from ``reference`` (a file) or the policy's own, optionally filtered by
    ``subject_ids`` (ids may then also come from ``heldout``). With neither a reference nor ids, the
    subjects of ``heldout`` (a file of subjects the policy did not train on; skipped for per-subject runs)
    are added. Returns (subjects, trained_ids, source description)."""
    from gait_mjx.data.reference import load_references

    trained = [s.subject_id for s in policy.subjects]
    if reference is not None:
        subjects = load_references(reference, subject_ids)
        src = str(reference)
        heldout = None  # an explicit reference file is the whole set
    else:
        subjects = list(policy.subjects)
        src = "the run's training subjects"
        if subject_ids:
            by_id = {s.subject_id: s for s in subjects}
            extra = []
            if heldout is not None and pathlib.Path(heldout).is_file():
                extra = load_references(heldout)
                by_id.update({s.subject_id: s for s in extra if s.subject_id not in by_id})
            missing = [i for i in subject_ids if i not in by_id]
            if missing:
                raise EvaluationError(
                    f"subjects {missing} are not among the run's training subjects {trained}"
                    + (f" or {heldout}" if extra else "") + "; give --reference FILE holding them"
                )
            subjects = [by_id[i] for i in subject_ids]
            heldout = None
    if heldout is not None and pathlib.Path(heldout).is_file() and getattr(policy, "per_subject", False):
        heldout = None  # one actor per trained subject: none for held-out subjects
    if heldout is not None and pathlib.Path(heldout).is_file():
        have = {s.subject_id for s in subjects}
        add = [s for s in load_references(heldout) if s.subject_id not in have]
        if add:
            subjects = subjects + add
            src += f" + held-out {heldout}"
    return subjects, trained, src


# ----------------------------------------------------------------------------------------------
# evaluation


def rig_summary(env_cfg) -> dict[str, Any]:
    """The rehabilitation rig the rollouts ran in (body-weight support and its damper, harness, treadmill, foot lifters)."""
    sup, tm, lf = env_cfg.support, env_cfg.treadmill, env_cfg.lifter
    return {"body_weight_support_frac": sup.fraction, "trunk_harness_nm_per_rad": sup.pitch_stiffness_nm_per_rad,
            "trunk_harness_nms_per_rad": sup.pitch_damping_nms_per_rad,
            "support_vertical_damping_ns_per_m_per_kg": sup.vertical_damping_ns_per_m_per_kg,
            "treadmill": bool(tm.enabled), "belt_speed_scale": tm.belt_speed_scale,
            "foot_lifter_nm_per_rad_per_kg": lf.stiffness_nm_per_rad_per_kg, "foot_lifter_rest_angle_rad": lf.rest_angle_rad}


def reference_heights(subject, phase: np.ndarray, coeffs: np.ndarray | None = None) -> np.ndarray:
    """Reference hip and ankle heights [T, 3] at ``phase`` [T] (NumPy Fourier evaluation) from ``coeffs``
    [3, 2H+1], by default the subject's measured ones."""
    from gait_mjx.data.fourier import design_matrix, n_harmonics

    c = np.asarray(subject.height_coeffs if coeffs is None else coeffs, np.float64)
    a = design_matrix(np.asarray(phase, np.float64), n_harmonics(c.shape[-1]))
    return a @ c.T


def evaluate(
    policy,
    plan: EvalPlan | Sequence,
    trained_ids: Sequence[str] = (),
    out_dir: str | pathlib.Path | None = None,
    figures: bool = True,
    video: int = 1,
    run_dir: str | pathlib.Path | None = None,
    reference_source: str = "",
    log: Callable[[str], None] = print,
    **plan_options,
) -> dict[str, Any]:
    """Evaluate ``policy`` and plain PD on the ``plan`` (an ``EvalPlan``; or the subjects, then the plan is
    ``eval_plan(subjects, trained_ids, **plan_options)``: ``mass_scales``, ``cycles``, ``n_steps``,
    ``deterministic_reset``, ``perturbed_starts``); write the report when ``out_dir``. With
    ``plan.perturbed_starts`` the robustness subjects run again from that many perturbed starts
    (``perturbed_plan``), after the main rollouts and apart from them: ``results["robustness_perturbed"]``; the
    held-out subjects from the same starts at the nominal mass, in rollouts of their own (``heldout_perturbed_plan``):
    ``results["heldout_perturbed"]``; and the torque rate of both over the starts (``results.smoothness_over_starts``):
    ``results["smoothness_perturbed"]``. With ``plan.retimed`` (``gait-mjx eval --speed-scales``) those walkers run
    last, at the nominal mass in rollouts of their own (``speeds_plan``): ``results["retimed"]``
    (``speeds.speeds_results``), in none of the other sections.

    ``video``: number of subjects whose policy rollout is rendered (0 = none). Returns the results dict
    (what metrics.json holds)."""
    t_start = time.time()
    if not isinstance(plan, EvalPlan):
        plan = eval_plan(plan, trained_ids, **plan_options)
    elif plan_options:
        raise TypeError(f"evaluate: {sorted(plan_options)} are EvalPlan fields; give them in the plan")
    subjects, scales, cycles = list(plan.subjects), plan.mass_scales, plan.cycles
    env_cfg = plan_env_config(policy.env_config, plan.reset)
    rollouts = run_plan(policy, plan, log)
    records = records_of(rollouts)
    results = assemble(records, subjects, trained_ids, scales, cycles, run_dir=run_dir, reference_source=reference_source)
    results["protocol"]["deterministic_reset"] = plan.reset == "deterministic"
    results["protocol"]["physics_dt_s"] = float(env_cfg.sim.timestep_s)  # the PD law's rate (the sampling section names it)
    results["control"] = {k: v for k, v in dataclasses.asdict(env_cfg.control).items() if isinstance(v, (int, float, bool, str))}
    results["rig"] = rig_summary(env_cfg)
    pplan, hplan = perturbed_plan(plan), heldout_perturbed_plan(plan)
    ff, ff_adapt = feedforward_of(rollouts), feedforward_adapt_of(rollouts)  # the main rollouts', for the starts' too
    if pplan is not None:
        results["robustness_perturbed"] = run_perturbed_starts(policy, pplan, ff, log, ff_adapt)
    elif plan.perturbed_starts:
        log(f"eval: no perturbed starts of the training subjects "
            f"({'no subject runs at every mass scale' if len(scales) > 1 else 'only the nominal mass scale'})")
    if hplan is not None:
        results["heldout_perturbed"] = run_perturbed_starts(policy, hplan, ff, log, ff_adapt,
                                                            prefix="eval, held-out perturbed starts")
    if pplan is not None or hplan is not None:
        results["smoothness_perturbed"] = smoothness_over_starts(
            [("trained", results.get("robustness_perturbed")), ("heldout", results.get("heldout_perturbed"))])
    splan = speeds_plan(plan)
    if splan is not None:
        results["retimed"], retimed_records = run_other_speeds(policy, splan, trained_ids, log)
        records = {**records, **retimed_records}  # (for the per-subject figures)
    by_id = {s.subject_id: s for s in subjects + list(plan.retimed)}
    if out_dir is not None:
        out_dir = pathlib.Path(out_dir)
        out_dir.mkdir(parents=True, exist_ok=True)
        if figures:
            results["figures"] = _figures(results, records, by_id, out_dir, run_dir, log)
        if video > 0:
            results["video"] = _videos(results, records, subjects[:video], out_dir, log)
        results["elapsed_s"] = time.time() - t_start
        from gait_mjx.evaluation.report import write_report

        md, js = write_report(results, out_dir)
        log(f"eval: wrote {md} and {js}")
    results["elapsed_s"] = time.time() - t_start
    return results


def records_of(rollouts) -> dict[tuple[str, float, str], Record]:
    """{(subject_id, mass_scale, controller): Record} of every slot of ``rollouts`` (its signals, MuJoCo model and
    reference heights)."""
    records: dict[tuple[str, float, str], Record] = {}
    for r in rollouts:
        for i, slot in enumerate(r.slots):
            hc = getattr(r.env.combination_sys(slot["combination"]), "height_coeffs", None)
            records[(slot["subject_id"], slot["mass_scale"], slot["controller"])] = Record(
                r.walker(i), r.dt, model=r.env.mj_models[slot["combination"]],
                height_coeffs=None if hc is None else np.asarray(hc, np.float64),
            )
    return records


def run_other_speeds(policy, plan: EvalPlan, trained_ids: Sequence[str], log: Callable[[str], None] = print,
                     prefix: str = "eval, other speeds") -> tuple[dict[str, Any], dict]:
    """Roll out ``plan`` (a ``speeds_plan``: the retimed walkers at the nominal mass; their feedforward learnt for
    their own stride) and summarise it with ``speeds.speeds_results``; adds the time it took. Returns the group and
    its records (for the figures)."""
    t0 = time.time()
    records = records_of(run_plan(policy, plan, log, prefix=prefix))
    out = speeds_results(records, plan.subjects, trained_ids, plan.cycles)
    out["elapsed_s"] = time.time() - t0
    log(f"{prefix}: done in {out['elapsed_s']:.1f} s")
    return out, records


def run_perturbed_starts(policy, plan: EvalPlan, feedforward: dict | None = None, log: Callable[[str], None] = print,
                         feedforward_adapt: dict | None = None, prefix: str = "eval, perturbed starts") -> dict[str, Any]:
    """Roll out ``plan`` (a ``perturbed_plan``: seeds x the env config's own reset) and summarise it with
    ``results.perturbed_robustness``; ``feedforward`` / ``feedforward_adapt``: the main rollouts' (the same, not
    learnt again). Adds the
    reset the starts came from, the rollouts' length and the time it all took."""
    from gait_mjx.evaluation.metrics import walker_metrics

    t0 = time.time()
    by_id = {s.subject_id: s for s in plan.subjects}
    per_start: dict[tuple[str, float, str], dict[int, dict]] = {}
    rollouts = run_plan(policy, plan, log, prefix=prefix, feedforward=feedforward,
                        feedforward_adapt=feedforward_adapt)
    for r in rollouts:
        for i, slot in enumerate(r.slots):
            subj = by_id[slot["subject_id"]]
            m = walker_metrics(r.walker(i), r.dt, plan.cycles, subject_speed_mps=subj.speed_mps, subject_stride_s=subj.stride_time_s)
            per_start.setdefault((slot["subject_id"], slot["mass_scale"], slot["controller"]), {})[slot["seed"]] = m
    out = perturbed_robustness({k: [v[sd] for sd in plan.seeds] for k, v in per_start.items()}, plan.mass_scales, plan.seeds)
    rs = plan_env_config(policy.env_config, plan.reset).reset
    out["reset"] = {"random_phase": bool(rs.random_phase), "noise_q_rad": float(rs.noise_q_rad), "noise_dq_radps": float(rs.noise_dq_radps)}
    out["duration_s"] = max(r.n_steps * r.dt for r in rollouts)
    out["elapsed_s"] = time.time() - t0
    log(f"{prefix}: done in {out['elapsed_s']:.1f} s")
    return out


def _figures(results, records, by_id, out_dir: pathlib.Path, run_dir, log) -> dict[str, Any]:
    from gait_mjx.evaluation import plots

    fig_dir = out_dir / "figures"
    figs: dict[str, Any] = {"overall": {}, "subjects": {}}
    walkers = {**results["subjects"], **(results.get("retimed") or {}).get("subjects", {})}  # the other speeds' too
    for sid, entry in walkers.items():
        recs = {}
        for ctrl in ("policy", "pd"):
            recs[ctrl] = records[(sid, NOMINAL, ctrl)].signals
        kept = entry["policy"]["cycles"]["kept_ranges_s"] or entry["pd"]["cycles"]["kept_ranges_s"]
        dt = results["protocol"]["dt"]
        title = f"subject {sid}:"
        f = {}
        f["joints"] = str(plots.joint_tracking(recs, dt, fig_dir / f"{sid}_joints.png", title, kept))
        f["cycles"] = str(plots.cycle_overlay(recs, dt, fig_dir / f"{sid}_cycles.png",
                                              {c: entry[c]["cycles"]["kept_ranges_s"] for c in ("policy", "pd")}, title))
        f["errors"] = str(plots.tracking_error(recs, dt, fig_dir / f"{sid}_errors.png", title))
        f["torques"] = str(plots.torques(recs, dt, fig_dir / f"{sid}_torques.png", title, kept))
        f["limit_cycles"] = str(plots.limit_cycles(recs, dt, fig_dir / f"{sid}_limit_cycles.png", kept, title))
        measured = reference_heights(by_id[sid], recs["policy"]["phase"])
        hc = records[(sid, NOMINAL, "policy")].height_coeffs
        if hc is not None and not np.allclose(hc, by_id[sid].height_coeffs):
            ref_h = reference_heights(by_id[sid], recs["policy"]["phase"], hc)
            f["heights"] = str(plots.heights(recs, dt, fig_dir / f"{sid}_heights.png", ref_h, title, measured_heights=measured))
        else:
            f["heights"] = str(plots.heights(recs, dt, fig_dir / f"{sid}_heights.png", measured, title))
        figs["subjects"][sid] = f
    figs["overall"]["rmse_comparison"] = str(plots.rmse_comparison(results["subjects"], fig_dir / "rmse_comparison.png"))
    rob = results.get("robustness") or {}
    if rob.get("subjects"):
        figs["overall"]["robustness"] = str(plots.robustness(rob["subjects"], fig_dir / "robustness.png"))
    if run_dir is not None:
        p = plots.training_curve(pathlib.Path(run_dir) / "metrics.jsonl", fig_dir / "training_return.png")
        if p is None:
            log(f"eval: no training return curve ({pathlib.Path(run_dir) / 'metrics.jsonl'} missing or without return values)")
        figs["overall"]["training_return"] = None if p is None else str(p)
    log(f"eval: figures in {fig_dir}")
    return figs


def _videos(results, records, subjects, out_dir: pathlib.Path, log) -> dict[str, Any]:
    from gait_mjx.evaluation.video import render_video

    out: dict[str, Any] = {"files": []}
    for s in subjects:
        r = records[(s.subject_id, NOMINAL, "policy")]
        m, rec = r.metrics, r.signals
        if "qpos" not in rec or r.model is None:
            out["files"].append({"subject": s.subject_id, "path": None, "backend": None, "message": "video skipped: no qpos/model recorded"})
            continue
        n = len(rec["qpos"])
        if m["fell"]:  # show the fall and a moment after
            n = min(n, int(m["fall_time_s"] / r.dt) + int(0.5 / r.dt))
        res = render_video(r.model, rec["qpos"][:n], r.dt, out_dir / "videos" / f"{s.subject_id}_policy.mp4")
        log(f"eval: {res.message}")
        out["files"].append({"subject": s.subject_id, "path": None if res.path is None else str(res.path), "backend": res.backend, "message": res.message})
        if res.path is None:
            break  # no GL here: the same for every subject
    first = out["files"][0] if out["files"] else {}
    out["path"] = first.get("path")
    out["message"] = first.get("message", "")
    out["backend"] = first.get("backend")
    return out
