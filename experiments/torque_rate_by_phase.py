"""Where in the gait cycle is PD + feedforward rougher than plain PD? The torque rate at the physics rate, by phase.

    python experiments/torque_rate_by_phase.py [--subjects 2014015 2014007] [--bins 20] [--seconds 20]
        [--transient-s 3] [--reference FILE] [--locked-max-hz 40] [--set KEY=VALUE ...]
        [--out experiments/results/torque_rate_by_phase_cpu.json]

On the MuJoCo C twin of the named configs' rig (``rehab_env_config``, mass x1), each subject's ILC feedforward as the
env keeps it (learnt and checked as ``make train`` does, adapting online as the config says), from the ILC's start
(the twin's phase-0 reset): plain PD and PD + ff, zero residual. At every physics step the applied torque of all
actuated joints is recorded; after ``--transient-s``, the squared torque rate between physics steps is binned by
the gait phase of the step. Per controller: the physics-rate torque-rate RMS, the tables' (each control step's last
physics step, differenced at the control rate), and per phase bin the RMS of the rate there, each bin's share of the
mean square, the same per joint, and PD + ff's excess over plain PD in each bin (N*m/s RMS within the bin, and in share of the whole
excess). Per controller also the tables' rate by frequency band (0-5, 5-10, 10-20, 20-40, 40-50 Hz of the
control-rate samples: the gait's own torque is in the first two, the feedforward's 8 harmonics of stop 41 are below ~8 Hz, its 24 since stop 42 below ~24 Hz) and
split into the part that recurs at the same phase every stride (a Fourier series in the gait phase up to
``--locked-max-hz``) and the part that does not (``tables_rate_split``). ``--reference FILE``: the subjects of
another reference file (the held-out subjects of ``assets/references/heldout.json``, say). A diagnostic for
docs/envs.md ("What the adaptation costs in smoothness", "The torque rate by frequency"), not a setting.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import c_twin_record, nominal_starts  # noqa: E402


def rollout(env, combination: int, start, ff, seconds: float, transient_s: float) -> dict:
    """One C-twin rollout of the env's law with feedforward ``ff`` (None: plain PD): per-physics-step torques."""
    r = c_twin_record(env, combination, start, ff, seconds)
    skip = int(round(transient_s / env.physics_dt))
    tau, ph = r["tau"][skip:], r["phase"][skip:]
    sq_joint = np.square(np.diff(tau, axis=0) / env.physics_dt)  # [T-1, n_act]: the step into each step
    sq = sq_joint.mean(axis=1)  # mean over joints, as the eval
    skip_c = int(round(transient_s / env.dt))
    lastc = r["last"][skip_c:]
    tables = float(np.sqrt(np.mean(np.square(np.diff(lastc, axis=0) / env.dt))))
    return {"sq": sq, "sq_joint": sq_joint, "phase": ph[1:], "physics": float(np.sqrt(np.mean(sq))), "tables": tables,
            "last": lastc, "last_phase": r["last_phase"][skip_c:]}


def band_rms(d: np.ndarray, dt: float, bands_hz) -> dict:
    """RMS of ``d`` [T, n_act] (all joints) in each frequency band (Hz; Parseval: the bands' mean squares add up to
    the whole's)."""
    power = np.abs(np.fft.rfft(d, axis=0)) ** 2
    power[1:-1 if d.shape[0] % 2 == 0 else None] *= 2.0
    freq = np.fft.rfftfreq(d.shape[0], dt)
    norm = d.shape[0] ** 2 * d.shape[1]
    return {f"{lo:g}-{hi:g}": float(np.sqrt(np.sum(power[(freq >= lo) & ((freq < hi) | (hi >= freq[-1]))]) / norm))
            for lo, hi in bands_hz}


def rate_split(r: dict, dt: float, stride_time_s: float, locked_max_hz: float) -> dict:
    """The tables' torque rate (control-rate samples, differenced at the control rate, all joints; N*m/s RMS) by
    frequency band, and split into its phase-locked part (the least-squares Fourier series in the gait phase up to
    ``locked_max_hz``, i.e. what recurs at the same phase every stride: the gait's torque and any ringing that the
    strides repeat) and the rest (what does not repeat: cycle-to-cycle variation and the delayed loop's buzz). The
    two mean squares add up to the whole's but for their cross term (returned)."""
    from gait_mjx.data.fourier import design_matrix, fit_fourier

    tau, ph = r["last"], r["last_phase"]
    h = max(1, int(locked_max_hz * stride_time_s))
    locked = design_matrix(ph, h) @ fit_fourier(ph, tau, h).T  # [T, n_act]
    d_all, d_locked = np.diff(tau, axis=0) / dt, np.diff(locked, axis=0) / dt
    d_rest = d_all - d_locked
    return {"whole": float(np.sqrt(np.mean(d_all ** 2))), "by_band_hz": band_rms(d_all, dt, RATE_BANDS_HZ),
            "phase_locked": float(np.sqrt(np.mean(d_locked ** 2))), "not_locked": float(np.sqrt(np.mean(d_rest ** 2))),
            "cross_ms": float(2.0 * np.mean(d_locked * d_rest)), "locked_harmonics": h}


RATE_BANDS_HZ = ((0.0, 5.0), (5.0, 10.0), (10.0, 20.0), (20.0, 40.0), (40.0, 50.0))


def bin_index(phase: np.ndarray, bins: int) -> np.ndarray:
    """The phase bin of each sample (phase in [0, 1); the top edge stays in the last bin)."""
    return np.minimum((phase * bins).astype(int), bins - 1)


def by_phase(r: dict, bins: int) -> tuple[np.ndarray, np.ndarray]:
    """Per phase bin: mean squared rate there and the bin's share of all samples' squared rate."""
    idx = bin_index(r["phase"], bins)
    total = np.sum(r["sq"])
    ms = np.array([np.mean(r["sq"][idx == b]) if np.any(idx == b) else 0.0 for b in range(bins)])
    share = np.array([np.sum(r["sq"][idx == b]) / total for b in range(bins)])
    return ms, share


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--subjects", nargs="+", default=["2014015", "2014007"])
    ap.add_argument("--bins", type=int, default=20)
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--transient-s", type=float, default=3.0)
    ap.add_argument("--reference", default=None, help="reference file of the subjects (default: the shipped default)")
    ap.add_argument("--locked-max-hz", type=float, default=40.0,
                    help="the phase-locked part of the tables' rate: the Fourier series in the gait phase up to this frequency")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="env config override")
    ap.add_argument("--out", default=str(ROOT / "experiments/results/torque_rate_by_phase_cpu.json"))
    args = ap.parse_args(argv)
    if args.bins < 1 or args.seconds <= args.transient_s or args.transient_s < 0:
        raise SystemExit("--bins must be >= 1 and --seconds > --transient-s >= 0")

    from gait_mjx.config import apply_overrides
    from gait_mjx.data.fourier import fourier_eval_np
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.envs.walker_model import actuated_names
    from gait_mjx.io_atomic import json_safe, write_text
    from gait_mjx.training.config import rehab_env_config

    t0 = time.time()
    config = apply_overrides(rehab_env_config(), args.set)
    nyquist_hz = 0.5 / config.sim.control_dt_s
    if not (0.0 < args.locked_max_hz <= nyquist_hz):
        raise SystemExit(f"--locked-max-hz = {args.locked_max_hz}: expected 0 < Hz <= {nyquist_hz:g} (the control rate's Nyquist frequency)")
    subjects = load_references(args.reference or default_reference_path(), args.subjects)
    env = WalkerEnv(config, subjects, mass_scales=(1.0,))  # learns and checks each subject's feedforward
    names = list(actuated_names(config.model))
    out = {"command": " ".join(["python", "experiments/torque_rate_by_phase.py"] + (argv if argv is not None else sys.argv[1:])),
           "gains": {k: getattr(config.control, k) for k in ("kp_hip", "kd_hip", "kp_knee", "kd_knee")},
           "seconds": args.seconds, "transient_s": args.transient_s, "bins": args.bins, "subjects": {}}
    for s, comb, start, ff in nominal_starts(env):  # ff: zeros for a subject kept at plain PD, held
        pd, pdff = (rollout(env, comb, start, f, args.seconds, args.transient_s) for f in (None, ff))
        (ms_pd, sh_pd), (ms_ff, sh_ff) = by_phase(pd, args.bins), by_phase(pdff, args.bins)
        # excess mean square per bin, weighted by the bin's share of the time, so the bins' excesses sum to the whole
        w = np.bincount(bin_index(pdff["phase"], args.bins), minlength=args.bins) / len(pdff["phase"])
        excess = (ms_ff - ms_pd) * w
        # the same excess joint by joint (mean square over the run, each joint's share of the whole excess)
        jx = (pdff["sq_joint"].mean(axis=0) - pd["sq_joint"].mean(axis=0)) / len(names)
        joint_share = {n: float(v) for n, v in zip(names, jx / np.sum(jx))} if np.sum(jx) > 0 else None
        joint_rms = {c: {n: float(v) for n, v in zip(names, np.sqrt(r["sq_joint"].mean(axis=0)))} for c, r in (("pd", pd), ("pd_ff", pdff))}
        # the kept feedforward's own rate (its Fourier series' derivative; before any online adaptation), per bin
        grid = (np.arange(args.bins * 50) + 0.5) / (args.bins * 50)
        ff_rate = np.array([np.mean(np.square(fourier_eval_np(ff, g)[1])) for g in grid]) / float(s.stride_time_s) ** 2
        ff_bin = np.sqrt(ff_rate.reshape(args.bins, 50).mean(axis=1))
        out["subjects"][s.subject_id] = {
            "physics_rate_rms": {"pd": pd["physics"], "pd_ff": pdff["physics"]},
            "tables_rate_rms": {"pd": pd["tables"], "pd_ff": pdff["tables"]},
            "feedforward_adapts": bool(env.feedforward_adapting.get(s.subject_id, True)),
            "bin_rate_rms": {"pd": np.sqrt(ms_pd).tolist(), "pd_ff": np.sqrt(ms_ff).tolist()},
            "bin_share": {"pd": sh_pd.tolist(), "pd_ff": sh_ff.tolist()},
            "excess_share": (excess / np.sum(excess)).tolist() if np.sum(excess) > 0 else None,
            "joint_rate_rms": joint_rms, "joint_excess_share": joint_share,
            "feedforward_own_rate_rms": {"all": float(np.sqrt(ff_rate.mean())), "bins": ff_bin.tolist()},
            "tables_rate_split": {c: rate_split(r, env.dt, float(s.stride_time_s), args.locked_max_hz) for c, r in (("pd", pd), ("pd_ff", pdff))},
        }
        print(f"{s.subject_id}: physics-rate RMS PD {pd['physics']:.0f}, PD + ff {pdff['physics']:.0f}; tables' "
              f"{pd['tables']:.0f} / {pdff['tables']:.0f} N*m/s")
        print("  per joint, PD / PD + ff rate (excess share): " + ", ".join(
            f"{n} {joint_rms['pd'][n]:.0f} / {joint_rms['pd_ff'][n]:.0f}" + (f" ({100 * joint_share[n]:+.0f} %)" if joint_share else "")
            for n in names))
        print(f"  the kept feedforward's own rate: {np.sqrt(ff_rate.mean()):.0f} N*m/s RMS")
        sp = out["subjects"][s.subject_id]["tables_rate_split"]
        print("  tables' rate, phase-locked / not: " + ", ".join(f"{c} {sp[c]['phase_locked']:.0f} / {sp[c]['not_locked']:.0f}" for c in sp))
        print("  tables' rate by band (Hz): " + "; ".join(c + " " + ", ".join(f"{b} {v:.0f}" for b, v in sp[c]["by_band_hz"].items()) for c in sp))
        print("  phase  | PD rate | PD+ff rate | excess share | ff's own rate")
        for b in range(args.bins):
            ex = out["subjects"][s.subject_id]["excess_share"]
            print(f"  {b / args.bins:.2f}-{(b + 1) / args.bins:.2f} | {np.sqrt(ms_pd[b]):7.0f} | {np.sqrt(ms_ff[b]):10.0f} | "
                  + (f"{100 * ex[b]:+6.1f} %" if ex else "-") + f" | {ff_bin[b]:6.0f}")
    out["elapsed_s"] = time.time() - t0
    write_text(pathlib.Path(args.out), json.dumps(json_safe(out), indent=1, allow_nan=False))
    print(f"wrote {args.out} in {out['elapsed_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
