"""The dynamics report: MuJoCo checks, Lyapunov regulation, tracking, reference inverse dynamics -> figures,
a markdown table and JSON (what ``gait-mjx dynamics`` writes)."""

from __future__ import annotations

import json
import pathlib
import time

import jax
import jax.numpy as jnp
import mujoco
import numpy as np

from gait_mjx.data.reference import SubjectReference
from gait_mjx.dynamics import stability as st
from gait_mjx.dynamics import two_link as tl
from gait_mjx.envs.anthropometry import body_segments

# initial states of the regulation runs (q0 [rad], dq0 [rad/s]) towards q_d
REGULATION_TARGET = (0.2, 0.3)
MASS_SCALES = (0.95, 1.05)  # plant link masses and inertias x scale, controller nominal
REGULATION_STARTS = (((0.8, 1.2), (0.0, 0.0)), ((-0.6, 0.1), (2.0, -3.0)), ((1.5, 0.0), (-4.0, 5.0)), ((0.2, 1.8), (0.0, 0.0)))


def mujoco_checks(p: tl.TwoLinkParams, segments, n: int = 200, seed: int = 0) -> dict[str, float]:
    """Largest |difference| between the analytic model and MuJoCo C at ``n`` random states."""
    from gait_mjx.dynamics import two_link_leg as leg

    rng = np.random.default_rng(seed)
    out = {}
    with jax.enable_x64(True):
        for foot_body in (False, True):
            model = leg.build_model(p, segments=segments, foot_body=foot_body)
            data = mujoco.MjData(model)
            q = rng.uniform(-np.pi, np.pi, (n, 2))
            dq = rng.normal(0, 5, (n, 2))
            m_an = np.asarray(tl.mass_matrix(p, q))
            b_an = np.asarray(tl.bias(p, q, dq))
            m_err = b_err = 0.0
            for k in range(n):
                leg.set_state(model, data, q[k], dq[k])
                m_err = max(m_err, float(np.abs(leg.full_mass_matrix(model, data) - m_an[k]).max()))
                b_err = max(b_err, float(np.abs(data.qfrc_bias - b_an[k]).max()))
            tag = "welded_foot" if foot_body else "lumped_foot"
            out[f"mass_matrix_max_abs_err_{tag}"] = m_err
            out[f"bias_max_abs_err_{tag}"] = b_err
        # closed form vs autodiff
        dq = rng.normal(0, 5, (n, 2))
        ddq = rng.normal(0, 30, (n, 2))
        ad = jax.jit(lambda x, v, a: (tl.mass_matrix_autodiff(p, x), tl.inverse_dynamics_autodiff(p, x, v, a)))(q, dq, ddq)
        out["autodiff_vs_closed_form_M"] = float(np.abs(ad[0] - tl.mass_matrix(p, q)).max())
        out["autodiff_vs_closed_form_tau"] = float(np.abs(ad[1] - tl.inverse_dynamics(p, q, dq, ddq)).max())
        # energy drift without torque or friction, RK4 1 ms, 3 s
        model = leg.build_model(p, damping=False, timestep_s=0.001, integrator="rk4")
        data = mujoco.MjData(model)
        q0, dq0 = np.array([1.2, 0.4]), np.array([2.0, -4.0])
        leg.set_state(model, data, q0, dq0)
        qs, dqs = np.zeros((3000, 2)), np.zeros((3000, 2))
        for k in range(3000):
            mujoco.mj_step(model, data)
            qs[k], dqs[k] = data.qpos, data.qvel
        e = np.asarray(tl.total_energy(p, qs, dqs))
        e0 = float(tl.total_energy(p, q0, dq0))
        scale = float(tl.kinetic_energy(p, q0, dq0)) + abs(float(tl.potential_energy(p, np.zeros(2))))
        out["energy_drift_rel_rk4_1ms_3s"] = float(np.max(np.abs(e - e0)) / scale)
    return out


def _fig_lyapunov(regs, regs_pd, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 3, figsize=(15, 4.2))
    for i, r in enumerate(regs):
        ax[0].semilogy(r["t"], np.maximum(r["V"], 1e-12), label=f"start {i + 1}: q0 = ({r['q'][0][0]:.1f}, {r['q'][0][1]:.1f}) rad, dq0 = ({r['dq'][0][0]:.1f}, {r['dq'][0][1]:.1f}) rad/s")
        ax[1].plot(r["t"], r["V_paper"], label=f"start {i + 1}")
    for i, r in enumerate(regs_pd):
        ax[2].plot(r["t"], r["W"] - r["W"][-1], label=f"start {i + 1}")
    ax[0].set(title="V = 1/2 dq'M dq + 1/2 e'Kp e   (PD + G)", xlabel="t (s)", ylabel="V (J)")
    ax[1].set(title="Eq. 23 as printed: 1/2 de'M de + 1/2 de'Kd de", xlabel="t (s)", ylabel="J")
    ax[2].set(title="plain PD: W = T + U + 1/2 e'Kp e  (minus final)", xlabel="t (s)", ylabel="J")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _fig_tracking(tracks, stride, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(3, 1, figsize=(11, 8), sharex=True)
    labels = {"pd": "PD", "pd_g": "PD + G(q)", "pd_id": "PD + inverse-dynamics feedforward"}
    for mode, sim in tracks.items():
        for j in range(2):
            ax[j].plot(sim["t"], sim["e"][:, j], lw=0.9, label=labels[mode])
    sim = tracks["pd"]
    ax[2].plot(sim["t"], sim["q_d"][:, 0], "k-", lw=1, label="hip reference")
    ax[2].plot(sim["t"], sim["q_d"][:, 1], "k--", lw=1, label="knee reference")
    for mode, color in (("pd", "C0"), ("pd_g", "C1")):
        ax[2].plot(tracks[mode]["t"], tracks[mode]["q"][:, 0], "-", color=color, lw=0.8, label=f"hip, {labels[mode]}")
        ax[2].plot(tracks[mode]["t"], tracks[mode]["q"][:, 1], "--", color=color, lw=0.8, label=f"knee, {labels[mode]}")
    for a, name in zip(ax[:2], ("hip", "knee")):
        a.axhline(0.1, color="grey", ls=":", lw=0.8)
        a.axhline(-0.1, color="grey", ls=":", lw=0.8)
        a.set(ylabel=f"{name} error q_d - q (rad)")
    ax[2].set(ylabel="angle (rad)", xlabel=f"t (s)  (stride {stride:.3f} s)")
    for a in ax:
        a.grid(alpha=0.3)
        a.legend(fontsize=7, ncol=3, loc="upper right")
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _fig_torques(idyn, subject_id, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(1, 2, figsize=(12, 4.2))
    ph = idyn["phase"] * 100
    for j, name in enumerate(("hip", "knee")):
        lo, hi = st.METHOD_TORQUE_RANGES_NM[name]
        ax[j].axhspan(lo, hi, color="orange", alpha=0.15, label=f"method's range {lo:g}..{hi:g} N*m")
        ax[j].plot(ph, idyn["tau"][:, j], "k-", lw=2, label="total")
        for term in ("inertial", "coriolis", "gravity", "friction"):
            ax[j].plot(ph, idyn[term][:, j], lw=1, label=term)
        ax[j].axhline(0, color="grey", lw=0.5)
        ax[j].set(title=f"{name} torque, subject {subject_id} (hip fixed, swinging leg)", xlabel="gait phase (%), 0 = right foot strike", ylabel="N*m (flexion +)")
        ax[j].grid(alpha=0.3)
        ax[j].legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def _md_table(rows) -> str:
    head = "| joint | min (N*m) | max (N*m) | peak abs | RMS | method's range | share of cycle in range | peak inertial | peak Coriolis | peak gravity | peak friction |\n"
    head += "|---|---|---|---|---|---|---|---|---|---|---|\n"
    for r in rows:
        lo, hi = r["method_range_nm"]
        head += (
            f"| {r['joint']} | {r['min_nm']:.1f} | {r['max_nm']:.1f} | {r['peak_abs_nm']:.1f} | {r['rms_nm']:.1f} | {lo:g}..{hi:g} | "
            f"{100 * r['share_of_cycle_in_method_range']:.0f} % | {r['peak_abs_inertial_nm']:.1f} | {r['peak_abs_coriolis_nm']:.1f} | "
            f"{r['peak_abs_gravity_nm']:.1f} | {r['peak_abs_friction_nm']:.1f} |\n"
        )
    return head


def run_report(
    subject: SubjectReference,
    out_dir: str | pathlib.Path,
    kp=(300.0, 200.0),
    kd=(20.0, 10.0),
    friction_nms: float = 0.5,
    cycles: float = 10.0,
    reference_label: str = "",
    side: str = "r",
) -> dict:
    """Write lyapunov.png, tracking.png, id_torques.png, dynamics.md and dynamics.json to ``out_dir``."""
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.time()
    seg = body_segments(subject.height_m, subject.mass_kg, where=f"subject {subject.subject_id}")
    p = tl.leg_params(seg, include_foot=True, fv1=friction_nms, fv2=friction_nms)
    kp = np.asarray(kp, float)
    kd = np.asarray(kd, float)
    checks = mujoco_checks(p, seg)

    regs = [st.simulate_regulation(p, q0, REGULATION_TARGET, kp, kd, dq0=dq0, t_end=3.0) for q0, dq0 in REGULATION_STARTS]
    regs_pd = [st.simulate_regulation(p, q0, REGULATION_TARGET, kp, kd, dq0=dq0, t_end=3.0, gravity_compensation=False) for q0, dq0 in REGULATION_STARTS]
    v_rise = max(st.max_increase(r["V"]) for r in regs)
    lyap = {
        "target_rad": list(REGULATION_TARGET),
        "V_max_step_increase_J": v_rise,
        # the same over the largest starting V: V's scale grows with Kp (1/2 e'Kp e), and a torque held over each
        # 0.5 ms step lets a stiff loop's sampled V rise by a little, though it falls by orders of magnitude overall
        "V_max_step_increase_rel": v_rise / max(float(r["V"][0]) for r in regs),
        "V_initial_J": [float(r["V"][0]) for r in regs],
        "V_final_J": [float(r["V"][-1]) for r in regs],
        "paper_eq23_max_step_increase_J": max(st.max_increase(r["V_paper"]) for r in regs),
        "paper_eq23_initial_and_max_J": [[float(r["V_paper"][0]), float(r["V_paper"].max())] for r in regs],
        "plain_pd_W_max_step_increase_J": max(st.max_increase(r["W"]) for r in regs_pd),
        "plain_pd_final_offset_rad": [(np.asarray(REGULATION_TARGET) - r["q"][-1]).tolist() for r in regs_pd],
        "dt_s": 0.0005,
        "integrator": "RK4",
    }
    _fig_lyapunov(regs, regs_pd, out / "lyapunov.png")

    ref = st.leg_reference(subject, side)
    tracks = {mode: st.simulate_tracking(p, ref, kp, kd, mode=mode, cycles=cycles) for mode in st.MODES}
    tracking = {
        mode: {
            **st.tracking_summary(sim, ref.stride_time_s, skip_cycles=1.0),
            "quasi_static_bound_rad": st.quasi_static_error_bound(p, ref, kp, mode),
        }
        for mode, sim in tracks.items()
    }
    _fig_tracking(tracks, ref.stride_time_s, out / "tracking.png")
    # link-mass error (the method's +-5 % study): the plant's masses and inertias scaled, the controller's nominal
    mass_error = {}
    for scale in MASS_SCALES:
        plant = p.replace_scaled(scale)
        mass_error[f"{scale:g}"] = {
            mode: st.tracking_summary(st.simulate_tracking(plant, ref, kp, kd, mode=mode, cycles=cycles, controller_params=p),
                                      ref.stride_time_s, skip_cycles=1.0)
            for mode in st.MODES
        }

    idyn = st.reference_inverse_dynamics(p, ref)
    rows = st.torque_table(idyn)
    _fig_torques(idyn, subject.subject_id, out / "id_torques.png")

    result = {
        "subject": {"id": subject.subject_id, "height_m": subject.height_m, "mass_kg": subject.mass_kg, "stride_time_s": subject.stride_time_s,
                    "speed_mps": subject.speed_mps, "side": side, "reference": reference_label},
        "leg_params": p.to_dict(),
        "gains": {"kp": kp.tolist(), "kd": kd.tolist()},
        "mujoco_checks": checks,
        "lyapunov_regulation": lyap,
        "tracking": tracking,
        "tracking_mass_error": mass_error,
        "tracking_setup": {"cycles": cycles, "dt_s": 0.001, "integrator": "RK4", "stats_skip_cycles": 1.0,
                           "start": "on the reference at phase 0", "control": "every physics step"},
        "inverse_dynamics_table": rows,
        "inverse_dynamics_cycle": {"phase": idyn["phase"].tolist(), "tau_hip_nm": idyn["tau"][:, 0].tolist(), "tau_knee_nm": idyn["tau"][:, 1].tolist()},
        "elapsed_s": time.time() - t0,
    }
    (out / "dynamics.json").write_text(json.dumps(result, indent=1))
    (out / "dynamics.md").write_text(markdown(result, rows))
    return result


def markdown(result: dict, rows) -> str:
    s = result["subject"]
    c = result["mujoco_checks"]
    ly = result["lyapunov_regulation"]
    g = result["gains"]
    md = f"# Two-link dynamics report: subject {s['id']} ({s['height_m']:.2f} m, {s['mass_kg']:.1f} kg, {s['side']} leg)\n\n"
    md += f"Reference: {s['reference']}; stride {s['stride_time_s']:.3f} s. Leg parameters (Winter 2009, foot lumped into the shank): "
    md += ", ".join(f"{k} = {v:.4g}" for k, v in result["leg_params"].items()) + ".\n\n"
    md += "## Checks against MuJoCo C (float64)\n\n| check | max abs error |\n|---|---|\n"
    md += "".join(f"| {k} | {v:.2e} |\n" for k, v in c.items()) + "\n"
    md += f"## Lyapunov function along PD + G regulation (Kp = {g['kp']}, Kd = {g['kd']}, RK4 0.5 ms)\n\n"
    inc, rel = ly["V_max_step_increase_J"], ly["V_max_step_increase_rel"]
    verdict = "non-increasing" if inc <= 0 else f"{rel:.1e} of the largest starting V: the held torque's sampling"
    md += f"- V = 1/2 dq'M dq + 1/2 e'Kp e: largest step-to-step increase {inc:.2e} J ({verdict}), "
    md += f"from {', '.join(f'{v:.1f}' for v in ly['V_initial_J'])} J to {', '.join(f'{v:.1e}' for v in ly['V_final_J'])} J in 3 s.\n"
    md += f"- Eq. 23 as printed (de'Kd de): largest step increase {ly['paper_eq23_max_step_increase_J']:.2e} J; "
    md += "starts, peaks at " + ", ".join(f"{a:.1f} -> {b:.1f}" for a, b in ly["paper_eq23_initial_and_max_J"]) + " J: not a Lyapunov function.\n"
    md += f"- plain PD: W = T + U + 1/2 e'Kp e, largest step increase {ly['plain_pd_W_max_step_increase_J']:.2e} J; steady offsets "
    md += ", ".join(str(np.round(o, 4).tolist()) for o in ly["plain_pd_final_offset_rad"]) + " rad.\n\n"
    md += f"## Tracking the reference ({result['tracking_setup']['cycles']:g} strides, statistics after the first)\n\n"
    md += "| controller | RMSE hip (rad) | RMSE knee (rad) | max abs e hip | max abs e knee | quasi-static estimate hip, knee | peak abs tau hip, knee (N*m) |\n|---|---|---|---|---|---|---|\n"
    for mode, t in result["tracking"].items():
        md += (f"| {mode} | {t['rmse_rad'][0]:.4f} | {t['rmse_rad'][1]:.4f} | {t['max_abs_error_rad'][0]:.4f} | {t['max_abs_error_rad'][1]:.4f} | "
               f"{t['quasi_static_bound_rad'][0]:.3f}, {t['quasi_static_bound_rad'][1]:.3f} | {t['peak_abs_torque_nm'][0]:.1f}, {t['peak_abs_torque_nm'][1]:.1f} |\n")
    md += "\nLink-mass error (plant masses and inertias x scale, controller nominal, same strides and statistics as above):\n\n"
    md += "| plant mass scale | controller | RMSE hip (rad) | RMSE knee (rad) | change vs nominal hip, knee |\n|---|---|---|---|---|\n"
    for scale, modes in result["tracking_mass_error"].items():
        for mode, t in modes.items():
            nom = result["tracking"][mode]["rmse_rad"]
            ch = [100 * (a / b - 1) for a, b in zip(t["rmse_rad"], nom)]
            md += f"| {scale} | {mode} | {t['rmse_rad'][0]:.4f} | {t['rmse_rad'][1]:.4f} | {ch[0]:+.0f} %, {ch[1]:+.0f} % |\n"
    md += "\n## Inverse dynamics of the reference (hip fixed in space: a swinging leg, not a stance leg)\n\n"
    md += _md_table(rows)
    md += ("\nTorques in the direction of q (hip flexion +, knee flexion +), Winter (2009) segments, foot lumped into the shank. "
           "These are the torques of a leg swinging in the air with its hip fixed in space, over the whole cycle: the stance-phase "
           "motion is done without ground contact, so no body weight is carried; the hip's large negative torque at 90-100 % is the "
           "deceleration of the swinging thigh and of the extending knee (terminal swing), and at 0-5 % the motor goes on "
           "stopping a leg that, in walking, the floor would stop. The method's ranges "
           "(hip 0..50, knee -10..60 N*m) are for its robot walking, probably with the stance leg loaded; the article does not say. "
           "The two sets are not comparable one to one.\n")
    return md
