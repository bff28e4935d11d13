"""How much of the tracking loss under a link-mass error a feedforward that knew the mass would win back.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/feedforward_mass_oracle.py [--subjects ID ...] [--seconds 20]

The robot's feedforward is learnt on the nominal link masses (it does not know the patient's mass error).
For each subject and link-mass scale this runs, with a zero residual on the MJX walker (one batched
rollout, ``gait_mjx.envs.feedforward.check_on_mjx``, scored after the ILC's transient):

* ``nominal_ff``: PD + the feedforward learnt on the nominal walker (what ``gait-mjx eval``'s pd_ff runs);
* ``own_ff``: PD + a feedforward learnt by the same ILC on that very mass-scaled walker (C twin iterations,
  the best of them on the MJX walker, as the env keeps one): an oracle that knows the mass error exactly.

The oracle's change against scale 1.0 is what any compensation of the mass error (an adaptive feedforward,
an integral term, a residual that infers the mass) could at best bring the change down to with these gains.
Writes experiments/results/feedforward_mass_oracle_<device>.json.
"""

from __future__ import annotations

import argparse
import datetime
import json
import pathlib
import sys
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

SCALES = (0.95, 1.0, 1.05)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", nargs="+", default=None, help="subject ids (default: the shipped default set)")
    ap.add_argument("--seconds", type=float, default=20.0, help="simulated seconds of each scored rollout")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results"))
    args = ap.parse_args(argv)

    import jax
    import numpy as np

    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.feedforward import check_on_mjx, keep_best_on_mjx, learn_feedforward
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.rollouts import eval_env_config
    from gait_mjx.training.config import rehab_env_config

    t0 = time.monotonic()
    subjects = load_references(default_reference_path(), args.subjects)
    cfg = eval_env_config(rehab_env_config())
    ctl = cfg.control
    env = WalkerEnv(cfg, subjects, SCALES)  # learns the nominal feedforward as training does
    twin = WalkerEnv(apply_overrides(cfg, ["control.feedforward_iterations=0"]), subjects, SCALES)
    reset = jax.jit(twin.reset_with_sys)
    starts = [reset(twin.combination_sys(c), jax.random.PRNGKey(0)) for c in range(env.n_combinations)]
    # the oracle: ILC on every mass-scaled walker, its candidates scored on that walker in MJX
    learnt = [(c, starts[c], learn_feedforward(twin, c, starts[c], ctl.feedforward_iterations, ctl.feedforward_harmonics,
                                              ctl.feedforward_gain, seconds=ctl.feedforward_window_s,
                                              transient_s=ctl.feedforward_transient_s))
              for c in range(env.n_combinations)]
    kept = keep_best_on_mjx(env, learnt, ctl.feedforward_check_s or ctl.feedforward_window_s, ctl.feedforward_transient_s)
    own = {c: res.coeffs for c, res in enumerate(kept)}
    own_err = {c: res.check_rmse_rad[res.best_iteration] for c, res in enumerate(kept)}
    # both controllers scored over args.seconds
    n = env.n_combinations
    nominal = [env.feedforward_coeffs[subjects[i].subject_id] for i, _ in env.combinations]
    score = check_on_mjx(env, list(range(n)) * 2, starts * 2, np.stack(nominal + [own[c] for c in range(n)]),
                         args.seconds, ctl.feedforward_transient_s)
    rows = []
    for c, (i, k) in enumerate(env.combinations):
        rows.append({"subject": subjects[i].subject_id, "mass_scale": k, "controller": "nominal_ff",
                     "hip_rmse_rad": float(score[c, 0]), "knee_rmse_rad": float(score[c, 1])})
        # the oracle as the env keeps it: its score in the rollout it was chosen in; the same feedforward
        # rerun in another batch (``rerun_*``) shows how far batch composition alone moves a gait
        rows.append({"subject": subjects[i].subject_id, "mass_scale": k, "controller": "own_ff",
                     "hip_rmse_rad": float(own_err[c][0]), "knee_rmse_rad": float(own_err[c][1]),
                     "rerun_hip_rmse_rad": float(score[n + c, 0]), "rerun_knee_rmse_rad": float(score[n + c, 1])})
    for r in rows:
        base = next(b for b in rows if b["subject"] == r["subject"] and b["mass_scale"] == 1.0 and b["controller"] == r["controller"])
        r["hip_change"] = r["hip_rmse_rad"] / base["hip_rmse_rad"] - 1.0
        r["knee_change"] = r["knee_rmse_rad"] / base["knee_rmse_rad"] - 1.0
        print(f"{r['subject']}  x{r['mass_scale']:.2f}  {r['controller']:10s}  hip {r['hip_rmse_rad']:.4f} ({100 * r['hip_change']:+.1f} %)"
              f"  knee {r['knee_rmse_rad']:.4f} ({100 * r['knee_change']:+.1f} %)"
              + (f"  rerun {r['rerun_hip_rmse_rad']:.4f} / {r['rerun_knee_rmse_rad']:.4f}" if "rerun_hip_rmse_rad" in r else ""), flush=True)
    worst = {name: {j: max(r[f"{j}_change"] for r in rows if r["controller"] == name and r["mass_scale"] != 1.0)
                    for j in ("hip", "knee")} for name in ("nominal_ff", "own_ff")}
    out = {"what": __doc__.splitlines()[0], "device": jax.devices()[0].device_kind, "backend": jax.default_backend(),
           "date": datetime.date.today().isoformat(), "seconds": args.seconds, "transient_s": ctl.feedforward_transient_s,
           "mass_scales": list(SCALES), "worst_change": worst, "rows": rows, "wall_s": time.monotonic() - t0}
    path = pathlib.Path(args.out) / f"feedforward_mass_oracle_{jax.default_backend()}.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    from gait_mjx.io_atomic import json_safe, write_text

    write_text(path, json.dumps(json_safe(out), indent=1))
    print("worst change:", json.dumps(worst), "->", path)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
