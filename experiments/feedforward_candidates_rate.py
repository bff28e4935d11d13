"""Every ILC iteration's feedforward of each subject on its walker: tracking against torque rate, beside plain PD.

    .venv/bin/python experiments/feedforward_candidates_rate.py [--config cpu] [--out FILE] [KEY=VALUE ...]

The env of ``gait-mjx train`` (its config's subjects x ``run.mass_scales``) learns each subject's feedforward
on the nominal walker as always; then every candidate (iteration 0 ... the last, each adapting online as the
check runs it) and plain PD held run ``control.feedforward_check_s`` on the MJX walker of every mass scale from
the deterministic phase-0 reset, with a zero residual, scored after ``feedforward_transient_s``: hip / knee
RMSE (rad) and the torque-rate RMS (N*m/s, all actuated joints) of the applied torque sampled at the control
rate (the evaluation's tables' sampling) and at the physics rate. Shows whether a candidate other than the
check's pick is smoother than plain PD at a small cost in tracking. Writes JSON (default
``experiments/results/feedforward_candidates_rate_<device>.json``).
"""

from __future__ import annotations

import argparse
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import config_and_subjects, device_kind, write_results  # noqa: E402


def rollout(env, combos, starts, coeffs, adapt, seconds: float, transient_s: float):
    """[N, 2] RMSE, [N] control-rate and [N] physics-rate torque-rate RMS, [N] fell, one batched MJX rollout."""
    import jax
    import jax.numpy as jnp
    import numpy as np

    from gait_mjx.envs.feedforward import stack_states

    sys_v, axes = env.slot_sys(combos)
    sys_v = sys_v.replace(ff_coeffs=jnp.asarray(coeffs, jnp.float32),
                          ff_adapt_per_cycle=sys_v.ff_adapt_per_cycle * jnp.asarray(adapt, jnp.float32))
    n, steps, skip = len(combos), int(round(seconds / env.dt)), int(round(transient_s / env.dt))
    hk, hr = env.layout.tracked_qpos, env.layout.tracked_ref
    zero = jnp.zeros((n, env.action_size), jnp.float32)

    @jax.jit
    def run(sys_v, state):
        if env.uses_feedforward_adaptation:
            state = state.replace(info={**state.info, "ff_adapt": sys_v.ff_coeffs.astype(jnp.float32)})

        def body(carry, t):
            st, fell, sq, rate_c, rate_p = carry
            ns = jax.vmap(env.step_with_sys, in_axes=(axes, 0, 0))(sys_v, st, zero)
            e = ns.pipeline_state.qpos[:, hk] - ns.info["q_ref"][:, hr]
            fell = fell | (ns.done > 0.5) | ~jnp.all(jnp.isfinite(e), axis=-1)
            on = (t >= skip) & ~fell
            sq = sq + jnp.where(on[:, None], jnp.square(e), 0.0)
            d = (ns.info["torque"] - st.info["torque"]) / env.dt
            rate_c = rate_c + jnp.where((t > skip) & ~fell, jnp.mean(jnp.square(d), axis=-1), 0.0)
            rate_p = rate_p + jnp.where(on, jnp.mean(ns.info["torque_rate_sq_physics"], axis=-1), 0.0)
            return (ns, fell, sq, rate_c, rate_p), None

        z = jnp.zeros((n,), jnp.float32)
        init = (state, jnp.zeros((n,), bool), jnp.zeros((n, len(hk)), jnp.float32), z, z)
        (_, fell, sq, rate_c, rate_p), _ = jax.lax.scan(body, init, jnp.arange(steps))
        return fell, sq, rate_c, rate_p

    fell, sq, rate_c, rate_p = jax.device_get(run(sys_v, stack_states(starts)))
    rm = np.sqrt(np.asarray(sq, np.float64) / max(steps - skip, 1))
    err = np.stack([rm[:, [0, 2]].mean(axis=1), rm[:, [1, 3]].mean(axis=1)], axis=1)
    return (err, np.sqrt(np.asarray(rate_c, np.float64) / max(steps - skip - 1, 1)),
            np.sqrt(np.asarray(rate_p, np.float64) / max(steps - skip, 1)), np.asarray(fell))


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="cpu")
    ap.add_argument("--out", default=None)
    ap.add_argument("set", nargs="*", help="config overrides KEY=VALUE")
    args = ap.parse_args(argv)

    import numpy as np

    from gait_mjx.training.run import make_env

    name, cfg, subjects = config_and_subjects(args.config, args.set)
    env = make_env(cfg, subjects)
    if not env.uses_feedforward:
        raise SystemExit(f"config {name!r}: control.feedforward_iterations = 0, there are no candidates to compare")
    combos, starts, coeffs, adapt, tags = [], [], [], [], []
    for c, ((si, scale), start) in enumerate(zip(env.combinations, env.feedforward_start_states(range(env.n_combinations)))):
        sid = env.subjects[si].subject_id
        res = env.feedforward_results[sid]
        for k, cand in enumerate(res.candidates):
            combos.append(c), starts.append(start), coeffs.append(cand), adapt.append(1.0)
            tags.append((sid, float(scale), k, k == res.best_iteration and res.adapt))
        combos.append(c), starts.append(start), coeffs.append(res.candidates[0]), adapt.append(0.0)
        tags.append((sid, float(scale), "pd_held", not res.adapt))
    ctl = cfg.env.control
    t0 = time.monotonic()
    err, rate_c, rate_p, fell = rollout(env, combos, starts, np.stack(coeffs), adapt, ctl.feedforward_check_s,
                                        ctl.feedforward_transient_s)
    rows = [{"subject": s, "mass_scale": m, "candidate": k, "kept": bool(kept), "fell": bool(f),
             "hip_rmse_rad": float(e[0]), "knee_rmse_rad": float(e[1]),
             "torque_rate_rms_control": float(rc), "torque_rate_rms_physics": float(rp)}
            for (s, m, k, kept), e, rc, rp, f in zip(tags, err, rate_c, rate_p, fell)]
    for sid in dict.fromkeys(t[0] for t in tags):
        pd = next(r for r in rows if r["subject"] == sid and r["mass_scale"] == 1.0 and r["candidate"] == "pd_held")
        print(f"{sid}: plain PD {pd['hip_rmse_rad']:.4f} / {pd['knee_rmse_rad']:.4f} rad, rate {pd['torque_rate_rms_control']:.0f}"
              f" / {pd['torque_rate_rms_physics']:.0f}")
        for r in rows:
            if r["subject"] == sid and r["mass_scale"] == 1.0 and r["candidate"] != "pd_held":
                print(f"  {r['candidate']:>2}{'*' if r['kept'] else ' '} {r['hip_rmse_rad']:.4f} / {r['knee_rmse_rad']:.4f}"
                      f"  rate {r['torque_rate_rms_control']:.0f} / {r['torque_rate_rms_physics']:.0f}")
    doc = {"config": name, "overrides": list(args.set), "check_s": ctl.feedforward_check_s,
           "transient_s": ctl.feedforward_transient_s, "rollout_s": time.monotonic() - t0, "rows": rows}
    write_results(doc, args.out, "feedforward_candidates_rate", device_kind())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
