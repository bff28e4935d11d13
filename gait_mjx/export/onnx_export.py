"""``gait-mjx export``: the control law of a run (``controller.control_step``) as one ONNX graph, checked first.

    result = export_run("runs/default", "runs/default/export/controller.onnx", subject="2014001")

Steps: load the run (``evaluation.evaluate.load_run``: the same policy ``gait-mjx eval`` runs), build its env
(eval's deterministic config; the feedforward is learnt as the env always learns it), convert
``controller.batched_law`` with jax2onnx, then, before anything is written:

1. *recorded observations*: an MJX rollout of the policy (``check_seconds``, every subject exported) gives
   states; the graph under onnxruntime and the JAX law get the same inputs from them (each state as a
   first and as a later physics step of its control step) and must agree within ``TORQUE_TOL_NM`` /
   ``ACTION_TOL``; the JAX law's observation must equal the env's and its action the policy's on the env's
   observation (``OBSERVATION_TOL``, ``ACTION_TOL``);
2. *closed loop*: the graph drives the MuJoCo C walker for ``check_seconds`` from the same reset, one call
   per physics step; its hip and knee tracking RMSE (gait-mjx eval's per-cycle metric; over the whole record when a
   short check has no stable cycles) must lie within
   ``CLOSED_LOOP_TOL_RAD`` of the MJX rollout's, and it must not fall where MJX does not.

Only then are ``FILE.onnx`` and its sidecar ``FILE.json`` (inputs, outputs, units, call protocol, the
checks' numbers, per-subject constants) written, each atomically. A failed check raises
``EquivalenceError`` and writes nothing.
"""

from __future__ import annotations

import dataclasses
import json
import logging
import pathlib
import platform
import time
from typing import Any, Callable, Sequence

import numpy as np

from gait_mjx.export import controller as C
from gait_mjx.export.controller import ExportError

FORMAT = "gait_mjx.export/1"
OPSET = 17
# float32 graph against the float32 JAX law: Kp up to 1200 N*m/rad times a few ulps of an angle (~1e-7 rad)
TORQUE_TOL_NM = 1e-3
ACTION_TOL = 1e-5
OBSERVATION_TOL = 1e-5
# MuJoCo C (float64) against MJX (float32) in closed loop for 10 s: the two engines' trajectories drift apart
# chaotically (tests/envs/test_mujoco_c.py), so the tracking RMSE agrees only to this (measured: docs/export.md)
CLOSED_LOOP_TOL_RAD = 0.005
CHECK_SECONDS = 10.0


class EquivalenceError(ExportError):
    """The exported graph does not reproduce the JAX control law (nothing was written)."""


def _need(module: str):
    import importlib

    try:
        return importlib.import_module(module)
    except ImportError as e:
        raise ExportError(f"gait-mjx export needs {module!r} ({e}); install the export extra: make setup, or "
                          "pip install -e '.[export]' && pip install --no-deps jax2onnx==0.17.1") from None


def to_onnx_model(fn: Callable, names: Sequence[str], shapes: Sequence[tuple], model_name: str = "walker_controller"):
    """jax2onnx's conversion of ``fn`` (an onnx.ModelProto); its optional plugins' import warnings and onnx_ir's
    notes on untyped shape constants silenced."""
    for name in ("jax2onnx", "onnx_ir"):
        logging.getLogger(name).setLevel(logging.ERROR)
    j2o = _need("jax2onnx")
    return j2o.to_onnx(fn, [tuple(s) for s in shapes], model_name=model_name, opset=OPSET, input_names=list(names),
                       output_names=[o[0] for o in C.OUTPUTS])


def session(model_bytes: bytes, threads: int = 1):
    """An onnxruntime CPU session of ``model_bytes`` with ``threads`` intra- and inter-op threads."""
    ort = _need("onnxruntime")
    so = ort.SessionOptions()
    so.intra_op_num_threads = int(threads)
    so.inter_op_num_threads = int(threads)
    so.log_severity_level = 3  # no notes about initializers it folds away
    return ort.InferenceSession(model_bytes, so, providers=["CPUExecutionProvider"])


def describe_io(spec: C.LawSpec, subject: C.SubjectConstants, reference_inputs: bool) -> dict[str, list[dict]]:
    """The graph's inputs and outputs: name, shape (B = batch), unit, meaning."""
    sizes = spec.sizes(subject.harmonics, subject.ff_harmonics)
    shape = lambda s: ["B"] + [sizes.get(d, d) if isinstance(d, str) else d for d in (s if isinstance(s, tuple) else (s,))]  # noqa: E731
    rows = list(C.SENSOR_INPUTS) + (list(C.REFERENCE_INPUTS) if reference_inputs else [])
    return {"inputs": [{"name": n, "shape": shape(s), "unit": u, "doc": d} for n, s, u, d in rows],
            "outputs": [{"name": n, "shape": shape(s), "unit": u, "doc": d} for n, s, u, d in C.OUTPUTS]}


def annotate(model, io: dict, meta: dict[str, Any]) -> None:
    """Doc strings (unit and meaning) on the graph's inputs and outputs; ``meta`` as metadata_props (JSON)."""
    docs = {r["name"]: f"[{r['unit']}] {r['doc']}" for r in io["inputs"] + io["outputs"]}
    for v in list(model.graph.input) + list(model.graph.output):
        v.doc_string = docs.get(v.name, "")
    model.graph.doc_string = "gait_mjx walker controller: PD + feedforward + learned residual, one physics step per call"
    del model.metadata_props[:]
    for k, v in meta.items():
        p = model.metadata_props.add()
        p.key, p.value = f"gait_mjx.{k}", v if isinstance(v, str) else json.dumps(v)


def call_protocol(spec: C.LawSpec) -> str:
    if spec.pd_at_physics_rate:
        return (f"call once every physics step ({spec.physics_dt_s * 1e3:g} ms) with the sensors of that step; set policy_tick = 1 "
                f"on every {spec.substeps}th call (each control step, {spec.control_dt_s * 1e3:g} ms) and 0 otherwise; feed the "
                "'action' output back as held_action (zeros at the start); gait_phase advances by physics_dt / stride_time "
                "per call (mod 1)")
    return (f"call once every control step ({spec.control_dt_s * 1e3:g} ms) with policy_tick = 1 and hold the torque "
            "for the whole control step (env.control.pd_at_physics_rate is off); feed 'action' back as held_action")


def actor_parameters(policy) -> int | None:
    """Number of actor parameters of a run (from its checkpoint's policy item)."""
    try:
        import jax

        from gait_mjx.training.checkpoint import restore_policy

        params, _, _ = restore_policy(policy.run_dir, epoch=policy.epoch, warn=lambda _t: None)
        n = sum(int(np.prod(np.shape(x))) for x in jax.tree.leaves(params))
        return n // len(policy.subjects) if policy.per_subject else n  # per-subject runs stack one actor per subject
    except Exception:  # a test policy without a run folder
        return None


@dataclasses.dataclass
class Prepared:
    """A converted graph and what its checks need."""

    model: Any
    spec: C.LawSpec
    env: Any
    policy: Any
    act: Callable
    fn: Callable
    consts: list[C.SubjectConstants]
    subject: str | None
    io: dict


def _subject_act(policy, subject: str | None) -> Callable:
    if not getattr(policy, "per_subject", False):
        return policy.act
    ids = [s.subject_id for s in policy.subjects]
    if subject is None:
        raise ExportError(f"{policy.run_dir}: this run trained one actor per subject ({ids}); pass --subject ID to export one")
    return policy.subject_act(ids.index(subject))


def prepare(policy, subject: str | None = None, log: Callable[[str], None] = print, hold_feedforward: bool = False) -> Prepared:
    """Build the env of ``policy``'s run (its subjects, or ``subject``), the law and its ONNX graph.
    ``hold_feedforward``: a run whose feedforward adapts online (``control.feedforward_adapt_per_cycle`` > 0) is
    exported with the ILC's feedforward held fixed, and its env (the checks' reference) holds it too."""
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.rollouts import eval_env_config

    ids = [s.subject_id for s in policy.subjects]
    where = getattr(policy, "run_dir", "run")
    if subject is not None and subject not in ids:
        raise ExportError(f"--subject {subject!r} is not in the run's reference ({pathlib.Path(str(where)) / 'reference.json'} "
                          f"holds {ids})")
    cfg = eval_env_config(policy.env_config)
    if hold_feedforward and cfg.control.adapts_feedforward:
        log(f"export: --hold-feedforward: the run adapts its feedforward online ({cfg.control.feedforward_adapt_per_cycle:g} per "
            "stride); the graph and its checks hold the ILC's feedforward fixed")
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, feedforward_adapt_per_cycle=0.0))
    spec = C.LawSpec.from_env_config(cfg, where=f"{where}/config.json")
    subjects = [s for s in policy.subjects if subject is None or s.subject_id == subject]
    t0 = time.time()
    env = WalkerEnv(cfg, subjects, (1.0,))
    log(f"export: env of {len(subjects)} subject(s) built in {time.time() - t0:.1f} s"
        + (" (feedforward learnt by ILC)" if env.uses_feedforward else ""))
    consts = [C.SubjectConstants.from_env(env, c) for c in range(env.n_combinations)]
    act = _subject_act(policy, subject)
    reference_inputs = subject is None
    fn = C.batched_law(spec, act, None if reference_inputs else consts[0])
    names = C.input_names(reference_inputs)
    shapes = C.input_shapes(spec, consts[0], reference_inputs)
    t0 = time.time()
    model = to_onnx_model(fn, names, shapes)
    log(f"export: converted to ONNX (opset {OPSET}, {len(model.graph.node)} nodes) in {time.time() - t0:.1f} s")
    return Prepared(model=model, spec=spec, env=env, policy=policy, act=act, fn=fn, consts=consts, subject=subject,
                    io=describe_io(spec, consts[0], reference_inputs))


def _max(x) -> float:
    x = np.asarray(x)
    return float(np.max(np.abs(x))) if x.size else 0.0


def check_recorded(p: Prepared, sess, rec) -> dict[str, Any]:
    """Check 1 of the module docstring: onnxruntime vs the JAX law vs the env and policy on recorded states."""
    import jax
    import jax.numpy as jnp

    from gait_mjx.export.closed_loop import check_inputs

    reference_inputs = p.subject is None
    x = check_inputs(p.env, p.spec, rec, p.consts, reference_inputs)
    names = C.input_names(reference_inputs)
    feeds = {n: x[n] for n in names}
    t0 = time.time()
    got = sess.run([o[0] for o in C.OUTPUTS], feeds)
    ort_s = time.time() - t0
    want = [np.asarray(v) for v in jax.jit(p.fn)(*[jnp.asarray(feeds[n]) for n in names])]
    tick = x["policy_tick"][:, 0] > 0.5
    comb, step = x["_combination"], x["_step"]
    env_obs = rec.signals["obs"][comb[tick], step[tick]]  # what the env observed at the start of each control step
    policy_action = np.asarray(p.act(jnp.asarray(env_obs)))
    out = {
        "rows": int(len(tick)), "rows_policy_tick": int(tick.sum()),
        "onnx_vs_jax_max_abs_torque_nm": _max(got[0] - want[0]),
        "onnx_vs_jax_max_abs_action": _max(got[1] - want[1]),
        "onnx_vs_jax_max_abs_observation": _max(got[2] - want[2]),
        "jax_law_vs_env_max_abs_observation": _max(want[2][tick] - env_obs),
        "onnx_vs_policy_max_abs_action": _max(got[1][tick] - policy_action),
        "onnx_held_action_kept_exactly": bool(np.array_equal(got[1][~tick], np.clip(x["held_action"][~tick], -1, 1))),
        "onnx_batch_s": ort_s,
        "tolerances": {"torque_nm": TORQUE_TOL_NM, "action": ACTION_TOL, "observation": OBSERVATION_TOL},
    }
    bad = [k for k, tol in (("onnx_vs_jax_max_abs_torque_nm", TORQUE_TOL_NM), ("onnx_vs_jax_max_abs_action", ACTION_TOL),
                            ("onnx_vs_jax_max_abs_observation", OBSERVATION_TOL),
                            ("jax_law_vs_env_max_abs_observation", OBSERVATION_TOL), ("onnx_vs_policy_max_abs_action", ACTION_TOL))
           if not (out[k] <= tol)]
    if not out["onnx_held_action_kept_exactly"]:
        bad.append("onnx_held_action_kept_exactly")
    out["passed"] = not bad
    out["failed"] = bad
    return out


def onnx_law(sess, p: Prepared, combination: int) -> Callable:
    """``law(sensor inputs, unbatched) -> (torque, action)`` through ``sess`` (batch 1), the subject's constants
    added when they are graph inputs."""
    extra = {} if p.subject is not None else {k: v[None] for k, v in p.consts[combination].arrays().items()}
    names = C.input_names(p.subject is None)

    def law(x):
        feeds = {**{k: np.asarray(v, np.float32).reshape(1, -1) for k, v in x.items()}, **extra}
        tau, action = sess.run(["torque_nm", "action"], {n: feeds[n] for n in names})
        return tau[0], action[0]

    return law


def jax_law(p: Prepared, combination: int) -> Callable:
    """``law(sensor inputs, unbatched) -> (torque, action)``: the JAX law itself (jitted, batch 1)."""
    import jax
    import jax.numpy as jnp

    names = C.input_names(p.subject is None)
    extra = {} if p.subject is not None else {k: v[None] for k, v in p.consts[combination].arrays().items()}
    fn = jax.jit(p.fn)

    def law(x):
        feeds = {**{k: np.asarray(v, np.float32).reshape(1, -1) for k, v in x.items()}, **extra}
        tau, action, _ = fn(*[jnp.asarray(feeds[n]) for n in names])
        return np.asarray(tau)[0], np.asarray(action)[0]

    return law


def check_closed_loop(p: Prepared, sess, rec, seconds: float) -> dict[str, Any]:
    """Check 2 of the module docstring, per exported subject. Also the JAX law on the C walker ("jax_c"), which
    separates what the export changes (ONNX vs JAX on one engine) from what the engine changes (C vs MJX)."""
    from gait_mjx.export.closed_loop import common_metric, drive_c_walker, rmse_pair, tracking_metrics

    out: dict[str, Any] = {"seconds": seconds, "tolerance_rad": CLOSED_LOOP_TOL_RAD, "subjects": {}}
    bad = []
    for c, k in enumerate(p.consts):
        subj = p.env.subjects[p.env.combinations[c][0]]
        t0 = time.time()
        crec = drive_c_walker(p.env, c, rec.start_state(c), onnx_law(sess, p, c), seconds)
        wall = time.time() - t0
        jrec = drive_c_walker(p.env, c, rec.start_state(c), jax_law(p, c), seconds)
        m_c = tracking_metrics(crec.signals, p.env.dt, subj)
        m_j = tracking_metrics(jrec.signals, p.env.dt, subj)
        m_x = tracking_metrics(rec.walker(c), p.env.dt, subj)
        metric = common_metric(m_c, m_j, m_x)
        (hc, kc), (hj, kj), (hx, kx) = rmse_pair(m_c, metric), rmse_pair(m_j, metric), rmse_pair(m_x, metric)
        row = {"metric": metric, "mjx": {"hip_rmse_rad": hx, "knee_rmse_rad": kx, "fell": m_x["fell"], "cycles": m_x["cycles"]["kept"]},
               "onnx_c": {"hip_rmse_rad": hc, "knee_rmse_rad": kc, "fell": m_c["fell"], "cycles": m_c["cycles"]["kept"],
                          "law_calls": crec.law_calls, "wall_s": wall},
               "jax_c": {"hip_rmse_rad": hj, "knee_rmse_rad": kj, "fell": m_j["fell"]},
               "onnx_c_vs_jax_c_max_abs_q_rad": _max(crec.signals["q"] - jrec.signals["q"]),
               "onnx_c_vs_jax_c_max_abs_torque_nm": _max(crec.signals["torque_nm"] - jrec.signals["torque_nm"]),
               "abs_diff_rad": None}
        ok = m_c["fell"] == m_x["fell"] and None not in (hc, kc, hx, kx)
        if ok:
            row["abs_diff_rad"] = {"hip": abs(hc - hx), "knee": abs(kc - kx)}
            ok = max(row["abs_diff_rad"].values()) <= CLOSED_LOOP_TOL_RAD
        row["passed"] = bool(ok)
        if not ok:
            bad.append(k.subject_id)
        out["subjects"][k.subject_id] = row
    out["passed"] = not bad
    out["failed"] = bad
    return out


def check_out_path(out: str | pathlib.Path) -> pathlib.Path:
    """The output path: a file (not a folder), its sidecar path not a folder either."""
    from gait_mjx.io_atomic import OutputPathError

    out = pathlib.Path(out)
    if out.is_dir():
        raise OutputPathError(f"--out {out} is a folder; expected a file path such as {out / 'controller.onnx'} (nothing was written)")
    if out.with_suffix(".json").is_dir():
        raise OutputPathError(f"--out {out}: its sidecar path {out.with_suffix('.json')} is a folder (nothing was written)")
    return out


def check_run_dir(run_dir, subject: str | None) -> None:
    """Before anything is loaded: the run folder has a checkpoint (eval's test) and ``subject`` is in its reference."""
    from gait_mjx.data.reference import load_references
    from gait_mjx.evaluation.evaluate import find_checkpoints

    run_dir = pathlib.Path(run_dir)
    if not run_dir.is_dir():
        raise ExportError(f"--run-dir {run_dir}: no such run folder")
    if not find_checkpoints(run_dir):
        raise ExportError(f"{run_dir}: no checkpoint under {run_dir / 'checkpoints'} (not a finished gait-mjx train run; "
                          "nothing to export)")
    if subject is not None:
        ids = [s.subject_id for s in load_references(run_dir / "reference.json")]
        if subject not in ids:
            raise ExportError(f"--subject {subject!r} is not in the run's reference ({run_dir / 'reference.json'} holds {ids})")


def export_run(run_dir, out, subject: str | None = None, check_seconds: float = CHECK_SECONDS,
               log: Callable[[str], None] = print, policy=None, hold_feedforward: bool = False) -> dict[str, Any]:
    """Export the run in ``run_dir`` (or ``policy``, a TrainedPolicy-like object) to ``out``; returns the sidecar
    (``hold_feedforward``: see :func:`prepare`)."""
    out = check_out_path(out)
    if not (check_seconds > 0):
        raise ExportError(f"--check-seconds {check_seconds}: must be > 0")
    if policy is None:
        from gait_mjx.evaluation.evaluate import load_run

        check_run_dir(run_dir, subject)
        policy = load_run(run_dir)
    p = prepare(policy, subject, log, hold_feedforward)
    annotate(p.model, p.io, {"run_dir": str(getattr(policy, "run_dir", "")), "epoch": str(getattr(policy, "epoch", "")),
                             "subject": subject or "", "call_protocol": call_protocol(p.spec),
                             "sidecar": out.with_suffix(".json").name})
    data = p.model.SerializeToString()  # the bytes checked are the bytes written
    sess = session(data)
    from gait_mjx.export.closed_loop import record_mjx

    t0 = time.time()
    rec = record_mjx(p.env, p.act, int(round(check_seconds / p.env.dt)))
    log(f"export: MJX rollout of {check_seconds:g} s x {p.env.n_combinations} subject(s) in {time.time() - t0:.1f} s")
    recorded = check_recorded(p, sess, rec)
    log(f"export: recorded states ({recorded['rows']} rows): max |ONNX - JAX| torque {recorded['onnx_vs_jax_max_abs_torque_nm']:.2e} N*m, "
        f"action {recorded['onnx_vs_jax_max_abs_action']:.2e}; |ONNX - policy| action {recorded['onnx_vs_policy_max_abs_action']:.2e}")
    if not recorded["passed"]:
        raise EquivalenceError(f"{out}: not written: the graph differs from the JAX law on recorded states ({', '.join(recorded['failed'])}: "
                               + ", ".join(f"{k} = {recorded[k]:.3g}" for k in recorded["failed"] if isinstance(recorded.get(k), float)) + ")")
    closed = check_closed_loop(p, sess, rec, check_seconds)
    for sid, r in closed["subjects"].items():
        log(f"export: closed loop {sid}: hip/knee RMSE MJX {r['mjx']['hip_rmse_rad']}/{r['mjx']['knee_rmse_rad']} rad, "
            f"ONNX on MuJoCo C {r['onnx_c']['hip_rmse_rad']}/{r['onnx_c']['knee_rmse_rad']} rad ({'ok' if r['passed'] else 'FAILED'})")
    if not closed["passed"]:
        raise EquivalenceError(f"{out}: not written: in closed loop on the MuJoCo C walker the tracking RMSE of subjects {closed['failed']} "
                               f"differs from the MJX rollout's by more than {CLOSED_LOOP_TOL_RAD} rad (or one of them fell)")
    ort = _need("onnxruntime")
    onnx = _need("onnx")
    side = {
        "format": FORMAT,
        "run_dir": str(getattr(policy, "run_dir", "")), "epoch": int(getattr(policy, "epoch", -1)),
        "subject": subject, "reference": "baked" if subject is not None else "inputs",
        "feedforward_held": bool(hold_feedforward and policy.env_config.control.adapts_feedforward),
        "subjects": {k.subject_id: {"stride_time_s": k.stride_time_s, "speed_mps": k.speed_mps, "leg_length_m": k.leg_length_m,
                                    **({} if subject is not None else {n: v.tolist() for n, v in k.arrays().items()})}
                     for k in p.consts},
        **p.io,
        "law": {**dataclasses.asdict(p.spec), "substeps": p.spec.substeps, "observation_size": p.spec.observation_size},
        "call_protocol": call_protocol(p.spec),
        "actor_hidden": _actor_hidden(policy),
        "actor_parameters": actor_parameters(policy),
        "onnx": {"opset": OPSET, "nodes": len(p.model.graph.node), "bytes": len(data), "jax2onnx": _version("jax2onnx"),
                 "onnx": onnx.__version__, "onnxruntime": ort.__version__},
        "checks": {"recorded_states": recorded, "closed_loop": closed},
        "host": platform.platform(),
    }
    from gait_mjx.io_atomic import write_bytes, write_text

    write_text(out.with_suffix(".json"), json.dumps(json_safe(side), indent=1))
    write_bytes(out, data)
    log(f"export: wrote {out} ({len(data)} bytes) and {out.with_suffix('.json')}")
    return side


def _actor_hidden(policy) -> list[int] | None:
    cfg = getattr(policy, "config", None)
    return None if cfg is None else [int(h) for h in cfg.ddpg.actor_hidden]


def json_safe(x):
    """The package's JSON cleaner (non-finite floats -> None)."""
    try:
        from gait_mjx.io_atomic import json_safe as clean
    except ImportError:
        from gait_mjx.training.logging import json_safe as clean
    return clean(x)


def _version(dist: str) -> str | None:
    import importlib.metadata

    try:
        return importlib.metadata.version(dist)
    except importlib.metadata.PackageNotFoundError:
        return None
