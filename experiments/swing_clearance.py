"""Why plain PD (and some trained policies) walk backwards under the harness: the swing foot drags.

    .venv/bin/python experiments/swing_clearance.py            # shipped subjects, the named configs' env

For every subject of the reference, on the walker the named training configs use
(``gait_mjx.training.config.rehab_env_config``: 80 % body-weight support, trunk harness):

1. **Kinematic clearance.** The model posed at the reference's hip/knee/ankle angles (trunk upright) over
   one gait cycle: the lowest point (heel or toe sphere) of the right foot above the left's during the
   right leg's swing (phase 0.65-0.95, right heel strike at 0). Negative = the swing foot would be below the
   stance foot, i.e. the "swing" leg carries the body. The reference comes from humans who also clear the
   foot with pelvic list and hip abduction, which a sagittal walker does not have.
2. **Where the walker's horizontal ground force comes from under plain PD** (zero residual, MuJoCo C,
   ``--seconds`` from a reference-state reset at phase 0): the forward impulse (N*s) of the foot contacts
   split by the reference phase of the leg they belong to (stance: leg phase < the subject's stance
   fraction), the vertical impulses likewise, and the mean forward speed. A swing leg with a vertical
   impulse comparable to the stance leg's, and a backward (negative) forward impulse, is a dragging foot:
   it is swung forward while on the ground, which pushes the body backwards.

Check: the total vertical ground impulse equals the unsupported weight times the time, (1 - support) m g T,
up to the change of vertical momentum and the support damper's impulse (-c M dz).
Writes experiments/results/swing_clearance_cpu.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import sys

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[1]))

RIGHT_SWING = (0.65, 0.95)  # phases of the right leg's swing checked for kinematic clearance


def kinematic_clearance(env, combination: int, n: int = 200) -> dict:
    """Right foot's lowest sphere height above the left's over the right swing, the model posed at the reference."""
    import mujoco
    import numpy as np

    from gait_mjx.data.fourier import fourier_eval_np

    m = env.mj_models[combination]
    d = mujoco.MjData(m)
    ref = env.subjects[env.combinations[combination][0]]
    coeffs = np.asarray(ref.joint_coeffs, np.float64)
    sid = {s: mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_SITE, s) for s in ("heel_r", "toe_r", "heel_l", "toe_l")}
    phases = np.arange(n) / n
    gap = np.zeros(n)
    for i, ph in enumerate(phases):
        q, _ = fourier_eval_np(coeffs, float(ph))
        d.qpos[:] = 0.0
        d.qpos[1] = 1.0
        d.qpos[env.layout.joints_qpos] = q
        d.qpos[2] = 0.0  # trunk upright, as the harness holds it
        mujoco.mj_kinematics(m, d)
        z = {s: float(d.site_xpos[j, 2]) for s, j in sid.items()}
        gap[i] = min(z["heel_r"], z["toe_r"]) - min(z["heel_l"], z["toe_l"])
    sel = (phases > RIGHT_SWING[0]) & (phases < RIGHT_SWING[1])
    k = int(np.argmin(np.where(sel, gap, np.inf)))
    return {"min_m": float(gap[k]), "at_phase": float(phases[k]), "mean_m": float(gap[sel].mean())}


def pd_ground_impulses(env, combination: int, seconds: float, stance_fraction: float) -> dict:
    """Plain-PD rollout in MuJoCo C: forward speed and the feet's ground impulses by leg phase (N*s)."""
    import jax
    import mujoco
    import numpy as np

    from gait_mjx.envs.mujoco_c import CWalker

    w = CWalker(env, combination)
    s0 = jax.jit(env.reset_with_sys)(env.combination_sys(combination), jax.random.PRNGKey(0))  # eager MJX on CPU takes a minute
    s0 = s0.replace(info={**s0.info, "phase": jax.numpy.zeros(())})
    w.set_state(s0)
    m, d = w.model, w.data
    feet = [mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, b) for b in ("foot_r", "foot_l")]
    imp = {f"{ax}_{k}": 0.0 for ax in ("forward", "vertical") for k in ("stance", "swing")}
    x0, z0, vz0 = float(d.qpos[0]), float(d.qpos[1]), float(d.qvel[1])
    steps = int(round(seconds / env.dt))
    f6 = np.zeros(6)
    zero = np.zeros(env.action_size)

    def count_contacts():  # after each physics step; w.phase is the control step's starting phase
        for i in range(d.ncon):
            con = d.contact[i]
            b1, b2 = int(m.geom_bodyid[con.geom1]), int(m.geom_bodyid[con.geom2])
            foot, sign = (b2, 1.0) if b1 == 0 else (b1, -1.0)
            if foot not in feet:
                continue
            mujoco.mj_contactForce(m, d, i, f6)
            world = con.frame.reshape(3, 3).T @ f6[:3]  # force of geom1 on geom2, world frame
            leg_phase = (w.phase - 0.5 * feet.index(foot)) % 1.0
            part = "stance" if leg_phase < stance_fraction else "swing"
            imp[f"forward_{part}"] += sign * float(world[0]) * env.physics_dt
            imp[f"vertical_{part}"] += sign * float(world[2]) * env.physics_dt

    for _ in range(steps):
        w.control_step(zero, on_physics_step=count_contacts)
    T = steps * env.dt
    weight = float(np.sum(m.body_mass)) * -float(m.opt.gravity[2])
    support = env.config.support.fraction
    out = {k: round(v, 2) for k, v in imp.items()}
    out["speed_mps"] = (float(d.qpos[0]) - x0) / T
    # the support's damper (-c M v_z on root_z) takes the impulse -c M (z_end - z0); the ground gives it back
    damper_n_s_per_m = env.config.support.vertical_damping_ns_per_m_per_kg * float(np.sum(m.body_mass))
    out["expected_vertical_n_s"] = ((1.0 - support) * weight * T + float(np.sum(m.body_mass)) * (float(d.qvel[1]) - vz0)
                                    + damper_n_s_per_m * (float(d.qpos[1]) - z0))
    return out


def stance_fraction(ref) -> float:
    """The subject's stance phase as a fraction of the cycle (0.6 if the reference does not say)."""
    ch = getattr(ref, "characteristics", None) or {}
    return float(ch.get("stance_pct", 60.0)) / 100.0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--reference", default=None, help="reference JSON (default: the shipped default subjects)")
    ap.add_argument("--subjects", nargs="*", default=None, help="subject ids (default: all in the reference)")
    ap.add_argument("--seconds", type=float, default=10.0, help="length of each PD rollout (s)")
    ap.add_argument("--out", default=None, help="JSON path (default experiments/results/swing_clearance_cpu.json)")
    ap.add_argument("overrides", nargs="*", help="env config overrides (KEY=VALUE, keys as in --set env.KEY)")
    args = ap.parse_args(argv)

    import jax

    jax.config.update("jax_platforms", "cpu")
    from gait_mjx.config import apply_overrides, to_dict
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.config import rehab_env_config

    ref_path = pathlib.Path(args.reference) if args.reference else default_reference_path()
    subjects = load_references(ref_path, args.subjects or None)
    env_cfg = apply_overrides(rehab_env_config(), args.overrides)
    env = WalkerEnv(env_cfg, subjects, (1.0,))
    rows = {}
    for c, ref in enumerate(env.subjects):
        row = {"speed_ref_mps": float(ref.speed_mps), "stance_fraction": stance_fraction(ref),
               "kinematic_right_swing_clearance": kinematic_clearance(env, c),
               "pd": pd_ground_impulses(env, c, args.seconds, stance_fraction(ref))}
        rows[ref.subject_id] = row
        k, p = row["kinematic_right_swing_clearance"], row["pd"]
        print(f"{ref.subject_id}: swing clearance min {k['min_m']:+.3f} m (phase {k['at_phase']:.2f}), "
              f"PD speed {p['speed_mps']:+.2f} m/s (subject {ref.speed_mps:.2f}); forward impulse stance "
              f"{p['forward_stance']:+.0f} swing {p['forward_swing']:+.0f} N*s; vertical stance "
              f"{p['vertical_stance']:.0f} swing {p['vertical_swing']:.0f} (expected total "
              f"{p['expected_vertical_n_s']:.0f}) N*s")
    out = pathlib.Path(args.out) if args.out else pathlib.Path(__file__).resolve().parent / "results" / "swing_clearance_cpu.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps({
        "what": "swing-foot clearance of the reference pose and the plain PD's ground impulses by leg phase",
        "command": "experiments/swing_clearance.py " + " ".join(argv if argv is not None else sys.argv[1:]),
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "reference": str(ref_path), "seconds": args.seconds, "env": to_dict(env_cfg), "subjects": rows,
    }, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
