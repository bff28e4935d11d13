"""What the benchmark scripts share: a named config with its shipped subjects, a C-twin score of PD (+ feedforward),
and where results go."""

from __future__ import annotations

import json
import pathlib

ROOT = pathlib.Path(__file__).resolve().parents[1]


def config_and_subjects(name: str | None, overrides: list[str], reference=None):
    """(config name, TrainConfig, subjects of ``reference`` (default: the shipped default reference)) as ``gait-mjx
    train`` builds them."""
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.configs import build_config, default_config_name

    name = name or default_config_name()
    cfg = build_config(name, overrides)
    return name, cfg, load_references(reference or default_reference_path(), list(cfg.run.subjects) or None)


def candidates_env(config_name: str | None, overrides: list[str], reference=None):
    """(config name, TrainConfig, the env of ``gait-mjx train`` with every subject's feedforward learnt, and per
    combination ``(combination, start state, subject id, mass scale, FeedforwardResult)``): what the scripts that run
    every ILC candidate start from. Exits with a one-line error for a config without the feedforward."""
    from gait_mjx.training.run import make_env

    name, cfg, subjects = config_and_subjects(config_name, overrides, reference)
    env = make_env(cfg, subjects)
    if not env.uses_feedforward:
        raise SystemExit(f"config {name!r}: control.feedforward_iterations = 0, there are no candidates to compare")
    per_combination = []
    for c, ((si, scale), start) in enumerate(zip(env.combinations, env.feedforward_start_states(range(env.n_combinations)))):
        sid = env.subjects[si].subject_id
        per_combination.append((c, start, sid, float(scale), env.feedforward_results[sid]))
    return name, cfg, env, per_combination


def score_pd_ff(env, combination: int, start, ff, seconds: float, transient_s: float = 2.0) -> dict:
    """PD + ``ff`` (None: plain PD) with a zero residual on the MuJoCo C twin of ``env`` from ``start``: hip /
    knee RMSE after ``transient_s`` and the torque-rate RMS (control-rate samples, as ``gait-mjx eval``)."""
    import numpy as np

    from gait_mjx.envs.feedforward import rollout_pd_ff

    _, tau, (hip, knee), ok = rollout_pd_ff(env, combination, start, ff, int(round(seconds / env.dt)),
                                            int(round(transient_s / env.dt)))
    return {"hip_rmse_rad": hip, "knee_rmse_rad": knee,
            "torque_rate_rms_nm_per_s": float(np.sqrt(np.mean((np.diff(tau, axis=0) / env.dt) ** 2))),
            "stayed_up": ok}


def c_twin_record(env, combination: int, start, ff, seconds: float, sample=None) -> dict:
    """The env's law with feedforward ``ff`` (None: plain PD) and a zero residual on the MuJoCo C twin of ``env``
    from ``start``, ``seconds`` of control steps. Per physics step (after it): its phase ``phase`` [N], the applied
    torques ``tau`` [N, n_act] (N*m) and, with ``sample``, ``samples``: what ``sample(walker)`` returned. Per control
    step: its applied torque ``last`` [T, n_act] (its last physics step's, the tables' sampling) and the phase of its
    last physics step ``last_phase`` [T]. Also the walker's ``stride_time_s``."""
    import numpy as np

    from gait_mjx.envs.mujoco_c import CWalker

    w = CWalker(env, combination)
    w.set_state(start)
    w.set_feedforward(ff)
    taus, phases, samples, last, last_phase = [], [], [], [], []
    rate = env.physics_dt / w.stride_time_s
    for _ in range(int(round(seconds / env.dt))):
        phase0, sub = w.phase, iter(range(env.substeps))

        def record():
            phases.append((phase0 + next(sub) * rate) % 1.0)
            taus.append(np.array(w.data.ctrl, np.float64))
            if sample is not None:
                samples.append(sample(w))

        last.append(np.array(w.control_step(np.zeros(env.action_size), record), np.float64))
        last_phase.append(phases[-1])
    return {"phase": np.asarray(phases), "tau": np.asarray(taus), "samples": samples, "last": np.asarray(last),
            "last_phase": np.asarray(last_phase), "stride_time_s": w.stride_time_s}


SPHERES = ("heel_r", "toe_r", "heel_l", "toe_l")  # the walker's contact geoms (gait_mjx.envs.walker_model)


def sphere_geoms(model):
    """The geom ids [4] of ``SPHERES`` in a walker's MuJoCo model (a one-line exit if it has none of those names)."""
    import mujoco
    import numpy as np

    geoms = np.array([mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in SPHERES])
    if np.any(geoms < 0):
        raise SystemExit(f"the walker model has no geoms named {SPHERES}")
    return geoms


def sphere_contacts(model, data, geoms: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(touching [P] bool, normal force [P] N, penetration [P] m) of the geoms ``geoms`` [P] in the present contacts of
    ``data``; the penetration is the deepest of a geom's contacts (0 where it does not touch): how far the soft contact
    lets the sphere into the floor, the sole's compression."""
    import mujoco
    import numpy as np

    on, fz, depth, frame = np.zeros(len(geoms), bool), np.zeros(len(geoms)), np.zeros(len(geoms)), np.zeros(6)
    for c in range(data.ncon):
        con = data.contact[c]
        for p, g in enumerate(geoms):
            if g in (con.geom1, con.geom2):
                mujoco.mj_contactForce(model, data, c, frame)
                on[p] = True
                fz[p] += frame[0]
                depth[p] = max(depth[p], -float(con.dist))
    return on, fz, depth


def nominal_starts(env):
    """Per subject of ``env``: (the subject, its nominal combination, the ILC's start there, its kept feedforward
    [n_act, 2H+1] N*m, zeros for a subject kept at plain PD), the starts reset in one call."""
    import numpy as np

    combos = [env.nominal_combination(i) for i in range(len(env.subjects))]
    for s, comb, start in zip(env.subjects, combos, env.feedforward_start_states(combos)):
        yield s, comb, start, np.asarray(env.feedforward_coeffs[s.subject_id], np.float64)


def device_kind() -> str:
    """The first JAX device's kind ("NVIDIA H100 80GB HBM3", "cpu")."""
    import jax

    dev = jax.devices()[0]
    return getattr(dev, "device_kind", str(dev))


def results_path(stem: str, device: str) -> pathlib.Path:
    """experiments/results/<stem>_<device slug>.json"""
    slug = "".join(ch if ch.isalnum() else "-" for ch in device.lower()).strip("-")
    return ROOT / "experiments" / "results" / f"{stem}_{slug}.json"


def write_results(doc: dict, out: str | None, stem: str, device: str) -> pathlib.Path:
    """Write ``doc`` as JSON to ``out``, or to ``results_path(stem, device)`` when ``out`` is not given."""
    path = pathlib.Path(out) if out else results_path(stem, device)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(doc, indent=2))
    print(f"-> {path}")
    return path


def write_study(out: str, fmt: str, script: str, argv, args, summary: dict, rows: list) -> None:
    """Write a study's record atomically to ``out`` (format, time, the command that made it, its settings, summary,
    rows; indent 1), print the summary and where it went. ``argv``: the script's arguments (None: ``sys.argv[1:]``)."""
    import datetime
    import sys

    from gait_mjx.io_atomic import json_safe, write_text

    doc = {"format": fmt, "created": datetime.datetime.now(datetime.timezone.utc).isoformat(),
           "command": f"python experiments/{script} " + " ".join(argv if argv is not None else sys.argv[1:]),
           "settings": vars(args), "summary": summary, "rows": rows}
    write_text(out, json.dumps(json_safe(doc), indent=1) + "\n")
    print(json.dumps(summary, indent=1))
    print(f"wrote {out}")
