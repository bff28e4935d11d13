"""The ILC held, on the C twin, at any setting, and phase-weighted: which feedforward is smoother than plain PD?

    .venv/bin/python experiments/feedforward_phase_weighted.py [--reference FILE] [--subjects ID ...]
        [--windows BEFORE,AFTER,DEPTH ...] [--iterations 16] [--seconds 23] [--transient-s 3] [--workers 2]
        [--set KEY=VALUE ...] [--out experiments/results/feedforward_phase_weighted_cpu.json]

At a gait trainer's slower speeds PD + feedforward is rougher than plain PD for most training subjects (docs/envs.md,
"Slow walking"), and the excess torque rate is phase-locked, most of it in the 0.1 of the stride after each foot's
touchdown. This asks whether an ILC that does not learn there (the PD alone carries the loading response, as in
plain PD) keeps the tracking and loses the excess.

On the MuJoCo C twin of the named configs' rig (``rehab_env_config``, mass x1), per subject of ``--reference``, from
the ILC's start (the twin's phase-0 reset), zero residual, every feedforward *held* (no online adaptation, no MJX
check: the same for every variant, so they compare like with like):

* plain PD;
* ``ilc``: the named configs' ILC (``control.feedforward_*``: signal, lead, harmonics, gain, iterations, window),
  ``tau_ff <- tau_ff + gain * fourier_fit(signal - tau_ff)``, the iteration with the lowest hip + knee RMSE kept,
  as ``gait_mjx.envs.feedforward.learn_feedforward`` does with its default "torque" lead shift;
* per ``--windows BEFORE,AFTER,DEPTH``: the same ILC with the learning signal (the torque less the feedforward at
  its learning phase, i.e. the PD's part) multiplied by w(phase) = 1 - DEPTH * a raised-cosine bump from BEFORE
  (stride fraction) before to AFTER after each foot's touchdown, the touchdowns measured on the plain-PD rollout
  (the circular mean phase of each foot's first contact after >= 0.2 s in the air). At its fixed point the weighted PD
  torque has no component in the feedforward's harmonics; in the window the PD is left alone.

With ``--set control.feedforward_harmonics=H`` (any ``control.feedforward_*`` key) it compares the ILC at another
setting, like with like (docs/envs.md "How many harmonics the feedforward needs": 8, 12, 16, 24). The ILC here
moves the whole torque with its lead (``control.feedforward_lead_shifts=torque``, the named configs'); with
``error`` it would differ from ``learn_feedforward``.

Scored over ``--seconds`` after ``--transient-s``: hip / knee RMSE (rad) and the torque-rate RMS of the applied
torque (N*m/s, all actuated joints, sampled at the control rate: the tables'). A diagnostic, not a setting; writes JSON.
"""

from __future__ import annotations

import argparse
import json
import multiprocessing as mp
import pathlib
import sys
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from experiments._common import c_twin_record, score_pd_ff, sphere_contacts, sphere_geoms  # noqa: E402

AIRBORNE_S = 0.2  # a touchdown: the first contact after at least this long without one
CONTACT_N = 1.0  # a foot is in contact above this normal force (N)


def force_by_foot(walker, geoms) -> dict[str, float]:
    """The normal contact force on each foot ("r", "l"; N) of a C-twin walker now: its heel and toe spheres'
    (``_common.sphere_contacts`` on ``geoms``, ``_common.sphere_geoms``: heel_r, toe_r, heel_l, toe_l)."""
    _, fz, _ = sphere_contacts(walker.model, walker.data, geoms)
    return {"r": float(fz[0] + fz[1]), "l": float(fz[2] + fz[3])}


def touchdown_phases(force: np.ndarray, phase: np.ndarray, dt: float, skip: int) -> tuple[float, np.ndarray]:
    """(circular mean phase, all phases) of the touchdowns in a foot's force record ``force`` [N] after ``skip``: the
    first contact (force > ``CONTACT_N``) after at least ``AIRBORNE_S`` without one: where the loading starts. Not the
    evaluation's debounced strikes (``metrics.find_strikes``): for the ten walkers of ``feedforward_harmonics/`` they
    agree but for 2014019 at 0.65 x's right foot, where the debouncing puts the strike ~65 ms later (phase 0.097
    against 0.057)."""
    on = np.flatnonzero((force[1:] > CONTACT_N) & (force[:-1] <= CONTACT_N)) + 1
    air = int(round(AIRBORNE_S / dt))
    on = [i for i in on if i > skip and np.all(force[max(0, i - air):i] <= CONTACT_N)]
    ph = phase[on]
    return float(np.angle(np.mean(np.exp(2j * np.pi * ph))) / (2 * np.pi) % 1.0), ph


def phase_weight(phase: np.ndarray, touchdowns, before: float, after: float, depth: float) -> np.ndarray:
    """w(phase) in [0, 1]: 1 less ``depth`` times a raised-cosine bump over [touchdown - before, touchdown + after]
    (stride fractions) for every touchdown phase."""
    phase = np.asarray(phase, np.float64)
    w = np.ones_like(phase)
    for td in touchdowns:
        d = (phase - td + 0.5) % 1.0 - 0.5  # signed distance from the touchdown, in [-0.5, 0.5)
        inside = (d > -before) & (d < after)
        x = np.where(inside, (d + before) / (before + after), 0.0)
        w = w - depth * np.where(inside, 0.5 - 0.5 * np.cos(2.0 * np.pi * x), 0.0)
    return np.clip(w, 0.0, 1.0)


def weighted_ilc(env, combination: int, start, weight, iterations: int) -> tuple[np.ndarray, int, list]:
    """The named configs' ILC (held) with its learning signal times ``weight(phase)`` (None: unweighted): (kept
    feedforward [n_act, 2H+1], its iteration, every iteration's (hip, knee) RMSE on the twin)."""
    from gait_mjx.data.fourier import design_matrix, fit_fourier
    from gait_mjx.envs.feedforward import rollout_pd_ff

    c = env.config.control
    h = c.feedforward_harmonics
    ff = np.zeros((env.action_size, 2 * h + 1))
    steps, skip = int(round(c.feedforward_window_s / env.dt)), int(round(c.feedforward_transient_s / env.dt))
    history, candidates = [], []
    for it in range(iterations + 1):
        phases, taus, err, ok = rollout_pd_ff(env, combination, start, ff, steps, skip, c.feedforward_signal, c.feedforward_lead_s)
        history.append(err)
        candidates.append(ff.copy())
        if it < iterations and ok:
            signal = taus - design_matrix(phases, h) @ ff.T  # the PD's part at the learning phase
            if weight is not None:
                signal = signal * weight(phases)[:, None]
            ff = ff + c.feedforward_gain * fit_fourier(phases, signal, h)
    best = int(np.argmin([sum(e) for e in history]))
    return candidates[best], best, history


def subject_rows(job) -> tuple[str, dict]:
    reference, sid, windows, iterations, seconds, transient_s, sets = job
    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.config import rehab_env_config

    base = apply_overrides(rehab_env_config(), sets)
    # an env without its own ILC (it runs here, on the same control.feedforward_* settings), whose C twin takes any feedforward
    cfg = apply_overrides(base, ["control.feedforward_iterations=0", "control.feedforward_adapt_per_cycle=0"])
    env = WalkerEnv(cfg, load_references(reference, [sid]), mass_scales=(1.0,))
    comb = env.nominal_combination(0)
    start = env.feedforward_start_states([comb])[0]
    geoms = sphere_geoms(env.mj_models[comb])
    rec = c_twin_record(env, comb, start, None, 10.0, lambda w: force_by_foot(w, geoms))
    skip = int(round(transient_s / env.physics_dt))
    tds = {side: touchdown_phases(np.array([s[side] for s in rec["samples"]]), rec["phase"], env.physics_dt, skip)[0] for side in ("r", "l")}
    row = {"touchdown_phase": tds, "pd": score_pd_ff(env, comb, start, None, seconds, transient_s)}
    for name, win in [("ilc", None)] + [(f"w{b:g}_{a:g}_{d:g}", (b, a, d)) for b, a, d in windows]:
        weight = None if win is None else (lambda p, w=win: phase_weight(p, tds.values(), *w))
        ff, best, history = weighted_ilc(env, comb, start, weight, iterations)
        row[name] = {**score_pd_ff(env, comb, start, ff, seconds, transient_s), "kept_iteration": best,
                     "window": None if win is None else dict(zip(("before", "after", "depth"), win)),
                     "learning_rmse_rad": history}
    return sid, row


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--reference", default=None, help="reference file of the subjects (default: the shipped default)")
    ap.add_argument("--subjects", nargs="+", default=None, help="subject ids (default: all of the file)")
    ap.add_argument("--windows", nargs="*", default=[], metavar="BEFORE,AFTER,DEPTH",
                    help="phase-weighted ILC variants beside the unweighted one (default: none)")
    ap.add_argument("--iterations", type=int, default=None, help="ILC iterations (default: control.feedforward_iterations)")
    ap.add_argument("--seconds", type=float, default=23.0)
    ap.add_argument("--transient-s", type=float, default=3.0)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="env config override")
    ap.add_argument("--out", default=str(ROOT / "experiments/results/feedforward_phase_weighted_cpu.json"))
    args = ap.parse_args(argv)
    windows = []
    for w in args.windows:
        try:
            b, a, d = (float(x) for x in w.split(","))
        except ValueError:
            raise SystemExit(f"--windows {w!r}: expected BEFORE,AFTER,DEPTH (three numbers)")
        if not (0 <= b < 0.5 and 0 < a < 0.5 and 0 < d <= 1):
            raise SystemExit(f"--windows {w!r}: expected 0 <= BEFORE < 0.5, 0 < AFTER < 0.5 (stride fractions), 0 < DEPTH <= 1")
        windows.append((b, a, d))
    if not (args.seconds > args.transient_s >= 0):
        raise SystemExit("--seconds must be > --transient-s >= 0")

    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.io_atomic import json_safe, write_text
    from gait_mjx.training.config import rehab_env_config

    reference = args.reference or str(default_reference_path())
    sids = [s.subject_id for s in load_references(reference, args.subjects)]
    iterations = (args.iterations if args.iterations is not None
                  else apply_overrides(rehab_env_config(), args.set).control.feedforward_iterations)
    t0 = time.time()
    jobs = [(reference, s, windows, iterations, args.seconds, args.transient_s, args.set) for s in sids]
    with mp.get_context("spawn").Pool(max(1, min(args.workers, len(jobs)))) as pool:
        rows = dict(pool.map(subject_rows, jobs))
    variants = ["pd", "ilc"] + [f"w{b:g}_{a:g}_{d:g}" for b, a, d in windows]
    summary = {}
    for v in variants[1:]:
        smoother = [s for s in sids if rows[s][v]["torque_rate_rms_nm_per_s"] < rows[s]["pd"]["torque_rate_rms_nm_per_s"]]
        summary[v] = {"smoother_than_pd": len(smoother), "of": len(sids), "subjects_smoother": smoother}
    for s in sids:
        print(f"{s}: touchdowns at phase {rows[s]['touchdown_phase']['r']:.3f} (r), {rows[s]['touchdown_phase']['l']:.3f} (l)")
        for v in variants:
            r = rows[s][v]
            print(f"  {v:16s} hip {r['hip_rmse_rad']:.4f} knee {r['knee_rmse_rad']:.4f} rad, rate {r['torque_rate_rms_nm_per_s']:5.0f} N*m/s"
                  + (f", iteration {r['kept_iteration']}" if "kept_iteration" in r else "") + ("" if r["stayed_up"] else ", FELL"))
    for v, x in summary.items():
        print(f"{v}: smoother than plain PD for {x['smoother_than_pd']} of {x['of']}")
    doc = {"command": " ".join(["python", "experiments/feedforward_phase_weighted.py"] + (argv if argv is not None else sys.argv[1:])),
           "reference": reference, "iterations": iterations, "seconds": args.seconds, "transient_s": args.transient_s,
           "overrides": args.set, "subjects": rows, "summary": summary, "elapsed_s": time.time() - t0}
    write_text(pathlib.Path(args.out), json.dumps(json_safe(doc), indent=1, allow_nan=False))
    print(f"wrote {args.out} in {doc['elapsed_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
