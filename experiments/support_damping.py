"""What the body-weight support's vertical damper does to the supported walker: hops, pelvis motion, its force.

    .venv/bin/python experiments/support_damping.py                       # 0 5 10 15 20 N*s/m/kg
    .venv/bin/python experiments/support_damping.py --dampings 0 5 --seconds 8 --out FILE

At 80 % body-weight support a constant unloading force leaves 0.2 g to hold the walker on the belt, and a
push-off lifts it off (``gait_mjx.envs.rig``). For every subject of the shipped reference and each damping
``support.vertical_damping_ns_per_m_per_kg`` (the named configs' rig otherwise, plain PD, no residual, no
feedforward: the physics of the rig alone), a MuJoCo C rollout from the deterministic reset (phase 0, no
noise), the first ``--transient-s`` dropped:

* ``hip_ptp_cm``: the pelvis's vertical excursion (peak to peak), beside the subject's measured one
  (``measured_hip_ptp_cm``, from the reference file's hip heights) - the damper should not hold the pelvis
  where the person's moved;
* ``flight_fraction``: the share of physics steps with neither foot on the belt (a walker never flies);
* ``strike_interval_s`` and ``strides_fraction``: right-foot strike-to-strike times, and the share within
  +-15 % of the subject's stride (the eval's test for a stride);
* ``damper_force_rms_pct_bw`` / ``damper_force_peak_pct_bw``: the damper's force in % of body weight (what a
  device's support would have to render on top of its constant unloading).

Writes experiments/results/support_damping_cpu.json.
"""

from __future__ import annotations

import argparse
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))


def rollout(env, seconds: float, transient_s: float) -> dict:
    """Plain PD on the MuJoCo C twin of ``env`` (one subject) from its deterministic reset."""
    import jax
    import numpy as np

    from gait_mjx.envs import rig
    from gait_mjx.envs.mujoco_c import CWalker
    from gait_mjx.envs.walker_env import CONTACT_GAP_M

    w = CWalker(env)
    w.set_state(jax.jit(env.reset)(jax.random.PRNGKey(0)))
    L = env.layout
    radius = env.config.model.contact_radius_m
    z, vz, airborne, right_down = [], [], [], []

    def on_physics_step():
        h = w.data.site_xpos[L.contact_sites, 2] - radius
        right, left = min(h[0], h[1]) < CONTACT_GAP_M, min(h[2], h[3]) < CONTACT_GAP_M
        z.append(float(w.data.qpos[1]))
        vz.append(float(w.data.qvel[1]))
        airborne.append(not (right or left))
        right_down.append(bool(right))

    for _ in range(int(round(seconds / env.dt))):
        w.control_step(np.zeros(env.action_size), on_physics_step)
    dt = env.physics_dt
    first = int(round(transient_s / dt))
    z, vz = np.asarray(z[first:]), np.asarray(vz[first:])
    air, down = np.asarray(airborne[first:]), np.asarray(right_down[first:])
    # right-foot strikes: rising edges of contact at least 0.1 s apart (a bounce within 0.1 s is the same strike)
    rising = np.flatnonzero(down[1:] & ~down[:-1]) + 1
    strikes = []
    for i in rising:
        if not strikes or (i - strikes[-1]) * dt > 0.1:
            strikes.append(i)
    intervals = np.diff(np.asarray(strikes)) * dt
    stride = float(env.subjects[0].stride_time_s)
    mass = float(env.sys.body_mass_kg)
    c = env.config.support.vertical_damping_ns_per_m_per_kg
    force = -rig.support_damping_force_n(vz, c * mass) / (mass * 9.81) * 100.0  # in % of body weight (sign dropped: rms and peak)
    return {
        "hip_ptp_cm": float(np.ptp(z) * 100.0),
        "flight_fraction": float(air.mean()),
        "strike_interval_s": [round(float(t), 3) for t in intervals],
        "strides_fraction": float(np.mean(np.abs(intervals / stride - 1.0) <= 0.15)) if len(intervals) else 0.0,
        "damper_force_rms_pct_bw": float(np.sqrt(np.mean(force ** 2))),
        "damper_force_peak_pct_bw": float(np.max(np.abs(force))),
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--dampings", type=float, nargs="+", default=[0.0, 5.0, 10.0, 15.0, 20.0],
                    help="support.vertical_damping_ns_per_m_per_kg values")
    ap.add_argument("--subjects", nargs="+", default=None, help="subject ids (default: all of the shipped reference)")
    ap.add_argument("--seconds", type=float, default=8.0)
    ap.add_argument("--transient-s", type=float, default=3.0)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="a further env override on the named configs' rig, e.g. support.fraction=0.6")
    ap.add_argument("--out", default=str(pathlib.Path(__file__).resolve().parent / "results" / "support_damping_cpu.json"))
    args = ap.parse_args(argv)

    import numpy as np

    from experiments._common import write_study
    from gait_mjx.config import apply_overrides
    from gait_mjx.data.fourier import fourier_eval_np
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.config import rehab_env_config

    refs = load_references(default_reference_path(), args.subjects)
    base = ["control.feedforward_iterations=0", "control.residual_scale_nm=0", "reset.random_phase=false",
            "reset.noise_q_rad=0", "reset.noise_dq_radps=0", *args.set]
    rows = []
    for ref in refs:
        measured = [fourier_eval_np(np.asarray(ref.height_coeffs, np.float64), p)[0][0] for p in np.arange(200) / 200]
        for c in args.dampings:
            env = WalkerEnv(apply_overrides(rehab_env_config(), base + [f"support.vertical_damping_ns_per_m_per_kg={c}"]), [ref])
            row = {"subject": ref.subject_id, "damping_ns_per_m_per_kg": c,
                   "measured_hip_ptp_cm": float(np.ptp(measured) * 100.0), **rollout(env, args.seconds, args.transient_s)}
            rows.append(row)
            print(f"{ref.subject_id} c={c:g}: hip ptp {row['hip_ptp_cm']:.1f} cm (measured {row['measured_hip_ptp_cm']:.1f}), "
                  f"flight {row['flight_fraction']:.3f}, strides {row['strides_fraction']:.2f}, "
                  f"damper {row['damper_force_rms_pct_bw']:.0f} % BW rms / {row['damper_force_peak_pct_bw']:.0f} peak", flush=True)
    summary = {}
    for c in args.dampings:
        sel = [r for r in rows if r["damping_ns_per_m_per_kg"] == c]
        summary[f"{c:g}"] = {
            "hip_ptp_over_measured_min_max": [min(r["hip_ptp_cm"] / r["measured_hip_ptp_cm"] for r in sel),
                                              max(r["hip_ptp_cm"] / r["measured_hip_ptp_cm"] for r in sel)],
            "flight_fraction_max": max(r["flight_fraction"] for r in sel),
            "strides_fraction_min": min(r["strides_fraction"] for r in sel),
            "damper_force_rms_pct_bw_max": max(r["damper_force_rms_pct_bw"] for r in sel),
        }
    write_study(args.out, "gait_mjx.support_damping/1", "support_damping.py", argv, args, summary, rows)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
