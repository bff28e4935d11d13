"""Trained policy (PD + learned residual) against plain PD (residual_scale_nm = 0), same env settings.

    .venv/bin/python experiments/compare_pd.py --run-dir runs/default [--walkers 8] [--seconds 10] [--out FILE]

Deterministic: both controllers start from the same reset states (same keys, same subjects and mass
scales as the run); the policy acts without noise. Per controller it reports the tracking RMSE while the
walker is up (rad): ``rmse_hip_rad`` / ``rmse_knee_rad`` = mean over walkers of each walker's RMSE over
both legs, ``rmse_hipknee_rad`` = pooled over all up-steps of all walkers and the 4 hip/knee joints; the
same pooled RMSE over the steps where *both* controllers' walkers are still up
(``rmse_hipknee_rad_common_window``: same instants, same states at the start); the time until a fall (s),
the fraction of walkers up at the end, the mean return and the RMS torque. JSON goes to --out (default
experiments/results/compare_pd_<run>.json).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import pathlib
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gait_mjx.agents.ddpg.train import BatchedEnv  # noqa: E402
from gait_mjx.training.run import load_trained_policy, make_env  # noqa: E402


def rollout_metrics(env, randomization_fn, act, num_walkers: int, steps: int, seed: int = 0) -> dict:
    """Roll ``num_walkers`` for ``steps`` control steps without resets; metrics while each walker is up."""
    from gait_mjx.envs.walker_env import walker_signals

    benv = BatchedEnv(env, num_walkers, episode_length=steps + 1, randomization_fn=randomization_fn)
    idx = jnp.asarray(env.layout.tracked_ref)  # hip_r, knee_r, hip_l, knee_l in JOINTS order

    @jax.jit
    def run(sys_v, key):
        s0 = benv.reset(sys_v, key)

        def f(carry, _):
            s, alive = carry
            a = act(s.obs)
            n = benv.step(sys_v, s, a)
            sig = jax.vmap(lambda x: walker_signals(env, x))(n)
            err = sig["q"][:, idx] - sig["q_ref"][:, idx]
            up = alive * (1.0 - n.done)
            return (n, up), (err, up, n.reward * alive, sig["torque_nm"])

        (_, alive), (err, up, rew, tau) = jax.lax.scan(f, (s0, jnp.ones((num_walkers,))), None, length=steps)
        return err, up, rew, tau, alive

    err, up, rew, tau, alive = jax.device_get(run(benv.sys_v, jax.random.PRNGKey(seed)))
    err, up = np.asarray(err), np.asarray(up)  # [T, N, 4], [T, N]
    w = up[..., None]
    n_up = np.maximum(w.sum(axis=0), 1.0)  # [N, 1]
    rmse_walker = np.sqrt((np.square(err) * w).sum(axis=0) / n_up)  # [N, 4]
    dt = float(env.dt)
    out = {
        "rmse_hip_rad": float(np.mean(rmse_walker[:, [0, 2]])),
        "rmse_knee_rad": float(np.mean(rmse_walker[:, [1, 3]])),
        "rmse_hipknee_rad": float(np.sqrt(np.sum(np.square(err) * w) / max(np.sum(w) * err.shape[-1], 1.0))),
        "rmse_hip_rad_sd": float(np.std(rmse_walker[:, [0, 2]].mean(axis=1))),
        "rmse_knee_rad_sd": float(np.std(rmse_walker[:, [1, 3]].mean(axis=1))),
        "time_up_s": float(np.mean(up.sum(axis=0)) * dt),
        "fraction_up_at_end": float(np.mean(np.asarray(alive))),
        "mean_return": float(np.mean(np.asarray(rew).sum(axis=0))),
        "torque_rms_nm": float(np.sqrt(np.sum(np.square(tau) * w) / max(np.sum(w) * tau.shape[-1], 1.0))),
    }
    return out, err, up


def compare(run_dir, walkers: int = 8, seconds: float | None = None, seed: int = 1234) -> dict:
    pol = load_trained_policy(run_dir)
    cfg = pol.config
    if pol.per_subject:
        raise SystemExit("compare_pd.py handles shared-policy runs; evaluate per-subject runs subject by subject")
    steps = int(round((seconds or cfg.env.episode_length_s) / cfg.env.sim.control_dt_s))
    env_rl = make_env(cfg, pol.subjects)
    pd_cfg = dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, control=dataclasses.replace(cfg.env.control, residual_scale_nm=0.0)))
    env_pd = make_env(pd_cfg, pol.subjects)
    n = max(walkers, env_rl.n_combinations)
    zero = lambda obs: jnp.zeros(obs.shape[:-1] + (pol.action_size,), jnp.float32)  # noqa: E731
    t0 = time.time()
    rl, err_rl, up_rl = rollout_metrics(env_rl, env_rl.randomization_fn(n), pol.act, n, steps, seed)
    pd, err_pd, up_pd = rollout_metrics(env_pd, env_pd.randomization_fn(n), zero, n, steps, seed)
    # common window: steps where both controllers' walkers are up
    both = (up_rl * up_pd)[..., None]
    common = {}
    for name, err in (("policy", err_rl), ("pd", err_pd)):
        common[name] = float(np.sqrt(np.sum(np.square(err) * both) / max(np.sum(both) * err.shape[-1], 1.0)))
    res = {
        "run_dir": str(run_dir), "epoch": pol.epoch, "env_steps": pol.env_steps, "config": cfg.name,
        "subjects": [s.subject_id for s in pol.subjects], "walkers": n, "seconds": steps * cfg.env.sim.control_dt_s,
        "seed": seed, "device": str(jax.devices()[0]), "policy": rl, "pd": pd,
        "rmse_hipknee_rad_common_window": common,
        "rmse_reduction_pct": 100.0 * (1.0 - rl["rmse_hipknee_rad"] / max(pd["rmse_hipknee_rad"], 1e-12)),
        "rmse_reduction_pct_common_window": 100.0 * (1.0 - common["policy"] / max(common["pd"], 1e-12)),
        "eval_wall_s": time.time() - t0,
    }
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--run-dir", required=True)
    ap.add_argument("--walkers", type=int, default=8)
    ap.add_argument("--seconds", type=float, default=None)
    ap.add_argument("--seed", type=int, default=1234)
    ap.add_argument("--out", default=None)
    a = ap.parse_args(argv)
    res = compare(a.run_dir, a.walkers, a.seconds, a.seed)
    out = pathlib.Path(a.out) if a.out else ROOT / "experiments" / "results" / f"compare_pd_{pathlib.Path(a.run_dir).name}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(res, indent=2))
    for k in ("policy", "pd"):
        r = res[k]
        print(f"{k:7s} RMSE hip {r['rmse_hip_rad']:.4f} knee {r['rmse_knee_rad']:.4f} hip+knee {r['rmse_hipknee_rad']:.4f} rad | "
              f"up {r['time_up_s']:.2f} s, {100 * r['fraction_up_at_end']:.0f}% at end | return {r['mean_return']:.1f} | torque rms {r['torque_rms_nm']:.1f} N*m")
    c = res["rmse_hipknee_rad_common_window"]
    print(f"hip+knee RMSE reduction {res['rmse_reduction_pct']:.1f}% (all up-steps); common window (both up): policy "
          f"{c['policy']:.4f} vs PD {c['pd']:.4f} rad, reduction {res['rmse_reduction_pct_common_window']:.1f}% -> {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
