"""The kept feedforward with the online adaptation (``control.feedforward_adapt_per_cycle``) at each mass scale.

    .venv/bin/python experiments/feedforward_adaptation.py [--config cpu] [--gains 0,0.05,0.25,0.5] [--out FILE] [KEY=VALUE ...]

The env of ``gait-mjx train`` (its config's subjects x ``run.mass_scales``) learns each subject's
feedforward on the nominal walker as always; then, for each adaptation gain (fraction per stride, 0 = the
feedforward held fixed), PD + the kept feedforward with a zero residual runs ``control.feedforward_check_s``
on the MJX walker of every mass scale from the deterministic phase-0 reset, adapting online
(``gait_mjx.control.adaptation``), in one ``check_on_mjx`` rollout scored after ``feedforward_transient_s``.
Shows whether feedback-error learning removes what a mass error the robot does not know costs. Writes JSON
(default ``experiments/results/feedforward_adaptation_<device>.json``).
"""

from __future__ import annotations

import argparse
import dataclasses
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import config_and_subjects, device_kind, write_results  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="cpu")
    ap.add_argument("--gains", default="0,0.05,0.25,0.5", help="adaptation gains per stride, comma-separated")
    ap.add_argument("--out", default=None)
    ap.add_argument("set", nargs="*", help="config overrides KEY=VALUE")
    args = ap.parse_args(argv)

    import numpy as np

    from gait_mjx.envs.feedforward import check_on_mjx
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.run import make_env

    gains = [float(g) for g in args.gains.split(",") if g.strip()]
    name, cfg, subjects = config_and_subjects(args.config, args.set)
    env = make_env(cfg, subjects)
    if not env.uses_feedforward:
        raise SystemExit(f"config {name!r}: control.feedforward_iterations = 0, there is no feedforward to adapt")
    ctl = cfg.env.control
    rows, timing = [], {}
    for g in gains:
        ecfg = dataclasses.replace(cfg.env, control=dataclasses.replace(ctl, feedforward_adapt_per_cycle=g))
        e = WalkerEnv(ecfg, env.subjects, env.mass_scales, feedforward=env.feedforward_coeffs)  # the same kept feedforward
        starts, coeffs = e.feedforward_start_states(range(e.n_combinations)), []
        for c, st in enumerate(starts):
            if e.uses_feedforward_adaptation:  # the env's reset starts the adaptation from the kept feedforward
                st.info["ff_adapt"] = e.combination_sys(c).ff_coeffs
            coeffs.append(np.asarray(e.combination_sys(c).ff_coeffs))
        t0 = time.monotonic()
        err = check_on_mjx(e, list(range(e.n_combinations)), starts, np.stack(coeffs), ctl.feedforward_check_s,
                           ctl.feedforward_transient_s)
        timing[str(g)] = round(time.monotonic() - t0, 2)
        for (si, scale), (hip, knee) in zip(e.combinations, err):
            rows.append({"gain_per_cycle": g, "subject": e.subjects[si].subject_id, "mass_scale": float(scale),
                         "hip_rmse_rad": float(hip), "knee_rmse_rad": float(knee)})
    change = {}
    for g in gains:
        for sid in dict.fromkeys(r["subject"] for r in rows):
            mine = {r["mass_scale"]: r for r in rows if r["gain_per_cycle"] == g and r["subject"] == sid}
            nom = mine.get(1.0)
            if nom is None:
                continue
            change.setdefault(str(g), {})[sid] = {
                f"x{m:g}": {j: 100.0 * (r[f"{j}_rmse_rad"] / nom[f"{j}_rmse_rad"] - 1.0) for j in ("hip", "knee")}
                for m, r in mine.items() if m != 1.0}
    for g in gains:
        print(f"gain {g:g} per stride:")
        for sid in dict.fromkeys(r["subject"] for r in rows):
            line = [r for r in rows if r["gain_per_cycle"] == g and r["subject"] == sid]
            print(f"  {sid}: " + "  ".join(f"x{r['mass_scale']:g} {r['hip_rmse_rad']:.4f} / {r['knee_rmse_rad']:.4f}" for r in line))
    doc = {"config": name, "overrides": list(args.set), "gains_per_cycle": gains, "check_s": ctl.feedforward_check_s,
           "transient_s": ctl.feedforward_transient_s, "rollout_s": timing, "rows": rows, "change_pct_vs_nominal": change}
    write_results(doc, args.out, "feedforward_adaptation", device_kind())  # prints where
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
