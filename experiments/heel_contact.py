"""Where the stance foot meets the belt: contact chatter of the heel and toe, and the torque rate around it.

    python experiments/heel_contact.py [--subjects ID ...] [--reference FILE] [--seconds 20] [--transient-s 3]
        [--bins 20] [--window-s 0.01] [--mjx] [--set KEY=VALUE ...] [--out experiments/results/heel_contact_cpu.json]

On the MuJoCo C twin of the named configs' rig (``rehab_env_config``, mass x1), each subject's ILC feedforward as the
env keeps it (learnt and checked as ``make train`` does, adapting online as the config says), from the ILC's start:
plain PD and PD + ff, zero residual, as ``experiments/torque_rate_by_phase.py``. At every physics step, for each
contact sphere (heel and toe of each foot), whether it touches the floor and its normal force. Per controller:

* ``switches_per_stride``: how often each sphere makes or breaks contact per stride. A foot that lands once and
  leaves once switches 2 times per sphere; more is the sphere bouncing on the belt (contact chatter).
* ``rate_share_near_switches``: the share of the physics-rate torque rate's mean square (all actuated joints) that
  falls within ``--window-s`` of a switch of any sphere, and ``time_share_near_switches``, the share of the time
  those steps take: where the first is much larger than the second, the roughness is at the contact's chatter.
* per phase bin (0 = the env's phase 0): each sphere's contact fraction and mean normal force, and each knee's
  torque-rate RMS.
* the tables' torque rate (each control step's last physics step, differenced at the control rate) and the
  physics-rate one, as in ``gait-mjx eval``.
* ``compression``: per sphere, how far the soft contact lets it into the floor, the sole's compression: the peak
  normal force and the deepest penetration, the mean force and penetration while touching, and their ratio (a
  secant stiffness, N/mm), to set a contact's compliance (``model.contact_timeconst_s``) beside a shod heel's.

With ``--mjx``, also on the MJX walker (the evaluation's engine): the env's own step from its deterministic phase-0
reset, zero residual, plain PD (the feedforward zeroed and held) and PD + ff, each sphere's contact read from its
centre's height (below its radius: touching, as the sphere-plane contact has no margin) at the control rate, which
undercounts a bounce faster than half that rate; its tables' torque rate beside it (``mjx`` per controller).

A diagnostic for docs/envs.md ("The stance heel on the belt"), not a setting.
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

from experiments._common import SPHERES, c_twin_record, nominal_starts, sphere_contacts, sphere_geoms  # noqa: E402, F401  (sphere_contacts: this script's API too)


def switches_per_stride(on: np.ndarray, dt: float, stride_time_s: float) -> np.ndarray:
    """Contact changes (made or broken) of each column of ``on`` [T, P] (bool, one row per step of ``dt`` s) per
    stride of ``stride_time_s``."""
    on = np.asarray(on, bool)
    if on.shape[0] < 2:
        raise ValueError(f"switches_per_stride: need at least 2 steps, got {on.shape[0]}")
    changes = np.sum(on[1:] != on[:-1], axis=0)
    return changes / ((on.shape[0] - 1) * dt / stride_time_s)


def near_switches(on: np.ndarray, window_steps: int) -> np.ndarray:
    """[T] bool: steps within ``window_steps`` of a contact change of any column of ``on`` [T, P] (a change between
    steps t - 1 and t counts at t)."""
    on = np.asarray(on, bool)
    at = np.zeros(on.shape[0], bool)
    at[1:] = np.any(on[1:] != on[:-1], axis=1)
    if window_steps <= 0:
        return at
    kernel = np.ones(2 * window_steps + 1)
    return np.convolve(at.astype(float), kernel, mode="same") > 0


def rollout(env, combination: int, start, ff, seconds: float, transient_s: float) -> dict:
    """One C-twin rollout of the env's law with feedforward ``ff`` (None: plain PD), zero residual: per physics step
    after ``transient_s`` the phase, the applied torques, and each sphere's contact and normal force."""
    geoms = sphere_geoms(env.mj_models[combination])
    r = c_twin_record(env, combination, start, ff, seconds, sample=lambda w: sphere_contacts(w.model, w.data, geoms))
    skip, skip_c = int(round(transient_s / env.physics_dt)), int(round(transient_s / env.dt))
    lastc = r["last"][skip_c:]
    on, fz, depth = (np.asarray([x[k] for x in r["samples"]])[skip:] for k in range(3))
    return {"phase": r["phase"][skip:], "tau": r["tau"][skip:], "on": on, "fz": fz, "depth": depth,
            "stride_time_s": r["stride_time_s"],
            "tables": float(np.sqrt(np.mean(np.square(np.diff(lastc, axis=0) / env.dt))))}


def spheres_touching(centre_z_m: np.ndarray, radius_m: float) -> np.ndarray:
    """[..., P] bool: the contact spheres whose centre height ``centre_z_m`` [..., P] (m) is below their radius, i.e.
    that penetrate the floor plane (the walker's sphere-plane contacts have no margin)."""
    return np.asarray(centre_z_m) < radius_m


def mjx_runner(env, seconds: float):
    """A jitted function of a ``WalkerSys`` of ``env``: the MJX walker from the env's reset (deterministic when the
    env's reset config is), zero residual, ``seconds`` of control steps; the contact spheres' centre heights [T, P]
    (m, ``SPHERES`` order) and the applied torques [T, n_act] after every control step."""
    import jax
    import jax.numpy as jnp

    sites = jnp.asarray(env.layout.contact_sites)
    steps = int(round(seconds / env.dt))

    @jax.jit
    def run(sys):
        def body(st, _):
            st = env.step_with_sys(sys, st, jnp.zeros(env.action_size))
            d = st.pipeline_state
            return st, (d.site_xpos[sites, 2], d.ctrl)

        return jax.lax.scan(body, env.reset_with_sys(sys, jax.random.PRNGKey(0)), None, length=steps)[1]

    return run


def mjx_rollout(env, runner, sys, transient_s: float) -> dict:
    """``runner`` (``mjx_runner``'s) on ``sys``: each sphere's contact at every control step after ``transient_s``
    ([T, P] bool) and the tables' torque-rate RMS (N*m/s)."""
    z, ctrl = (np.asarray(x, np.float64) for x in runner(sys))
    skip = int(round(transient_s / env.dt))
    return {"on": spheres_touching(z[skip:], float(env.config.model.contact_radius_m)),
            "tables": float(np.sqrt(np.mean(np.square(np.diff(ctrl[skip:], axis=0) / env.dt))))}


def sole_compression(on: np.ndarray, fz: np.ndarray, depth: np.ndarray) -> dict:
    """Per sphere, from per-step contact ``on`` [T, P], normal force ``fz`` [T, P] (N) and penetration ``depth`` [T, P]
    (m): the peak force and the deepest penetration (mm), and the mean force and penetration while touching; with
    their ratio, the contact's secant stiffness at the mean load (N/mm), beside what a shod heel gives."""
    out = {}
    for p, name in enumerate(SPHERES):
        sel = np.asarray(on[:, p], bool)
        if not np.any(sel):
            out[name] = None
            continue
        f_mean, d_mean = float(fz[sel, p].mean()), 1e3 * float(depth[sel, p].mean())
        out[name] = {"peak_force_n": float(fz[:, p].max()), "max_depth_mm": 1e3 * float(depth[:, p].max()),
                     "mean_force_n": f_mean, "mean_depth_mm": d_mean,
                     "stiffness_n_per_mm": f_mean / d_mean if d_mean > 0 else None}
    return out


def summarise(r: dict, dt: float, bins: int, window_s: float, knees: tuple[int, int]) -> dict:
    """The module docstring's numbers of one rollout ``r`` (``rollout``'s), physics step ``dt`` s."""
    sq_joint = np.square(np.diff(r["tau"], axis=0) / dt)  # [T-1, n_act]: the step into each step
    sq = sq_joint.mean(axis=1)
    on, fz, phase = r["on"][1:], r["fz"][1:], r["phase"][1:]
    near = near_switches(r["on"], int(round(window_s / dt)))[1:]
    b = np.minimum((phase * bins).astype(int), bins - 1)
    per_bin = []
    for k in range(bins):
        sel = b == k
        if not np.any(sel):
            per_bin.append(None)
            continue
        per_bin.append({"contact_fraction": dict(zip(SPHERES, on[sel].mean(axis=0).tolist())),
                        "normal_force_n": dict(zip(SPHERES, fz[sel].mean(axis=0).tolist())),
                        "knee_rate_rms": [float(np.sqrt(sq_joint[sel, j].mean())) for j in knees]})
    return {"tables_rate_rms": r["tables"], "physics_rate_rms": float(np.sqrt(sq.mean())),
            "compression": sole_compression(r["on"], r["fz"], r["depth"]),
            "switches_per_stride": dict(zip(SPHERES, switches_per_stride(r["on"], dt, r["stride_time_s"]).tolist())),
            "rate_share_near_switches": float(sq[near].sum() / sq.sum()),
            "time_share_near_switches": float(near.mean()), "bins": per_bin}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--subjects", nargs="+", default=["2014001", "2014004", "2014007", "2014015", "2014019"])
    ap.add_argument("--reference", default=None, help="reference file of the subjects (default: the shipped default)")
    ap.add_argument("--seconds", type=float, default=20.0)
    ap.add_argument("--transient-s", type=float, default=3.0)
    ap.add_argument("--bins", type=int, default=20)
    ap.add_argument("--window-s", type=float, default=0.01, help="steps this close to a contact switch count as at it")
    ap.add_argument("--mjx", action="store_true", help="also count the contacts on the MJX walker (the eval's engine)")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=VALUE", help="env config override")
    ap.add_argument("--out", default=str(ROOT / "experiments/results/heel_contact_cpu.json"))
    args = ap.parse_args(argv)
    if args.bins < 1 or args.seconds <= args.transient_s or args.transient_s < 0 or not (0 <= args.window_s <= 0.1):
        raise SystemExit("--bins must be >= 1, --seconds > --transient-s >= 0, and 0 <= --window-s <= 0.1")

    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.envs.walker_model import actuated_names
    from gait_mjx.io_atomic import json_safe, write_text
    from gait_mjx.training.config import rehab_env_config

    t0 = time.time()
    # the MJX rollouts start from the env's reset, made deterministic as the eval's (the ILC's start, on the C twin,
    # always is: WalkerEnv.feedforward_twin)
    deterministic = ["reset.random_phase=false", "reset.noise_q_rad=0", "reset.noise_dq_radps=0"] if args.mjx else []
    config = apply_overrides(rehab_env_config(), args.set + deterministic)
    subjects = load_references(args.reference or default_reference_path(), args.subjects)
    env = WalkerEnv(config, subjects, mass_scales=(1.0,))  # learns and checks each subject's feedforward
    names = list(actuated_names(config.model))
    knees = (names.index("knee_r"), names.index("knee_l"))
    out = {"command": " ".join(["python", "experiments/heel_contact.py"] + (argv if argv is not None else sys.argv[1:])),
           "overrides": args.set, "mjx": args.mjx, "support_fraction": config.support.fraction, "seconds": args.seconds,
           "transient_s": args.transient_s, "window_s": args.window_s, "spheres": list(SPHERES), "subjects": {}}
    runner = mjx_runner(env, args.seconds) if args.mjx else None
    for s, comb, start, ff in nominal_starts(env):  # ff: zeros for a subject kept at plain PD, held
        row = {c: summarise(rollout(env, comb, start, f, args.seconds, args.transient_s), env.physics_dt, args.bins,
                            args.window_s, knees) for c, f in (("pd", None), ("pd_ff", ff))}
        if args.mjx:
            sys_ff = env.combination_sys(comb)
            sys_pd = sys_ff.replace(ff_coeffs=0.0 * sys_ff.ff_coeffs, ff_adapt_per_cycle=0.0 * sys_ff.ff_adapt_per_cycle)
            for c, sy in (("pd", sys_pd), ("pd_ff", sys_ff)):
                m = mjx_rollout(env, runner, sy, args.transient_s)
                row[c]["mjx"] = {"tables_rate_rms": m["tables"], "switches_per_stride_control_rate": dict(zip(
                    SPHERES, switches_per_stride(m["on"], env.dt, float(s.stride_time_s)).tolist()))}
        out["subjects"][s.subject_id] = row
        for c, v in row.items():
            print(f"{s.subject_id} {c:5s}: rate {v['tables_rate_rms']:.0f} (tables) / {v['physics_rate_rms']:.0f} (physics) "
                  f"N*m/s; switches per stride " + " ".join(f"{n} {x:.1f}" for n, x in v["switches_per_stride"].items())
                  + f"; near a switch {100 * v['rate_share_near_switches']:.0f} % of the rate's mean square in "
                  f"{100 * v['time_share_near_switches']:.0f} % of the time", flush=True)
            if "mjx" in v:
                print(f"  MJX: rate {v['mjx']['tables_rate_rms']:.0f} (tables) N*m/s; switches per stride (control rate) "
                      + " ".join(f"{n} {x:.1f}" for n, x in v["mjx"]["switches_per_stride_control_rate"].items()), flush=True)
    out["elapsed_s"] = time.time() - t0
    write_text(pathlib.Path(args.out), json.dumps(json_safe(out), indent=1, allow_nan=False))
    print(f"wrote {args.out} in {out['elapsed_s']:.0f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
