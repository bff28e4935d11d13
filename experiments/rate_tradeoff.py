"""Where the torque rate goes as the feedforward tracks closer: every ILC iteration on the C twin, per joint.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/rate_tradeoff.py [--variant NAME=KEY=VALUE[;KEY=VALUE...] ...]
        [--subjects ID ...] [--seconds 20] [--out FILE]

For each variant of the named configs' env (``nominal``: as shipped; each ``--variant`` adds env overrides,
e.g. ``solver10=sim.iterations=10;sim.ls_iterations=20`` or ``soft=model.contact_timeconst_s=0.04``), the
feedforward is learnt as the env learns it (ILC on the C twin at the nominal mass, no MJX check: the C twin
scores every iteration here), and every iteration (0 = plain PD ... the last) runs ``--seconds`` of PD + that
feedforward with a zero residual on the MuJoCo C twin from the deterministic phase-0 reset: hip / knee RMSE
after 3 s, the torque-rate RMS of the applied torque (control-rate samples, as ``gait-mjx eval``) in all and
per joint, and for the kept (last-best) iteration the rate of its feedforward part and of its feedback part
(applied minus feedforward at the control step's phase). ``--filter-hz 30,15,8`` adds, for plain PD and the kept
iteration, the rate of the same applied torque after a causal first-order low-pass at each cutoff (offline, at
the control rate: would an actuator's or a command filter's bandwidth, the same for both controllers, put PD +
feedforward below plain PD's rate?).

Writes experiments/results/rate_tradeoff_<device>.json.
"""

from __future__ import annotations

import argparse
import datetime
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import device_kind, write_results  # noqa: E402

TRANSIENT_S = 3.0


def parse_variant(text: str) -> tuple[str, list[str]]:
    name, sep, rest = text.partition("=")
    overrides = [o for o in rest.split(";") if o]
    if not sep or not name or not overrides or any("=" not in o for o in overrides):
        raise SystemExit(f"--variant: expected NAME=KEY=VALUE[;KEY=VALUE...] (env keys, e.g. soft=model.contact_timeconst_s=0.04), got {text!r}")
    return name, overrides


def rate_rms(x, dt: float, axis=None) -> object:
    import numpy as np

    return np.sqrt(np.mean((np.diff(x, axis=0) / dt) ** 2, axis=axis))


def lowpass_first_order(x, dt: float, cutoff_hz: float):
    """Causal first-order low-pass of ``x`` [T, ...] sampled every ``dt`` s (y[0] = x[0])."""
    import numpy as np

    b = 1.0 - np.exp(-dt * 2.0 * np.pi * cutoff_hz)
    y = np.array(x, dtype=float)
    for n in range(1, len(y)):
        y[n] = y[n - 1] + b * (y[n] - y[n - 1])
    return y


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--variant", action="append", default=[], help="NAME=KEY=VALUE[;KEY=VALUE...] env overrides")
    ap.add_argument("--subjects", nargs="+", default=None, help="subject ids (default: the shipped default set)")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--filter-hz", default="", help="comma-separated cutoffs (Hz) of an offline first-order low-pass")
    ap.add_argument("--out", default=None)
    args = ap.parse_args(argv)
    try:
        cutoffs = [float(f) for f in args.filter_hz.split(",") if f.strip()]
    except ValueError:
        raise SystemExit(f"--filter-hz: expected comma-separated cutoffs in Hz, got {args.filter_hz!r}")
    if any(not (0 < f < float("inf")) for f in cutoffs):
        raise SystemExit(f"--filter-hz: cutoffs must be > 0 Hz, got {args.filter_hz!r}")

    import numpy as np

    from gait_mjx.config import apply_overrides
    from gait_mjx.data.fourier import fourier_eval_np
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.feedforward import rollout_pd_ff
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.config import rehab_env_config

    subjects = load_references(default_reference_path(), args.subjects)
    variants = [("nominal", [])] + [parse_variant(v) for v in args.variant]
    doc = {"started": datetime.datetime.now().isoformat(timespec="seconds"), "device": device_kind(),
           "seconds": args.seconds, "transient_s": TRANSIENT_S, "filter_hz": cutoffs, "variants": []}
    for name, overrides in variants:
        cfg = apply_overrides(rehab_env_config(), overrides + ["control.feedforward_check_s=0"])
        t0 = time.monotonic()
        env = WalkerEnv(cfg, subjects, (1.0,))
        starts = env.feedforward_start_states(range(len(subjects)))
        steps, skip = int(round(args.seconds / env.dt)), int(round(TRANSIENT_S / env.dt))
        rows = []
        for c, subj in enumerate(subjects):
            res = env.feedforward_results[subj.subject_id]
            iters = []
            for k, cand in enumerate(res.candidates):
                phases, tau, (hip, knee), ok = rollout_pd_ff(env, c, starts[c], None if k == 0 else cand, steps, skip)
                iters.append({"iteration": k, "hip_rmse_rad": hip, "knee_rmse_rad": knee, "stayed_up": ok,
                              "torque_rate_rms_nm_per_s": float(rate_rms(tau, env.dt)),
                              "torque_rate_rms_per_joint_nm_per_s": [float(x) for x in rate_rms(tau, env.dt, axis=0)]})
                if cutoffs and k in (0, res.best_iteration):
                    iters[-1]["filtered_torque_rate_rms_nm_per_s"] = {
                        f"{f:g}": float(rate_rms(lowpass_first_order(tau, env.dt, f), env.dt)) for f in cutoffs}
                if k == res.best_iteration and k > 0:
                    ff = np.stack([fourier_eval_np(cand, p)[0] for p in phases])
                    kept_split = {"feedforward_rate_per_joint_nm_per_s": [float(x) for x in rate_rms(ff, env.dt, axis=0)],
                                  "feedback_rate_per_joint_nm_per_s": [float(x) for x in rate_rms(tau - ff, env.dt, axis=0)]}
            pd_rate = iters[0]["torque_rate_rms_nm_per_s"]
            row = {"subject": subj.subject_id, "kept_iteration": int(res.best_iteration), "iterations": iters,
                   "iterations_below_pd_rate": [it["iteration"] for it in iters[1:] if it["torque_rate_rms_nm_per_s"] < pd_rate]}
            if res.best_iteration > 0:
                row["kept_split"] = kept_split
            rows.append(row)
            kept = iters[res.best_iteration]
            print(f"{name:10s} {subj.subject_id}: PD {iters[0]['hip_rmse_rad']:.4f}/{iters[0]['knee_rmse_rad']:.4f} {pd_rate:.0f} N*m/s; "
                  f"kept {res.best_iteration}: {kept['hip_rmse_rad']:.4f}/{kept['knee_rmse_rad']:.4f} {kept['torque_rate_rms_nm_per_s']:.0f}; "
                  f"iterations below PD's rate: {row['iterations_below_pd_rate']}", flush=True)
            if cutoffs:
                pf, kf = iters[0]["filtered_torque_rate_rms_nm_per_s"], kept.get("filtered_torque_rate_rms_nm_per_s", {})
                print("           filtered rate PD / kept: " + ", ".join(f"{f} Hz {pf[f]:.0f} / {kf.get(f, pf[f]):.0f}" for f in pf), flush=True)
        doc["variants"].append({"name": name, "overrides": overrides, "elapsed_s": round(time.monotonic() - t0, 1), "subjects": rows})
    doc["command"] = " ".join(["experiments/rate_tradeoff.py"] + (argv if argv is not None else sys.argv[1:]))
    write_results(doc, args.out, "rate_tradeoff", device_kind())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
