"""Does a sensing delay bound plain PD's best gains? Plain PD over Kp scales and delays on the MuJoCo C twin.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/pd_delay.py [--kp-scales 1 2 4 8 16] [--kd-scales 0.5 1 2]
        [--delays-ms 0 2 4 10] [--subjects ID ...] [--seconds 15] [--out FILE]

On the simulated walker plain PD tracks closer the stiffer it is, with no optimum (docs/envs.md, "Plain PD over a
wider gain grid"): the simulation measures joint angles and rates exactly and at once. A robot reads them through
encoders and a bus, some milliseconds late. Here the PD law of the env on its MuJoCo C twin
(``gait_mjx.envs.mujoco_c.CWalker``, the named configs' rig, no feedforward, zero residual) acts on the joint angles
and rates of ``control.sensing_delay_steps`` physics steps earlier (2 ms each; a delay is rounded to whole steps); the scales multiply
``BASE_GAINS`` (Kp 1200 / 800, Kd 40 / 20: the named configs' gains when this was measured; with the 2 ms delay they
were then Kp 4800 / 3200, from this and the MJX sweeps, and are now Kp 6300 / 4200, Kd 27.5 / 13.75, docs/envs.md). Per delay and gain: hip /
knee RMSE after 3 s, the torque-rate RMS (control-rate samples, as ``gait-mjx eval``), whether the walker stayed
up; then per delay the gain pair with the lowest hip + knee RMSE among those where every subject stayed up, without
chatter (mean torque-rate RMS under 5 x that of BASE_GAINS without delay). Writes
experiments/results/pd_delay_<device>.json.
"""

from __future__ import annotations

import argparse
import collections
import datetime
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import device_kind, write_results  # noqa: E402

# what the scales multiply (N*m/rad, N*m*s/rad): the named configs' gains when experiments/results/pd_delay_cpu.json was measured
BASE_GAINS = {"kp_hip": 1200.0, "kd_hip": 40.0, "kp_knee": 800.0, "kd_knee": 20.0}

TRANSIENT_S = 3.0
CHATTER_FACTOR = 5.0  # chatter runs at 2,600-13,000 N*m/s, a stiff smooth PD at up to ~1,700 (measured here)


def rollout(env, combination: int, start, seconds: float) -> dict:
    """Plain PD on the C twin of ``env`` (its ``control.sensing_delay_steps``) from ``start``: RMSE after 3 s,
    torque-rate RMS, whether it stayed up."""
    import numpy as np

    from gait_mjx.envs.mujoco_c import CWalker

    zero = np.zeros(env.action_size)
    hk, hr = env.layout.tracked_qpos, env.layout.tracked_ref
    w = CWalker(env, combination)
    w.set_state(start)
    steps, skip = int(round(seconds / env.dt)), int(round(TRANSIENT_S / env.dt))
    taus, errs = [], []
    leg = float(env.combination_sys(combination).leg_length_m)
    ok = True
    for t in range(steps):
        tau = w.control_step(zero)
        if not (np.all(np.isfinite(w.data.qpos)) and w.data.qpos[1] > 0.5 * leg):
            ok = False
            break
        if t >= skip:
            taus.append(tau)
            errs.append(w.data.qpos[hk] - w.reference_q()[hr])
    if not ok:
        return {"stayed_up": False, "hip_rmse_rad": None, "knee_rmse_rad": None, "torque_rate_rms_nm_per_s": None}
    e, tau = np.asarray(errs), np.asarray(taus)
    rm = np.sqrt(np.mean(e**2, axis=0))
    return {"stayed_up": True, "hip_rmse_rad": float(np.mean(rm[[0, 2]])), "knee_rmse_rad": float(np.mean(rm[[1, 3]])),
            "torque_rate_rms_nm_per_s": float(np.sqrt(np.mean((np.diff(tau, axis=0) / env.dt) ** 2)))}


def best_per_delay(rows: list[dict], reference_rate: float) -> dict:
    """Per delay (ms) the (Kp, Kd) scales whose mean hip + knee RMSE is lowest among those where every subject stayed up
    and the mean torque rate is under CHATTER_FACTOR x ``reference_rate``."""
    by = collections.defaultdict(list)
    for r in rows:
        by[(r["delay_ms"], r["kp_scale"], r["kd_scale"])].append(r)
    best = {}
    for (delay, kp, kd), rs in sorted(by.items()):
        if not all(r["stayed_up"] for r in rs):
            continue
        rate = sum(r["torque_rate_rms_nm_per_s"] for r in rs) / len(rs)
        err = sum(r["hip_rmse_rad"] + r["knee_rmse_rad"] for r in rs) / len(rs)
        if rate >= CHATTER_FACTOR * reference_rate:
            continue
        if delay not in best or err < best[delay]["hip_plus_knee_rmse_rad"]:
            best[delay] = {"kp_scale": kp, "kd_scale": kd, "hip_plus_knee_rmse_rad": err, "torque_rate_rms_nm_per_s": rate}
    return best


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--kp-scales", type=float, nargs="+", default=[1, 2, 4, 8, 16])
    ap.add_argument("--kd-scales", type=float, nargs="+", default=[0.5, 1, 2], help="factors on the shipped Kd")
    ap.add_argument("--delays-ms", type=float, nargs="+", default=[0, 2, 4, 10])
    ap.add_argument("--subjects", nargs="+", default=None)
    ap.add_argument("--seconds", type=float, default=15.0)
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    if any(not (k > 0) for k in args.kp_scales + args.kd_scales) or any(not (d >= 0) for d in args.delays_ms):
        raise SystemExit("--kp-scales and --kd-scales must be > 0 and --delays-ms >= 0")

    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.config import rehab_env_config

    t0 = time.monotonic()
    subjects = load_references(default_reference_path(), args.subjects)
    base = apply_overrides(rehab_env_config(), [f"control.{k}={v}" for k, v in BASE_GAINS.items()] + ["control.sensing_delay_steps=0"])
    c = base.control
    rows = []
    for kp, kd in [(kp, kd) for kp in args.kp_scales for kd in args.kd_scales]:
        gains = [f"control.kp_hip={c.kp_hip * kp}", f"control.kp_knee={c.kp_knee * kp}", f"control.kd_hip={c.kd_hip * kd}",
                 f"control.kd_knee={c.kd_knee * kd}", "control.feedforward_iterations=0", "control.feedforward_check_s=0"]
        starts = None
        for delay_ms in args.delays_ms:
            steps = int(round(delay_ms / 1000.0 / base.sim.timestep_s))
            env = WalkerEnv(apply_overrides(base, gains + [f"control.sensing_delay_steps={steps}"]), subjects, (1.0,))
            if starts is None:  # the delay-free start: the sensors' pipeline is filled from it in CWalker.set_state
                starts = WalkerEnv(apply_overrides(base, gains), subjects, (1.0,)).feedforward_start_states(range(len(subjects)))
            for i, s in enumerate(subjects):
                r = rollout(env, i, starts[i], args.seconds)
                rows.append({"subject": s.subject_id, "kp_scale": kp, "kd_scale": kd, "delay_ms": delay_ms,
                             "delay_physics_steps": steps, **r})
            rs = [r for r in rows if r["kp_scale"] == kp and r["kd_scale"] == kd and r["delay_ms"] == delay_ms]
            up = [r for r in rs if r["stayed_up"]]
            msg = (f"{sum(r['hip_rmse_rad'] for r in up) / len(up):.4f} / {sum(r['knee_rmse_rad'] for r in up) / len(up):.4f} rad, "
                   f"{sum(r['torque_rate_rms_nm_per_s'] for r in up) / len(up):.0f} N*m/s") if up else "-"
            print(f"Kp x{kp:g} Kd x{kd:g}, delay {delay_ms:g} ms: {len(up)} of {len(rs)} up; {msg}", flush=True)
    ref = [r for r in rows if r["kp_scale"] == 1 and r["kd_scale"] == 1 and r["delay_ms"] == 0 and r["stayed_up"]]
    ref_rate = sum(r["torque_rate_rms_nm_per_s"] for r in ref) / len(ref) if ref else float("inf")
    doc = {"started": datetime.datetime.now().isoformat(timespec="seconds"), "device": device_kind(),
           "seconds": args.seconds, "transient_s": TRANSIENT_S, "base_gains": {"kp_hip": c.kp_hip, "kd_hip": c.kd_hip,
           "kp_knee": c.kp_knee, "kd_knee": c.kd_knee}, "chatter_factor": CHATTER_FACTOR, "reference_rate_nm_per_s": ref_rate,
           "rows": rows, "best_per_delay_ms": best_per_delay(rows, ref_rate), "elapsed_s": round(time.monotonic() - t0, 1),
           "command": " ".join(["experiments/pd_delay.py"] + (argv if argv is not None else sys.argv[1:]))}
    for d, b in doc["best_per_delay_ms"].items():
        print(f"delay {d:g} ms: best Kp x{b['kp_scale']:g} Kd x{b['kd_scale']:g} ({b['hip_plus_knee_rmse_rad']:.4f} rad hip + knee, {b['torque_rate_rms_nm_per_s']:.0f} N*m/s)")
    write_results(doc, args.out, "pd_delay", device_kind())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
