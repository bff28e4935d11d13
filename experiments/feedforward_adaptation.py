"""The kept feedforward with the online adaptation (``control.feedforward_adapt_per_cycle``) at each mass scale.

    .venv/bin/python experiments/feedforward_adaptation.py [--config cpu] [--gains 0,0.05,0.25,0.5]
        [--adapt-signals applied,undelayed] [--out FILE] [KEY=VALUE ...]

The env of ``gait-mjx train`` (its config's subjects x ``run.mass_scales``) learns each subject's
feedforward on the nominal walker as always; then, for each adaptation gain (fraction per stride, 0 = the
feedforward held fixed), PD + the kept feedforward with a zero residual runs ``control.feedforward_check_s``
on the MJX walker of every mass scale from the deterministic phase-0 reset, adapting online
(``gait_mjx.control.adaptation``), in one ``check_on_mjx`` rollout scored after ``feedforward_transient_s``.
``--adapt-signals``: what the adaptation learns from (``control.feedforward_signal`` of the adapting env only; the
ILC's feedforward is the config's either way): "applied" = the loop's (delayed) PD torque, "undelayed" = the PD on
the delay-aligned error (``gait_mjx.control.adaptation``); default: the config's.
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
    ap.add_argument("--adapt-signals", default=None, help="comma-separated control.feedforward_signal values for the adaptation")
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
    signals = args.adapt_signals.split(",") if args.adapt_signals else [ctl.feedforward_signal]
    runs = [(g, sig) for g in gains for sig in (signals if g > 0 else signals[:1])]  # gain 0 adapts nothing: once
    rows, timing = [], {}
    for g, sig in runs:
        ecfg = dataclasses.replace(cfg.env, control=dataclasses.replace(ctl, feedforward_adapt_per_cycle=g, feedforward_signal=sig))
        e = WalkerEnv(ecfg, env.subjects, env.mass_scales, feedforward=env.feedforward_coeffs)  # the same kept feedforward
        starts, coeffs = e.feedforward_start_states(range(e.n_combinations)), []
        for c, st in enumerate(starts):
            if e.uses_feedforward_adaptation:  # the env's reset starts the adaptation from the kept feedforward
                st.info["ff_adapt"] = e.combination_sys(c).ff_coeffs
            coeffs.append(np.asarray(e.combination_sys(c).ff_coeffs))
        t0 = time.monotonic()
        err = check_on_mjx(e, list(range(e.n_combinations)), starts, np.stack(coeffs), ctl.feedforward_check_s,
                           ctl.feedforward_transient_s)
        timing[f"{g}:{sig}"] = round(time.monotonic() - t0, 2)
        for (si, scale), (hip, knee) in zip(e.combinations, err):
            rows.append({"gain_per_cycle": g, "adapt_signal": sig if g > 0 else None, "subject": e.subjects[si].subject_id, "mass_scale": float(scale),
                         "hip_rmse_rad": float(hip), "knee_rmse_rad": float(knee)})
    change = {}
    for g, sig in runs:
        key = f"{g:g}" + (f":{sig}" if g > 0 else "")
        mine_all = [r for r in rows if r["gain_per_cycle"] == g and r["adapt_signal"] == (sig if g > 0 else None)]
        print(f"gain {key} per stride:")
        for sid in dict.fromkeys(r["subject"] for r in mine_all):
            mine = {r["mass_scale"]: r for r in mine_all if r["subject"] == sid}
            print(f"  {sid}: " + "  ".join(f"x{m:g} {r['hip_rmse_rad']:.4f} / {r['knee_rmse_rad']:.4f}" for m, r in mine.items()))
            nom = mine.get(1.0)
            if nom is None:
                continue
            change.setdefault(key, {})[sid] = {
                f"x{m:g}": {j: 100.0 * (r[f"{j}_rmse_rad"] / nom[f"{j}_rmse_rad"] - 1.0) for j in ("hip", "knee")}
                for m, r in mine.items() if m != 1.0}
        worst = {j: max(v[j] for c in change.get(key, {}).values() for v in c.values()) for j in ("hip", "knee")} if change.get(key) else {}
        if worst:
            print(f"  worst change against x1: hip {worst['hip']:+.1f} %, knee {worst['knee']:+.1f} %")
    doc = {"config": name, "overrides": list(args.set), "gains_per_cycle": gains, "adapt_signals": signals, "check_s": ctl.feedforward_check_s,
           "transient_s": ctl.feedforward_transient_s, "rollout_s": timing, "rows": rows, "change_pct_vs_nominal": change}
    write_results(doc, args.out, "feedforward_adaptation", device_kind())  # prints where
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
