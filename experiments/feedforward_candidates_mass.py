"""Every ILC iteration's feedforward of each training subject on its walker at each link-mass scale.

    .venv/bin/python experiments/feedforward_candidates_mass.py [--config cpu] [--out FILE] [KEY=VALUE ...]

The env of ``gait-mjx train`` (its config's subjects x ``run.mass_scales``) learns each subject's
feedforward on the nominal walker as always; then every candidate (iteration 0 = plain PD ... the last)
runs ``control.feedforward_check_s`` on the MJX walker of every mass scale from the deterministic phase-0
reset, with a zero residual, in one ``check_on_mjx`` rollout, scored after ``feedforward_transient_s``.
Shows how the kept feedforward's error moves with a mass error the robot does not know, and whether
another iteration would be less sensitive. Writes JSON (default
``experiments/results/feedforward_candidates_mass_<device>.json``).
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
    ap.add_argument("set", nargs="*", help="config overrides KEY=VALUE")
    args = ap.parse_args(argv)

    import numpy as np

    from gait_mjx.envs.feedforward import check_on_mjx

    name, cfg, env, per_combination = candidates_env(args.config, args.set)
    combos, starts, coeffs, tags = [], [], [], []
    for c, start, sid, scale, res in per_combination:
        for k, cand in enumerate(res.candidates):
            combos.append(c)
            starts.append(start)
            coeffs.append(cand)
            tags.append((sid, scale, k, int(res.best_iteration)))
    ctl = cfg.env.control
    t0 = time.monotonic()
    err = check_on_mjx(env, combos, starts, np.stack(coeffs), ctl.feedforward_check_s, ctl.feedforward_transient_s)
    rows = [{"subject": s, "mass_scale": m, "iteration": k, "kept": k == b,
             "hip_rmse_rad": float(e[0]), "knee_rmse_rad": float(e[1])} for (s, m, k, b), e in zip(tags, err)]
    kept_change = {}
    for sid in dict.fromkeys(t[0] for t in tags):
        kept = {r["mass_scale"]: r for r in rows if r["subject"] == sid and r["kept"]}
        nominal = kept.get(1.0)
        if nominal is None:
            continue
        kept_change[sid] = {f"x{m:g}": {j: 100.0 * (r[f"{j}_rmse_rad"] / nominal[f"{j}_rmse_rad"] - 1.0) for j in ("hip", "knee")}
                            for m, r in kept.items() if m != 1.0}
        print(sid, "kept iteration", next(r["iteration"] for r in rows if r["subject"] == sid and r["kept"]))
        for k in sorted({r["iteration"] for r in rows if r["subject"] == sid}):
            line = [r for r in rows if r["subject"] == sid and r["iteration"] == k]
            print(f"  iteration {k}: " + "  ".join(f"x{r['mass_scale']:g} {r['hip_rmse_rad']:.4f} / {r['knee_rmse_rad']:.4f}" for r in line))
    doc = {"config": name, "overrides": list(args.set), "check_s": ctl.feedforward_check_s, "transient_s": ctl.feedforward_transient_s,
           "rollout_s": time.monotonic() - t0, "rows": rows, "kept_change_pct": kept_change}
    write_results(doc, args.out, "feedforward_candidates_mass", device_kind())  # prints where
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
