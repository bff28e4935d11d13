"""Which feedforward (ILC) setting: PD + feedforward with no residual, per subject, tracking against smoothness.

    JAX_PLATFORMS=cpu .venv/bin/python experiments/feedforward_choice.py [--subjects ID ...] [--seconds 12]
        [--derivative-weights 0,0.0013,0.005,0.025,0.076]
        [--set control.KEY=VALUE ...] [--settings H:GAIN:ITERATIONS:WINDOW_S:TRANSIENT_S[:SIGNAL[:LEAD_S]] ...] [--tag NAME]

For each setting (harmonics, ILC gain, iterations, learning window / transient) the feedforward is learnt
as the env learns it (``WalkerEnv`` with those ``env.control.feedforward_*`` keys, the named configs' rig,
the evaluation's deterministic phase-0 reset), then the MuJoCo C twin runs PD + feedforward with a zero
residual for ``--seconds`` and reports hip / knee RMSE (rad, after 2 s) and the torque-rate RMS (N*m/s, of
the applied torque sampled at the control rate, as ``gait-mjx eval`` computes it), beside plain PD.
Writes experiments/results/feedforward_choice_<device>.json. ``--derivative-weights``: instead of the settings
above, the named configs' setting with each smoothing weight of the ILC's fit (``fit_fourier``'s
``derivative_weight``, phase^2: a charge on the feedforward's own rate), written to
feedforward_choice_smoothing_<device>.json. ``--set``: overrides of the env config (the rig's sensing delay and
gains, say) for plain PD and every setting; ``--settings``: the settings to learn instead of ``SETTINGS``
(``SIGNAL``: ``control.feedforward_signal``, ``LEAD_S``: ``control.feedforward_lead_s``); ``--tag NAME`` writes
feedforward_choice_NAME_<device>.json.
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

from experiments._common import score_pd_ff  # noqa: E402

SETTINGS = (  # (harmonics, gain, iterations, window_s, transient_s)
    (10, 0.5, 6, 5.0, 2.0),  # the named configs' setting before this measurement
    (6, 0.5, 6, 5.0, 2.0),
    (4, 0.5, 6, 5.0, 2.0),
    (4, 0.25, 8, 10.0, 3.0),
    (3, 0.25, 8, 10.0, 3.0),
    (2, 0.25, 8, 10.0, 3.0),
)


def parse_setting(text: str, ap: argparse.ArgumentParser) -> tuple:
    """``H:GAIN:ITERATIONS:WINDOW_S:TRANSIENT_S[:SIGNAL[:LEAD_S]]`` -> (int, float, int, float, float[, str[, float]])."""
    parts = text.split(":")
    try:
        if not 5 <= len(parts) <= 7:
            raise ValueError
        out = (int(parts[0]), float(parts[1]), int(parts[2]), float(parts[3]), float(parts[4]))
        return out + tuple(parts[5:6]) + tuple(float(x) for x in parts[6:7])
    except ValueError:
        ap.error(f"--settings {text!r}: expected H:GAIN:ITERATIONS:WINDOW_S:TRANSIENT_S[:SIGNAL[:LEAD_S]], e.g. 8:0.25:16:10:3:undelayed:0")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", nargs="+", default=None, help="subject ids (default: the shipped default set)")
    ap.add_argument("--seconds", type=float, default=12.0, help="simulated seconds of each check rollout")
    ap.add_argument("--derivative-weights", default=None,
                    help="comma-separated smoothing weights of the ILC's fit, on the named configs' setting")
    ap.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                    help="env config override for every rollout (repeatable), e.g. control.sensing_delay_steps=1")
    ap.add_argument("--settings", nargs="+", default=None, metavar="H:GAIN:IT:WINDOW_S:TRANSIENT_S[:SIGNAL[:LEAD_S]]",
                    help="ILC settings to learn (default: the built-in SETTINGS)")
    ap.add_argument("--tag", default=None, help="results file feedforward_choice_<tag>_<device>.json")
    ap.add_argument("--out", default=str(ROOT / "experiments" / "results"))
    args = ap.parse_args(argv)
    settings = SETTINGS if args.settings is None else [parse_setting(x, ap) for x in args.settings]
    weights = None
    if args.derivative_weights is not None:
        try:
            weights = [float(w) for w in args.derivative_weights.split(",")]
        except ValueError:
            ap.error(f"--derivative-weights: expected comma-separated numbers, got {args.derivative_weights!r}")

    import jax

    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.rollouts import eval_env_config
    from gait_mjx.training.config import rehab_env_config

    subjects = load_references(default_reference_path(), args.subjects)
    base = apply_overrides(eval_env_config(rehab_env_config()), args.overrides)
    plain = WalkerEnv(apply_overrides(base, ["control.feedforward_iterations=0"]), subjects, (1.0,))
    starts = plain.feedforward_start_states(range(len(subjects)), twin=plain)  # the evaluation's phase-0 reset
    rows = []
    for c, s in enumerate(subjects):
        rows.append({"subject": s.subject_id, "controller": "pd", **score_pd_ff(plain, c, starts[c], None, args.seconds)})
        print(json.dumps(rows[-1]), flush=True)
    if weights is not None:
        from gait_mjx.envs.feedforward import learn_feedforward

        ctl = base.control
        for w in weights:
            for c, s in enumerate(subjects):
                t0 = time.monotonic()
                res = learn_feedforward(plain, c, starts[c], ctl.feedforward_iterations, ctl.feedforward_harmonics,
                                        ctl.feedforward_gain, seconds=ctl.feedforward_window_s,
                                        transient_s=ctl.feedforward_transient_s, derivative_weight=w)
                rows.append({"subject": s.subject_id, "controller": "pd_ff", "derivative_weight": w,
                             "best_iteration_c_twin": res.best_iteration, "learn_s": time.monotonic() - t0,
                             **score_pd_ff(plain, c, starts[c], res.coeffs, args.seconds)})
                print(json.dumps(rows[-1]), flush=True)
    for h, g, it, win, tr, *more in settings if weights is None else []:
        keys = [f"control.feedforward_harmonics={h}", f"control.feedforward_gain={g}",
                f"control.feedforward_iterations={it}", f"control.feedforward_window_s={win}",
                f"control.feedforward_transient_s={tr}"]
        signal, lead = (list(more) + [base.control.feedforward_signal, base.control.feedforward_lead_s][len(more):])[:2]
        keys += [f"control.feedforward_signal={signal}", f"control.feedforward_lead_s={lead}"]
        t0 = time.monotonic()
        env = WalkerEnv(apply_overrides(base, keys), subjects, (1.0,))
        learn_s = time.monotonic() - t0
        for c, s in enumerate(subjects):
            ff = env.feedforward_coeffs[s.subject_id]
            res = env.feedforward_results[s.subject_id]
            rows.append({"subject": s.subject_id, "controller": "pd_ff", "harmonics": h, "gain": g, "iterations": it,
                         "window_s": win, "transient_s": tr, "signal": signal, "lead_s": lead,
                         "best_iteration": res.best_iteration, "check_rmse_rad": res.check_rmse_rad,
                         "learn_s_all_subjects": learn_s, **score_pd_ff(plain, c, starts[c], ff, args.seconds)})
            print(json.dumps(rows[-1]), flush=True)
    dev = jax.devices()[0]
    slug = (getattr(dev, "device_kind", "") or dev.platform).lower().replace(" ", "_")
    stem = "feedforward_choice" if weights is None else "feedforward_choice_smoothing"
    if args.tag:
        stem += f"_{args.tag}"
    out = pathlib.Path(args.out) / f"{stem}_{'cpu' if dev.platform == 'cpu' else slug}.json"
    out.parent.mkdir(parents=True, exist_ok=True)
    from gait_mjx.io_atomic import write_text

    write_text(out, json.dumps({
        "what": "PD + feedforward (no residual) per ILC setting on the MuJoCo C twin, against plain PD",
        "date_utc": datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        "check_seconds": args.seconds, "overrides": args.overrides, "rows": rows,
        **({"settings": [list(x) for x in settings]} if weights is None else {
            "derivative_weights": weights, "setting": {k: getattr(base.control, f"feedforward_{k}") for k in
                                                        ("harmonics", "gain", "iterations", "window_s", "transient_s")},
            "note": "the kept iteration is the C twin's best (learn_feedforward), not the MJX check's"})}, indent=1))
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
