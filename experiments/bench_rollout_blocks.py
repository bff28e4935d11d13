"""What the evaluation's fixed blocks of walkers cost (``rollouts.run_rollouts(block_slots=...)``): the same rollout of
a run's policy (its training subjects x the eval's mass scales x policy / plain PD / PD + feedforward, the eval's
deterministic start) in blocks of each size, timed twice (the first call compiles), and whether every slot's
signals are the same to the bit as in blocks of the first size.

    python experiments/bench_rollout_blocks.py RUN_DIR [--blocks 32 8 75] [--steps N]
        [--out experiments/results/bench_rollout_blocks_cpu.json]

A block as large as the batch is the one vmap over every walker that the evaluation ran before the blocks.
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("run_dir")
    ap.add_argument("--blocks", type=int, nargs="+", default=[32, 8, 75])
    ap.add_argument("--steps", type=int, default=None, help="control steps (default: the eval's, rollouts.rollout_steps)")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "bench_rollout_blocks_cpu.json"))
    args = ap.parse_args(argv)
    import jax

    from experiments._common import device_kind, write_study
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation import rollouts as RO
    from gait_mjx.evaluation.metrics import CycleConfig
    from gait_mjx.evaluation.plan import default_mass_scales, plan_env_config
    from gait_mjx.training.run import load_trained_policy

    policy = load_trained_policy(args.run_dir)
    subjects = list(policy.subjects)
    env = WalkerEnv(plan_env_config(policy.env_config, "deterministic"), subjects, default_mass_scales())
    steps = args.steps or RO.rollout_steps([s.stride_time_s for s in subjects], env.dt, CycleConfig())
    ctrls = ("policy", "pd", "pd_ff") if env.uses_feedforward else ("policy", "pd")
    factory = RO.policy_act_factory(policy)
    walkers = env.n_combinations * len(ctrls)
    rows, first = [], None
    for b in args.blocks:
        times = []
        for _ in range(2):
            t0 = time.perf_counter()
            r = RO.run_rollouts(env, None, steps, controllers=ctrls, act_factory=factory, block_slots=b, record_qpos=False)
            times.append(time.perf_counter() - t0)
        same = None if first is None else all(np.array_equal(first.signals[k], r.signals[k]) for k in first.signals)
        first = first or r
        rows.append({"block_slots": b, "blocks": -(-walkers // b), "first_call_s": times[0], "second_call_s": times[1],
                     "compile_s_estimate": times[0] - times[1], "signals_equal_to_first_block_size": same})
        print(rows[-1], flush=True)
    summary = {"device": device_kind(), "walkers": walkers, "steps": steps, "jax": jax.__version__,
               "second_call_s": {str(r["block_slots"]): round(r["second_call_s"], 2) for r in rows}}
    write_study(args.out, "gait_mjx.bench_rollout_blocks/1", "bench_rollout_blocks.py", argv, args, summary, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
