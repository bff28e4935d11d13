"""How much of a trained policy's torque rate is its residual's doing? The run's actor, changed after training:
scaled by k (k = 0 is PD + feedforward) or low-passed (a = alpha * a_prev + (1 - alpha) * actor(obs), a_prev the
observation's previous action, which is the one applied), on the run's subjects at mass x1.

    python experiments/residual_rate_share.py RUN_DIR [--scales 1 0.5 0] [--alphas 0.5 0.8] [--starts 3]
        [--out experiments/results/residual_rate_share_cpu.json]

Per variant and subject: the torque-rate RMS at the tables' sampling and at the physics rate, hip / knee per-cycle
RMSE, from the eval's deterministic start and as the mean over ``--starts`` perturbed starts (the training's reset,
seeds 1..N, ``gait-mjx eval --perturbed-starts``'s). Plain PD once, beside the unchanged actor (k = 1). The feedforward
is learnt once and shared by every variant. The variants are not trainings: an actor trained without a filter is
run through one, so a filtered row says what filtering this actor's output does, not what a filter in training would.
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def variant_act(policy, kind: str, value: float):
    """The trained actor scaled (``kind`` "scale") or low-passed with the observation's previous action ("lowpass")."""
    base, n_obs, n_act = policy.act, int(policy.observation_size), int(policy.action_size)
    if kind == "scale":
        return lambda obs: value * base(obs)
    return lambda obs: value * obs[..., n_obs - n_act:] + (1.0 - value) * base(obs)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--scales", type=float, nargs="+", default=[1.0, 0.5, 0.0])
    ap.add_argument("--alphas", type=float, nargs="*", default=[0.5, 0.8])
    ap.add_argument("--starts", type=int, default=3)
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "residual_rate_share_cpu.json"))
    args = ap.parse_args(argv)
    if args.starts < 1 or any(not (0.0 <= a < 1.0) for a in args.alphas):
        raise SystemExit("--starts must be >= 1 and every --alphas value in [0, 1)")
    from experiments._common import write_study
    from gait_mjx.evaluation.metrics import mean_rmse, torque_rate_all, walker_metrics
    from gait_mjx.evaluation.plan import SimplePolicy, eval_plan, feedforward_adapt_of, feedforward_of, run_plan
    from gait_mjx.training.run import load_trained_policy

    policy = load_trained_policy(args.run_dir)
    subjects = list(policy.subjects)
    by_id = {s.subject_id: s for s in subjects}
    variants = [("scale", k) for k in args.scales] + [("lowpass", a) for a in args.alphas]
    ff = adapt = None
    rows, summary = [], {}
    for reset, seeds in (("deterministic", (0,)), ("training", tuple(range(1, args.starts + 1)))):
        for i, (kind, value) in enumerate(variants):
            sp = SimplePolicy(act=variant_act(policy, kind, value), observation_size=policy.observation_size,
                              env_config=policy.env_config, subjects=subjects, name=f"{kind}={value}")
            plan = dataclasses.replace(eval_plan(subjects, trained_ids=list(by_id), mass_scales=(1.0,)), seeds=seeds,
                                       reset=reset, record_qpos=False, controllers=("policy", "pd") if i == 0 else ("policy",))
            t = time.time()
            rollouts = run_plan(sp, plan, lambda m: None, feedforward=ff, feedforward_adapt=adapt)
            ff, adapt = ff or feedforward_of(rollouts), adapt or feedforward_adapt_of(rollouts)
            for r in rollouts:
                for j, slot in enumerate(r.slots):
                    s = by_id[slot["subject_id"]]
                    m = walker_metrics(r.walker(j), r.dt, plan.cycles, subject_speed_mps=s.speed_mps, subject_stride_s=s.stride_time_s)
                    rows.append({"start": reset, "seed": slot["seed"], "variant": "pd" if slot["controller"] == "pd" else f"{kind}={value}",
                                 "subject": slot["subject_id"], "torque_rate": torque_rate_all(m),
                                 "torque_rate_physics": m["torque_rate_by_sampling"]["physics"],
                                 "hip_rad": mean_rmse(m, "hip"), "knee_rad": mean_rmse(m, "knee")})
            print(f"{reset} {kind}={value}: {time.time() - t:.0f} s", flush=True)
    for reset in ("deterministic", "training"):
        out = summary.setdefault(reset, {})
        for v in dict.fromkeys(r["variant"] for r in rows if r["start"] == reset):
            per = out.setdefault(v, {})
            for sid in by_id:
                sel = [r for r in rows if r["start"] == reset and r["variant"] == v and r["subject"] == sid]
                per[sid] = {k: float(np.mean([r[k] for r in sel if r[k] is not None])) if any(r[k] is not None for r in sel) else None
                            for k in ("torque_rate", "torque_rate_physics", "hip_rad", "knee_rad")}
    write_study(args.out, "gait_mjx.residual_rate_share/1", "residual_rate_share.py", argv, args, summary, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
