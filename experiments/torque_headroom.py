"""Where the hip motor runs out of torque, and what its limit costs under a link-mass error.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/torque_headroom.py                  # limits 80 100 120 200
    JAX_PLATFORMS=cpu .venv/bin/python experiments/torque_headroom.py --limits 80 --subjects 2014004 --out FILE

For each hip torque limit (``control.hip_torque_limit_nm``; the knee's is left at the named configs') the
feedforward is learnt as ``gait-mjx train`` learns it (the ILC on the nominal walker, under that limit), and
PD + feedforward with a zero residual (the evaluation's pd_ff: the feedforward adapting online as the env's
does) walks on the MuJoCo C twin from the deterministic reset, at every link-mass scale, for ``--seconds``.
After ``--transient-s``:

* ``hip_rmse_rad`` / ``knee_rmse_rad``: RMSE over every control step (not per cycle as ``gait-mjx eval``; the C
  twin, float64, not MJX: the change under mass agrees with the eval's in sign and size, not to the digit);
* ``hip_saturated_fraction``: the share of physics steps with a hip motor (either leg) at its limit;
* ``hip_torque_peak_nm`` / ``hip_torque_p99_nm``: the largest and the 99th percentile of |hip torque| (both legs;
  with a limit no gait reaches, what the gait asks of the hip motor);
* ``profile``: the right hip per twentieth of the gait cycle (phase 0 = right heel strike): the motor's torque
  (mean), the share of steps at the limit, the tracking error (RMS), and the terms of the hip's equation of
  motion, ``M qacc = tau + passive + contact + applied - bias``: ``inertial`` (M qacc), ``contact`` (the
  ground's, ``qfrc_constraint``), ``bias`` (gravity and velocity terms), ``passive`` (joint damping),
  ``applied`` (the rig's, 0 at the hip), and the share of steps with the right foot on the belt. Where
  ``inertial + bias - contact - passive`` is more than the limit, the hip lags its reference. A
  bin with no samples is no number: NaN (null in the JSON) for the torque, the shares and the terms where the
  record has no physics step in it, for the error where it has no control step (a record shorter than a cycle).

``summary``: per limit, the worst change of hip / knee RMSE at a scale other than 1 against the subject's
scale 1, the largest saturated share and the largest peak hip torque at scale 1.
Writes experiments/results/torque_headroom_cpu.json.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

BINS = 20
# what walk() records per physics step, in this order (the hips' torques: both legs, right first)
COLUMNS = ("phase", "tau_hip_r", "tau_hip_l", "inertial", "contact", "bias", "passive", "applied", "right_foot_on_belt")
COL = {name: i for i, name in enumerate(COLUMNS)}


def walk(env, combination: int, seconds: float, transient_s: float) -> dict:
    """PD + the env's feedforward (zero residual) on the C twin of ``combination`` from the deterministic reset."""
    import jax
    import mujoco
    import numpy as np

    from gait_mjx.envs.mujoco_c import CWalker
    from gait_mjx.envs.walker_env import CONTACT_GAP_M
    from gait_mjx.envs.walker_model import TRACKED

    w = CWalker(env, combination)
    w.set_state(jax.jit(env.reset_with_sys)(env.combination_sys(combination), jax.random.PRNGKey(0)))
    m, d, L = w.model, w.data, env.layout
    hips = np.array([list(L.actuated).index(name) for name in ("hip_r", "hip_l")])
    hip_r = int(L.act_qpos[hips[0]])  # the right hip's dof
    limit = np.asarray(env.combination_sys(combination).torque_limit_nm, np.float64)[hips]
    radius = env.config.model.contact_radius_m
    first_step = int(round(transient_s / env.dt))
    steps = int(round(seconds / env.dt))
    rec, err, err_phase = [], [], []
    mqacc = np.zeros(m.nv)
    t = 0

    def on_physics_step():
        if t < first_step:
            return
        mujoco.mj_forward(m, d)  # the equation of motion's terms at this state, consistent with qacc
        mujoco.mj_mulM(m, d, mqacc, d.qacc)
        h = d.site_xpos[L.contact_sites, 2] - radius
        rec.append((w.phase, *d.actuator_force[hips], mqacc[hip_r], d.qfrc_constraint[hip_r], d.qfrc_bias[hip_r],
                    d.qfrc_passive[hip_r], d.qfrc_applied[hip_r], min(h[0], h[1]) < CONTACT_GAP_M))

    zero = np.zeros(env.action_size)
    for t in range(steps):
        w.control_step(zero, on_physics_step)
        if t >= first_step:
            err.append(d.qpos[L.tracked_qpos] - w.reference_q()[L.tracked_ref])
            err_phase.append(w.phase)
    r = np.array(rec, np.float64)
    e, ep = np.asarray(err), np.asarray(err_phase)
    hip_cols = [i for i, n in enumerate(TRACKED) if n.startswith("hip")]
    knee_cols = [i for i, n in enumerate(TRACKED) if n.startswith("knee")]
    profile = []
    col = lambda name, sel: r[sel, COL[name]]  # noqa: E731

    def mean(x):  # a phase bin the record has no sample of: NaN (null in the JSON), not a number
        return float(x.mean()) if x.size else float("nan")

    hips_tau = r[:, [COL["tau_hip_r"], COL["tau_hip_l"]]]
    at_limit = np.abs(hips_tau) >= limit - 1e-6  # [steps, (right, left)]
    for b in range(BINS):
        s = (r[:, COL["phase"]] >= b / BINS) & (r[:, COL["phase"]] < (b + 1) / BINS)
        se = (ep >= b / BINS) & (ep < (b + 1) / BINS)
        profile.append({"phase": b / BINS, "torque_nm": mean(col("tau_hip_r", s)),
                        "saturated_fraction": mean(at_limit[s, 0]),
                        "error_rms_rad": float(np.sqrt(mean(e[se, hip_cols[0]] ** 2))),
                        "inertial_nm": mean(col("inertial", s)), "contact_nm": mean(col("contact", s)),
                        "bias_nm": mean(col("bias", s)), "passive_nm": mean(col("passive", s)),
                        "applied_nm": mean(col("applied", s)),
                        "foot_on_belt_fraction": mean(col("right_foot_on_belt", s))})
    return {"hip_rmse_rad": float(np.sqrt(np.mean(e[:, hip_cols] ** 2))),
            "hip_torque_peak_nm": float(np.max(np.abs(hips_tau))),
            "hip_torque_p99_nm": float(np.percentile(np.abs(hips_tau), 99.0)),
            "knee_rmse_rad": float(np.sqrt(np.mean(e[:, knee_cols] ** 2))),
            "hip_saturated_fraction": float(at_limit.any(axis=1).mean()), "profile": profile}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--limits", type=float, nargs="+", default=[80.0, 100.0, 120.0, 200.0],
                    help="hip torque limits (N*m); 200: more than any gait here asks (the unlimited demand)")
    ap.add_argument("--subjects", nargs="+", default=None, help="subject ids (default: the named configs' training subjects)")
    ap.add_argument("--mass-scales", type=float, nargs="+", default=[0.95, 1.0, 1.05])
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--transient-s", type=float, default=2.2, help="dropped at the start (about the eval's 2 cycles)")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results" / "torque_headroom_cpu.json"))
    args = ap.parse_args(argv)
    if 1.0 not in args.mass_scales:
        ap.error("--mass-scales: 1 must be among them (the changes are against it)")

    from experiments._common import config_and_subjects, write_study
    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.rollouts import eval_env_config

    _, train_cfg, refs = config_and_subjects(None, [])
    if args.subjects:
        refs = load_references(default_reference_path(), args.subjects)
    rows = []
    for limit in args.limits:
        cfg = apply_overrides(eval_env_config(train_cfg.env), [f"control.hip_torque_limit_nm={limit}"])
        env = WalkerEnv(cfg, refs, tuple(args.mass_scales))  # learns each subject's feedforward under this limit
        for c, (i, scale) in enumerate(env.combinations):
            row = {"hip_torque_limit_nm": limit, "subject": refs[i].subject_id, "mass_scale": scale,
                   "feedforward_adapting": bool(env.feedforward_adapting[refs[i].subject_id]),
                   **walk(env, c, args.seconds, args.transient_s)}
            rows.append(row)
            print(f"limit {limit:g}  {row['subject']} x{scale:.2f}: hip {row['hip_rmse_rad']:.4f} knee {row['knee_rmse_rad']:.4f}"
                  f"  hip at limit {100 * row['hip_saturated_fraction']:.1f} % of steps", flush=True)
    for r in rows:
        base = next(b for b in rows if b["subject"] == r["subject"] and b["mass_scale"] == 1.0
                    and b["hip_torque_limit_nm"] == r["hip_torque_limit_nm"])
        r["hip_change"] = r["hip_rmse_rad"] / base["hip_rmse_rad"] - 1.0
        r["knee_change"] = r["knee_rmse_rad"] / base["knee_rmse_rad"] - 1.0
    summary = {}
    for limit in args.limits:
        sel = [r for r in rows if r["hip_torque_limit_nm"] == limit]
        off = [r for r in sel if r["mass_scale"] != 1.0]
        worst_hip = max(off, key=lambda r: r["hip_change"])
        worst_knee = max(off, key=lambda r: r["knee_change"])
        nominal = [r for r in sel if r["mass_scale"] == 1.0]
        summary[f"{limit:g}"] = {
            "hip_rmse_rad_mean_nominal": sum(r["hip_rmse_rad"] for r in nominal) / len(nominal),
            "knee_rmse_rad_mean_nominal": sum(r["knee_rmse_rad"] for r in nominal) / len(nominal),
            "worst_hip_change": worst_hip["hip_change"], "worst_hip_change_at": [worst_hip["subject"], worst_hip["mass_scale"]],
            "worst_knee_change": worst_knee["knee_change"], "worst_knee_change_at": [worst_knee["subject"], worst_knee["mass_scale"]],
            "hip_saturated_fraction_max_nominal": max(r["hip_saturated_fraction"] for r in nominal),
            "hip_torque_peak_nm_max_nominal": max(r["hip_torque_peak_nm"] for r in nominal),
            "hip_torque_p99_nm_max_nominal": max(r["hip_torque_p99_nm"] for r in nominal),
        }
    write_study(args.out, "gait_mjx.torque_headroom/1", "torque_headroom.py", argv, args, summary, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
