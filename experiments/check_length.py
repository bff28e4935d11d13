"""Which ILC iteration the MJX check keeps, for several check lengths (``control.feedforward_check_s``).

    .venv/bin/python experiments/check_length.py [--config gpu] [--seconds 10,13,15,20] [--out FILE] [KEY=VALUE ...]

The env of ``gait-mjx train`` learns each subject's feedforward (ILC on the C twin, then the MJX check at
the config's length); every ILC iteration of every subject is then checked again, on its nominal MJX walker
from the deterministic phase-0 start, for each length in ``--seconds`` (scored after
``feedforward_transient_s``), and the kept iteration compared with the config's. A shorter check halves a
rollout on the setup's critical path on a GPU host (``docs/training.md``, "Before the first epoch") if it
keeps the same feedforward. Writes JSON (default ``experiments/results/check_length_<device>.json``).
"""

from __future__ import annotations

import argparse
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import config_and_subjects, device_kind, write_results  # noqa: E402


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--config", default="gpu")
    ap.add_argument("--seconds", default="10,13,15,20", help="check lengths (s), comma-separated")
    ap.add_argument("--out", default=None)
    ap.add_argument("set", nargs="*", help="config overrides KEY=VALUE")
    args = ap.parse_args(argv)

    from gait_mjx.envs.feedforward import keep_best_on_mjx
    from gait_mjx.training.run import make_env

    name, cfg, subjects = config_and_subjects(args.config, args.set)
    env = make_env(cfg, subjects)
    if not env.uses_feedforward or cfg.env.control.feedforward_check_s <= 0:
        raise SystemExit(f"config {name!r}: no feedforward or no MJX check (control.feedforward_iterations, feedforward_check_s)")
    nominal = [env.nominal_combination(i) for i in range(len(env.subjects))]
    learnt = [(c, start, env.feedforward_results[s.subject_id])
              for c, start, s in zip(nominal, env.feedforward_start_states(nominal), env.subjects)]
    ctl = cfg.env.control
    rows = []
    for secs in [float(x) for x in args.seconds.split(",") if x.strip()]:
        for (c, _, res), kept in zip(learnt, keep_best_on_mjx(env, learnt, secs, ctl.feedforward_transient_s)):
            sid = env.subjects[env.combinations[c][0]].subject_id
            rows.append({"check_s": secs, "subject": sid, "kept_iteration": kept.best_iteration,
                         "config_kept_iteration": res.best_iteration, "same": kept.best_iteration == res.best_iteration,
                         "rmse_rad": [list(e) for e in kept.check_rmse_rad]})
            print(f"check {secs:g} s: {sid} keeps iteration {kept.best_iteration} "
                  f"(the config's {ctl.feedforward_check_s:g} s check: {res.best_iteration})")
    doc = {"config": name, "overrides": list(args.set), "config_check_s": ctl.feedforward_check_s,
           "transient_s": ctl.feedforward_transient_s, "rows": rows}
    write_results(doc, args.out, "check_length", device_kind())
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
