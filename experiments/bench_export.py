"""Real-time cost of the exported controller: one call of the ONNX graph under onnxruntime on this CPU (one
thread, batch 1), against the 2 ms physics step it runs in and the 10 ms control period. Writes
experiments/results/bench_export_cpu.json.

    .venv/bin/python experiments/bench_export.py --model teacher=runs/export/default.onnx \
        --model student_64x64=runs/export/distill_64x64.onnx --model student_32x32=runs/export/distill_32x32.onnx

Each ``--model NAME=FILE.onnx`` is a graph written by ``gait-mjx export`` (its sidecar FILE.json gives the actor's
size and the export's equivalence checks, copied into the result). The calls follow the graph's protocol: one
call per physics step, ``policy_tick`` = 1 on every ``substeps``-th (the actor runs; the graph computes it on
the other calls too and selects the held action, so both kinds cost about the same). Timed per call with
``time.perf_counter_ns`` around ``InferenceSession.run`` (Python binding included: an embedded C/C++ caller
has less overhead); ``--calls`` calls after ``--warmup``; median and 99th percentile in microseconds, per call
and per control step (the sum of its ``substeps`` calls). The machine is shared, so the 99th percentile
carries other processes' noise (the load average at the end is recorded; run it under ``nice -n -20`` to
see the graph's own tail rather than the scheduler's).
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import pathlib
import platform
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def cpu_name() -> str:
    try:
        for line in pathlib.Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def feeds_for(sess, side: dict) -> dict[str, np.ndarray]:
    """Batch-1 inputs: the reference pose at phase 0.1 (values do not change the cost: no data-dependent branches)."""
    feeds = {}
    for i in sess.get_inputs():
        shape = [1 if not isinstance(d, int) else d for d in i.shape]
        feeds[i.name] = np.zeros(shape, np.float32)
    feeds["pelvis_height_m"][:] = 0.9
    feeds["gait_phase"][:] = 0.1
    subjects = side.get("subjects") or {}
    if "ref_joint_coeffs" in feeds and subjects:
        first = next(iter(subjects.values()))
        for k in ("ref_joint_coeffs", "ref_ff_coeffs", "ref_stride_time_s", "ref_speed_mps", "leg_length_m"):
            feeds[k] = np.asarray(first[k], np.float32)[None]
    return feeds


def stats_us(ns: np.ndarray) -> dict[str, float]:
    us = np.asarray(ns, np.float64) / 1e3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)), "mean_us": float(np.mean(us)),
            "max_us": float(np.max(us)), "n": int(us.size)}


def bench_one(path: pathlib.Path, calls: int, warmup: int) -> dict:
    from gait_mjx.export.onnx_export import session

    side_path = path.with_suffix(".json")
    side = json.loads(side_path.read_text()) if side_path.is_file() else {}
    law = side.get("law") or {}
    substeps = int(law.get("substeps", 5))
    sess = session(path.read_bytes(), threads=1)
    feeds = feeds_for(sess, side)
    outs = ["torque_nm", "action"]
    for i in range(warmup):
        feeds["policy_tick"][:] = float(i % substeps == 0)
        sess.run(outs, feeds)
    n = (calls // substeps) * substeps
    t = np.empty(n, np.int64)
    for i in range(n):
        feeds["policy_tick"][:] = float(i % substeps == 0)
        t0 = time.perf_counter_ns()
        _, a = sess.run(outs, feeds)
        t[i] = time.perf_counter_ns() - t0
        feeds["held_action"] = a
    tick = (np.arange(n) % substeps) == 0
    per_step = t.reshape(-1, substeps).sum(axis=1)
    checks = side.get("checks") or {}
    rec = checks.get("recorded_states") or {}
    closed = checks.get("closed_loop") or {}
    return {
        "file": str(path), "bytes": path.stat().st_size, "run_dir": side.get("run_dir"), "subject": side.get("subject"),
        "reference": side.get("reference"), "actor_hidden": side.get("actor_hidden"), "actor_parameters": side.get("actor_parameters"),
        "onnx_nodes": (side.get("onnx") or {}).get("nodes"), "substeps": substeps,
        "per_call": stats_us(t), "per_call_policy_tick": stats_us(t[tick]), "per_call_hold": stats_us(t[~tick]),
        "per_control_step": stats_us(per_step),
        "equivalence": {k: rec.get(k) for k in ("rows", "onnx_vs_jax_max_abs_torque_nm", "onnx_vs_jax_max_abs_action",
                                                 "onnx_vs_policy_max_abs_action", "jax_law_vs_env_max_abs_observation", "passed")},
        "closed_loop": {sid: {"mjx_hip_knee_rmse_rad": [r["mjx"]["hip_rmse_rad"], r["mjx"]["knee_rmse_rad"]],
                              "onnx_c_hip_knee_rmse_rad": [r["onnx_c"]["hip_rmse_rad"], r["onnx_c"]["knee_rmse_rad"]],
                              "jax_c_hip_knee_rmse_rad": [r["jax_c"]["hip_rmse_rad"], r["jax_c"]["knee_rmse_rad"]],
                              "onnx_c_vs_jax_c_max_abs_q_rad": r.get("onnx_c_vs_jax_c_max_abs_q_rad"),
                              "passed": r["passed"]} for sid, r in (closed.get("subjects") or {}).items()},
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", action="append", default=[], metavar="NAME=FILE.onnx", help="a graph of gait-mjx export (repeatable)")
    ap.add_argument("--calls", type=int, default=20000, help="timed calls per model (default 20000 = 40 s of physics steps)")
    ap.add_argument("--warmup", type=int, default=1000)
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "bench_export_cpu.json"))
    args = ap.parse_args(argv)
    if not args.model:
        ap.error("give at least one --model NAME=FILE.onnx (written by gait-mjx export)")
    import onnxruntime as ort

    from gait_mjx.io_atomic import write_text

    models = {}
    for item in args.model:
        name, _, file = item.partition("=")
        path = pathlib.Path(file)
        if not name or not path.is_file():
            ap.error(f"--model {item}: expected NAME=FILE.onnx with an existing file")
        models[name] = bench_one(path, args.calls, args.warmup)
        m = models[name]
        print(f"{name:16s} {m['actor_parameters'] or '?':>7} actor params: per call median {m['per_call']['median_us']:.1f} us, "
              f"p99 {m['per_call']['p99_us']:.1f} us; per control step median {m['per_control_step']['median_us']:.1f} us, "
              f"p99 {m['per_control_step']['p99_us']:.1f} us")
    doc = {
        "what": "one call of the exported controller (onnxruntime, CPUExecutionProvider, 1 intra-op and 1 inter-op thread, batch 1)",
        "created_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "cpu": cpu_name(), "cpus": os.cpu_count(), "platform": platform.platform(), "onnxruntime": ort.__version__,
        "load_average_1_5_15_min_at_end": list(os.getloadavg()), "nice": os.nice(0),
        "budget_us": {"physics_step": 2000.0, "control_period": 10000.0},
        "models": models,
        "fraction_of_budget_p99": {n: {"per_call_of_physics_step": m["per_call"]["p99_us"] / 2000.0,
                                       "per_control_step_of_control_period": m["per_control_step"]["p99_us"] / 10000.0}
                                   for n, m in models.items()},
    }
    write_text(args.out, json.dumps(doc, indent=1))
    print(f"-> {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
