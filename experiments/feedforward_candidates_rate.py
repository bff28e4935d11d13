"""Every ILC iteration's feedforward of each subject on its walker: tracking against torque rate, beside plain PD.

    .venv/bin/python experiments/feedforward_candidates_rate.py [--config cpu] [--reference FILE] [--out FILE] [KEY=VALUE ...]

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

from experiments._common import candidates_env, device_kind, write_results  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="cpu")
    ap.add_argument("--out", default=None)
    ap.add_argument("--reference", default=None, help="reference file of the subjects (default: the shipped default)")
    ap.add_argument("set", nargs="*", help="config overrides KEY=VALUE")
    args = ap.parse_args(argv)

    import numpy as np

    from gait_mjx.envs.feedforward import check_rates_on_mjx

    name, cfg, env, per_combination = candidates_env(args.config, args.set, args.reference)
    combos, starts, coeffs, adapt, tags = [], [], [], [], []
    for c, start, sid, scale, res in per_combination:
        for k, cand in enumerate(res.candidates):
            combos.append(c), starts.append(start), coeffs.append(cand), adapt.append(1.0)
            tags.append((sid, scale, k, k == res.best_iteration and res.adapt))
        combos.append(c), starts.append(start), coeffs.append(res.candidates[0]), adapt.append(0.0)
        tags.append((sid, scale, "pd_held", not res.adapt))
    ctl = cfg.env.control
    t0 = time.monotonic()
    err, rate_c, rate_p, fell = check_rates_on_mjx(env, combos, starts, np.stack(coeffs), ctl.feedforward_check_s,
                                                   ctl.feedforward_transient_s, np.asarray(adapt, np.float32))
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
    doc = {"config": name, "overrides": list(args.set), "reference": args.reference, "check_s": ctl.feedforward_check_s,
           "transient_s": ctl.feedforward_transient_s, "rollout_s": time.monotonic() - t0, "rows": rows}
    write_results(doc, args.out, "feedforward_candidates_rate", device_kind())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
