"""The plain PD baseline (residual_scale = 0) of every subject: time until fall and tracking RMSE while up,
with and without body-weight support. Writes experiments/results/pd_baseline_<device>.json.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/pd_baseline.py --episodes 8

For each condition, ``--episodes`` walkers per subject start from reference-state initialisation at
random phases and run 10 s (no auto-reset: a walker's first fall ends its episode). Reported per subject:
fall time (mean, min, max; 10 s = never fell), fraction that survived 10 s, hip and knee RMSE (rad, both
legs, over the steps while up), and the episode return (Eq. 27 sum until the fall, default scales).
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import re
import sys
import time

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

CONDITIONS = {
    "no_support": [],
    "bws_0.3": ["support.fraction=0.3"],
    "bws_0.3_trunk_harness": [
        "support.fraction=0.3", "support.pitch_stiffness_nm_per_rad=300", "support.pitch_damping_nms_per_rad=30",
    ],
    # the setting the named training configs use (gait_mjx.training.config.rehab_env_config)
    "bws_0.8_trunk_harness": [
        "support.fraction=0.8", "support.pitch_stiffness_nm_per_rad=300", "support.pitch_damping_nms_per_rad=30",
    ],
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--episodes", type=int, default=8, help="episodes per subject and condition")
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--reference", default=None)
    ap.add_argument("--conditions", default=",".join(CONDITIONS), help=f"comma-separated subset of {list(CONDITIONS)}")
    ap.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent / "results"))
    ap.add_argument("overrides", nargs="*", help="extra env config overrides for every condition")
    args = ap.parse_args(argv)

    import jax
    import jax.numpy as jnp
    import numpy as np
    from brax.envs.wrappers.training import DomainRandomizationVmapWrapper, VmapWrapper

    from gait_mjx.config import apply_overrides, to_dict
    from gait_mjx.envs.walker_env import WalkerEnv, default_env_config

    sys.path.insert(0, str(pathlib.Path(__file__).resolve().parent))
    from bench_env import reference_subjects

    subjects, ref_src = reference_subjects(args.reference)
    dev = jax.devices()[0]
    device = getattr(dev, "device_kind", dev.platform) or dev.platform
    n_sub = len(subjects)
    batch = n_sub * args.episodes
    out = {
        "what": "plain PD baseline (residual_scale = 0, zero action): fall time and tracking RMSE while up",
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "device": device,
        "reference": ref_src,
        "episodes_per_subject": args.episodes,
        "seconds": args.seconds,
        "conditions": {},
    }
    for name in args.conditions.split(","):
        ov = ["control.residual_scale_nm=0"] + CONDITIONS[name] + list(args.overrides)
        cfg = apply_overrides(default_env_config(), ov)
        env = WalkerEnv(cfg, subjects)
        rfn = env.randomization_fn(batch)
        venv = DomainRandomizationVmapWrapper(env, rfn) if rfn is not None else VmapWrapper(env)
        n_steps = int(round(args.seconds / env.dt))
        hk = np.array([0, 1, 3, 4])  # hip_r, knee_r, hip_l, knee_l in JOINTS order

        @jax.jit
        def rollout(key):
            s = venv.reset(jax.random.split(key, batch))

            def body(s, _):
                s = venv.step(s, jnp.zeros((batch, env.action_size)))
                q = s.pipeline_state.qpos[:, env.layout.joints_qpos]
                e = (q - s.info["q_ref"])[:, hk]
                return s, (s.done, e, s.reward, s.info["torque"])

            _, (done, err, rew, tau) = jax.lax.scan(body, s, None, length=n_steps)
            return done, err, rew, tau

        t0 = time.perf_counter()
        done, err, rew, tau = (np.asarray(x) for x in rollout(jax.random.PRNGKey(0)))
        wall = time.perf_counter() - t0
        fell = done > 0  # [T, B]
        first = np.where(fell.any(0), fell.argmax(0), n_steps)  # index of the fall step (n_steps = never)
        alive = np.arange(n_steps)[:, None] < first[None, :]  # steps before the fall
        fall_t = (first + 1).clip(max=n_steps) * env.dt
        fall_t[first == n_steps] = args.seconds
        ret = np.array([rew[: min(first[b] + 1, n_steps), b].sum() for b in range(batch)])
        slot_subject = np.array([env.combinations[c][0] for c in env.combination_of_slot(batch)])
        per = {}
        for i, s in enumerate(subjects):
            sel = slot_subject == i
            a = alive[:, sel]
            e = err[:, sel]
            n_up = a.sum()
            def rmse(cols):
                sq = (e[:, :, cols] ** 2).sum(-1) / len(cols)
                return float(np.sqrt((sq * a).sum() / max(n_up, 1)))
            t_up = tau[:, sel][a]
            per[s.subject_id] = {
                "fall_time_s_mean": float(fall_t[sel].mean()),
                "fall_time_s_min": float(fall_t[sel].min()),
                "fall_time_s_max": float(fall_t[sel].max()),
                "survived_10s_fraction": float((first[sel] == n_steps).mean()),
                "hip_rmse_rad_while_up": rmse([0, 2]),
                "knee_rmse_rad_while_up": rmse([1, 3]),
                "return_mean": float(ret[sel].mean()),
                "peak_abs_torque_nm_while_up": [float(x) for x in np.abs(t_up).max(0)] if t_up.size else None,
            }
        summary = {
            "fall_time_s_mean": float(fall_t.mean()),
            "survived_10s_fraction": float((first == n_steps).mean()),
            "return_mean": float(ret.mean()),
        }
        out["conditions"][name] = {"overrides": ov, "per_subject": per, "all": summary, "wall_s": wall, "env_config": to_dict(cfg)}
        print(name, json.dumps(summary), flush=True)
        for sid, v in per.items():
            print(f"  {sid}: fall {v['fall_time_s_mean']:.2f} s [{v['fall_time_s_min']:.2f}..{v['fall_time_s_max']:.2f}], "
                  f"hip RMSE {v['hip_rmse_rad_while_up']:.3f}, knee RMSE {v['knee_rmse_rad_while_up']:.3f} rad, return {v['return_mean']:.1f}", flush=True)

    out_dir = pathlib.Path(args.out)
    out_dir.mkdir(parents=True, exist_ok=True)
    slug = re.sub(r"[^A-Za-z0-9]+", "_", device).strip("_").lower()
    path = out_dir / f"pd_baseline_{slug}.json"
    path.write_text(json.dumps(out, indent=1))
    print(f"wrote {path}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
