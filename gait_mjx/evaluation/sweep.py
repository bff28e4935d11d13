"""``gait-mjx sweep``: evaluation over subjects x link-mass scales x PD gains (x seeds), in one vmap.

Gain sets are products of scale factors on the env's own gains (``kp_scales`` x ``kd_scales``, applied
to every actuated joint). Subjects x mass scales are the env's batching; gain sets and seeds are further
slot axes of the same compiled program (see ``rollouts.run_rollouts``). Seeds only matter with a noisy
reset (``noisy_reset``: the training config's reset noise, phase still 0). Results: one row per slot
with the tracking metrics, as ``sweep.json`` and a Markdown table ``sweep.md``.
"""

from __future__ import annotations

import itertools
import json
import pathlib
import time
from typing import Any, Callable, Sequence

import numpy as np

from gait_mjx.evaluation import metrics as M
from gait_mjx.evaluation.rollouts import (
    RolloutError,
    check_mass_scales,
    eval_env_config,
    rollout_steps,
    run_rollouts,
)

FORMAT = "gait_mjx.sweep/1"


def _check_factors(name: str, values: Sequence[float]) -> tuple[float, ...]:
    out = []
    for v in values:
        f = float(v)
        if not np.isfinite(f) or f < 0:
            raise RolloutError(f"{name}: {v!r} must be a factor >= 0 on the env's gains")
        out.append(f)
    if not out:
        raise RolloutError(f"{name}: give at least one factor")
    return tuple(out)


def sweep(
    env_config,
    subjects: Sequence,
    act_fn: Callable | None,
    controllers: Sequence[str] = ("policy", "pd"),
    mass_scales: Sequence[float] = (1.0,),
    kp_scales: Sequence[float] = (1.0,),
    kd_scales: Sequence[float] = (1.0,),
    seeds: Sequence[int] = (0,),
    cycles: M.CycleConfig = M.CycleConfig(),
    n_steps: int | None = None,
    noisy_reset: bool = False,
    observation_size: int | None = None,
    log: Callable[[str], None] = print,
    act_factory: Callable[[list[str]], Callable] | None = None,
) -> dict[str, Any]:
    """Run the sweep; returns ``{"format", "grid", "rows": [...]}``.

    ``act_factory(slot_subject_ids) -> act_fn`` instead of ``act_fn`` for policies that act per subject
    (``rollouts.policy_act_factory(policy)``: one actor, or each slot its subject's on per-subject runs)."""
    from gait_mjx.envs.walker_env import WalkerEnv

    if n_steps is not None and int(n_steps) < 1:
        raise RolloutError(f"--steps {n_steps}: control steps per rollout must be >= 1 (omit it for enough for the cycles)")

    scales = check_mass_scales(mass_scales)
    kp_scales = _check_factors("kp scale", kp_scales)
    kd_scales = _check_factors("kd scale", kd_scales)
    cfg = eval_env_config(env_config, deterministic_reset=True)
    if noisy_reset:
        import dataclasses

        cfg = dataclasses.replace(cfg, reset=dataclasses.replace(env_config.reset, random_phase=False))
    grid = list(itertools.product(kp_scales, kd_scales))
    rows: list[dict[str, Any]] = []
    by_h: dict[int, list] = {}
    for s in subjects:
        by_h.setdefault(s.harmonics, []).append(s)
    for group in by_h.values():
        env = WalkerEnv(cfg, group, scales)
        if observation_size is not None and env.observation_size != observation_size:
            raise RolloutError(
                f"subjects {[s.subject_id for s in group]}: env observation size {env.observation_size} != the policy's {observation_size}"
            )
        kp0, kd0 = np.asarray(env.sys.kp), np.asarray(env.sys.kd)
        steps = int(n_steps) if n_steps is not None else rollout_steps([s.stride_time_s for s in group], env.dt, cycles)
        t0 = time.time()
        gains = [(kp0 * a, kd0 * b) for a, b in grid]
        runs = [(run_rollouts(env, act_fn, steps, controllers, gains=gains, seeds=seeds, record_qpos=False,
                              act_factory=act_factory), grid)]
        log(f"sweep: {len(runs[0][0].slots)} walkers in one vmap, {steps} steps, {time.time() - t0:.1f} s")
        by_id = {s.subject_id: s for s in group}
        for r, g in runs:
            for i, slot in enumerate(r.slots):
                a, b = g[slot["gains_index"]]
                subj = by_id[slot["subject_id"]]
                m = M.walker_metrics(r.walker(i), r.dt, cycles, subject_speed_mps=subj.speed_mps, subject_stride_s=subj.stride_time_s)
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
                    "effort_nm2": m.get("effort_nm2"),
                    "speed_mps": m.get("speed_mps"),
                    "walked_s": m["record"]["duration_s"],
                    "record_rmse_rad": (m["record"].get("rmse_rad") or {}),
                })
    return {
        "format": FORMAT,
        "grid": {
            "subjects": [s.subject_id for s in subjects], "mass_scales": list(scales), "kp_scales": list(kp_scales),
            "kd_scales": list(kd_scales), "seeds": list(seeds), "controllers": list(controllers),
            "base_gains": {k: getattr(env_config.control, k) for k in ("kp_hip", "kd_hip", "kp_knee", "kd_knee")},
            "env_config": _env_dict(env_config),
            "cycles": {"transient": cycles.transient_cycles, "keep": cycles.keep_cycles},
        },
        "rows": rows,
    }


def _env_dict(env_config) -> dict[str, Any]:
    import dataclasses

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
