"""``gait-mjx distill``: a smaller actor regressed on a trained run's actions (behaviour cloning + DAgger).

    result = distill_run("runs/default", "runs/distill_64x64", DistillConfig(hidden=(64, 64)))

Data (every state labelled with the teacher's deterministic action, ``TrainedPolicy.act``):

1. the evaluation states: the teacher on eval's deterministic reset, every subject, ``rollout_seconds``;
2. training-distribution states: ``walkers`` walkers from the training config's noisy resets (random phase,
   angle and rate noise), the teacher acting with Gaussian noise ``exploration_sigma`` on its action;
3. DAgger (Ross et al. 2011): ``dagger_iterations`` more rollouts of that kind in which a fraction
   ``0.5 ** i`` of the walkers still executes the teacher and the rest the current student, noise-free; the
   states the student visits are labelled by the teacher and added; the student is refitted on everything.

Fit: mean squared error between the student's and the teacher's actions (both in [-1, 1] after tanh), Adam,
the teacher's observation normaliser kept as it is (the student reads the same normalised observation); 10 %
of the samples held out for the validation error. The student is the same ``networks.MLP`` with
``hidden`` layers, so the result is an ordinary run folder (``config.json`` with ``ddpg.actor_hidden`` =
``hidden``, ``reference.json``, a checkpoint whose policy is the student and whose critic is freshly
initialised, marked finished) that ``gait-mjx eval`` and ``gait-mjx export`` read like any other. Both
actors are then evaluated with ``gait-mjx eval``'s own ``evaluate`` (nominal masses, the run's subjects):
``DIR/distill.json`` and ``distill.md``.
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
import time
from typing import Any, Callable

import numpy as np

from gait_mjx.export.controller import ExportError


@dataclasses.dataclass(frozen=True)
class DistillConfig:
    hidden: tuple[int, ...] = (64, 64)
    dagger_iterations: int = 3
    rollout_seconds: float = 10.0  # per collection rollout
    walkers: int = 32  # parallel walkers of the training-distribution and DAgger rollouts
    exploration_sigma: float = 0.1  # Gaussian noise on the teacher's executed action in collection 2
    epochs: int = 20  # passes over the aggregated data after each collection
    batch_size: int = 512
    learning_rate: float = 1e-3
    seed: int = 0

    def validate(self) -> None:
        if not self.hidden or any(int(h) < 1 for h in self.hidden):
            raise ExportError(f"--hidden {','.join(map(str, self.hidden))}: expected one or more layer widths >= 1, e.g. 64,64")
        for name, lo in (("dagger_iterations", 0), ("walkers", 1), ("epochs", 1), ("batch_size", 1)):
            if int(getattr(self, name)) < lo:
                raise ExportError(f"distill {name} = {getattr(self, name)!r}: must be >= {lo}")
        for name in ("rollout_seconds", "learning_rate"):
            v = float(getattr(self, name))
            if not (np.isfinite(v) and v > 0):
                raise ExportError(f"distill {name} = {v!r}: must be > 0")
        if not (np.isfinite(self.exploration_sigma) and self.exploration_sigma >= 0):
            raise ExportError(f"distill exploration_sigma = {self.exploration_sigma!r}: must be >= 0")


def parse_hidden(text: str) -> tuple[int, ...]:
    """``"64,64"`` -> (64, 64); a one-line error otherwise."""
    try:
        out = tuple(int(x) for x in str(text).split(",") if x.strip())
    except ValueError:
        out = ()
    if not out or any(h < 1 for h in out):
        raise ExportError(f"--hidden {text!r}: expected comma-separated layer widths >= 1, e.g. 64,64 or 32,32")
    return out


def count_parameters(params) -> int:
    import jax

    return int(sum(int(np.prod(np.shape(x))) for x in jax.tree.leaves(params)))


def collector(env, teacher_act: Callable, student_apply: Callable, n_walkers: int, n_steps: int):
    """A jitted ``fn(student_params, teacher_mask [N], sigma, key) -> (obs [N*T, obs], teacher action [N*T, act],
    fell [N])``: ``n_steps`` control steps of ``n_walkers`` walkers of ``env`` (brax's training wrap: the env's
    reset, auto-reset after a fall). Walker i executes the teacher where ``teacher_mask[i]``, else the student,
    plus ``sigma`` Gaussian noise, clipped to [-1, 1]; every visited observation is recorded with the teacher's action."""
    import jax
    import jax.numpy as jnp

    from gait_mjx.envs.walker_env import wrap_for_training

    venv = wrap_for_training(env, n_walkers, episode_length=int(n_steps) + 1)

    def run(student_params, teacher_mask, sigma, key):
        k_reset, k_noise = jax.random.split(key)
        st = venv.reset(jax.random.split(k_reset, n_walkers))

        def body(carry, k):
            st, fell = carry
            teacher = jnp.asarray(teacher_act(st.obs), jnp.float32).reshape(n_walkers, -1)
            student = student_apply(student_params, st.obs)
            a = jnp.where(teacher_mask[:, None], teacher, student)
            a = jnp.clip(a + sigma * jax.random.normal(k, a.shape), -1.0, 1.0)
            ns = venv.step(st, a)
            return (ns, fell | (ns.done > 0.5)), (st.obs, teacher)

        (_, fell), (obs, labels) = jax.lax.scan(body, (st, jnp.zeros((n_walkers,), bool)), jax.random.split(k_noise, n_steps))
        return obs.reshape(-1, obs.shape[-1]), labels.reshape(-1, labels.shape[-1]), fell

    return jax.jit(run)


def make_fit(student_apply: Callable, lr: float, batch_size: int):
    """``fit(params, opt_state, obs, labels, key, epochs) -> (params, opt_state, train mse)`` (jitted epochs)."""
    import jax
    import jax.numpy as jnp
    import optax

    opt = optax.adam(lr)

    def loss(params, o, y):
        return jnp.mean(jnp.square(student_apply(params, o) - y))

    @jax.jit
    def epoch(params, opt_state, obs, labels, key):
        n = obs.shape[0] // batch_size
        perm = jax.random.permutation(key, obs.shape[0])[: n * batch_size].reshape(n, batch_size)

        def step(carry, idx):
            p, s = carry
            l, g = jax.value_and_grad(loss)(p, obs[idx], labels[idx])
            u, s = opt.update(g, s, p)
            return (optax.apply_updates(p, u), s), l

        (params, opt_state), ls = jax.lax.scan(step, (params, opt_state), perm)
        return params, opt_state, jnp.mean(ls)

    def fit(params, opt_state, obs, labels, key, epochs):
        ls = None
        for k in jax.random.split(key, epochs):
            params, opt_state, ls = epoch(params, opt_state, obs, labels, k)
        return params, opt_state, float(ls)

    return opt, fit, jax.jit(loss)


def student_config(teacher_cfg, hidden: tuple[int, ...]):
    """The teacher's TrainConfig with ``ddpg.actor_hidden = hidden`` (validated)."""
    cfg = dataclasses.replace(teacher_cfg, ddpg=dataclasses.replace(teacher_cfg.ddpg, actor_hidden=tuple(int(h) for h in hidden)))
    return cfg.validate()


def check_out_dir(out_dir: pathlib.Path, run_dir: pathlib.Path) -> pathlib.Path:
    from gait_mjx.io_atomic import OutputPathError

    out_dir = pathlib.Path(out_dir)
    if out_dir.exists() and not out_dir.is_dir():
        raise OutputPathError(f"--out-dir {out_dir} is a file; expected a folder for the distilled run (nothing was written)")
    if out_dir.resolve() == pathlib.Path(run_dir).resolve():
        raise OutputPathError(f"--out-dir {out_dir} is the teacher's run folder; choose another folder (nothing was written)")
    if out_dir.is_dir() and any(out_dir.iterdir()):
        raise OutputPathError(f"--out-dir {out_dir} is not empty; choose a new folder for the distilled run (nothing was written)")
    return out_dir


def write_run(out_dir: pathlib.Path, teacher, cfg, env, params, meta_extra: dict) -> None:
    """A run folder whose checkpoint's policy is the student (``params``, the teacher's normaliser)."""
    import jax

    from gait_mjx.config import save_config
    from gait_mjx.data.reference import save_references
    from gait_mjx.training.checkpoint import Checkpointer, restore_policy
    from gait_mjx.training.config import config_fingerprint
    from gait_mjx.training.run import make_trainer

    _, stats, tmeta = restore_policy(teacher.run_dir, epoch=teacher.epoch, warn=lambda _t: None)
    trainer = make_trainer(cfg, teacher.subjects, env=env)
    ts = trainer.init()
    ts = ts.replace(actor_params=params, target_actor_params=params, normalizer=stats,
                    actor_opt_state=trainer.actor_opt.init(params))
    out_dir.mkdir(parents=True, exist_ok=True)
    save_config(cfg, out_dir / "config.json")
    save_references(out_dir / "reference.json", teacher.subjects, source=f"{teacher.run_dir}/reference.json")
    ck = Checkpointer(out_dir, keep=1, include_buffer=False)
    meta = {"fingerprint": config_fingerprint(cfg), "config_name": cfg.name, "observation_size": teacher.observation_size,
            "action_size": teacher.action_size, "num_trainings": 1, "subjects": [s.subject_id for s in teacher.subjects],
            "epoch": int(teacher.epoch), "env_steps": int(tmeta.get("env_steps", teacher.env_steps)), "finished": True,
            "reason": f"distilled from {teacher.run_dir} (epoch {teacher.epoch})", "includes_buffer": False,
            "wall_s": 0.0, "episodes": [0], "episode_return": [None], **meta_extra}
    try:
        ck.save(int(teacher.epoch), jax.device_get(ts), meta)
    finally:
        ck.close()


def _summary(m: dict) -> dict[str, Any]:
    """The numbers of one controller's metrics (an 'overall' entry or a subject's) that the table shows."""
    r = m.get("rmse_rad") or {}
    out = {"hip_rmse_rad": r.get("hip"), "knee_rmse_rad": r.get("knee"), "torque_range_nm": m.get("torque_range_nm"),
           "torque_rate_rms": m.get("torque_rate_rms"), "effort_nm2": m.get("effort_nm2")}
    for k in ("falls", "n", "fell"):
        if k in m:
            out[k] = m[k]
    if isinstance(m.get("cycles"), dict):
        out["cycles"] = m["cycles"].get("kept")
    return out


def evaluate_pair(teacher, student, log: Callable[[str], None]) -> dict[str, Any]:
    """``gait-mjx eval``'s ``evaluate`` of both actors on the run's subjects at the nominal masses."""
    from gait_mjx.evaluation.evaluate import evaluate

    out = {}
    ids = [s.subject_id for s in teacher.subjects]
    for name, pol in (("teacher", teacher), ("student", student)):
        t0 = time.time()
        res = evaluate(pol, list(teacher.subjects), ids, mass_scales=(1.0,), out_dir=None, figures=False, video=0, log=lambda _t: None)
        log(f"distill: evaluated the {name} in {time.time() - t0:.1f} s")
        out[name] = {"overall": _summary(res["overall"]["policy"]),
                     "subjects": {sid: _summary(res["subjects"][sid]["policy"]) for sid in ids}, "protocol": res.get("protocol")}
        base = "pd_ff" if "pd_ff" in res["overall"] else "pd"
        out.setdefault("baseline", {"controller": base, "overall": _summary(res["overall"][base])})
    return out


def distill_run(run_dir, out_dir, dcfg: DistillConfig = DistillConfig(), evaluate_both: bool = True,
                log: Callable[[str], None] = print) -> dict[str, Any]:
    import jax
    import jax.numpy as jnp

    from gait_mjx.agents.ddpg.networks import make_networks
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.evaluate import load_run
    from gait_mjx.evaluation.rollouts import eval_env_config
    from gait_mjx.training.checkpoint import restore_policy
    from gait_mjx.training.run import load_trained_policy

    dcfg.validate()
    run_dir = pathlib.Path(run_dir)
    out_dir = check_out_dir(pathlib.Path(out_dir), run_dir)
    teacher = load_run(run_dir)
    if teacher.per_subject:
        raise ExportError(f"{run_dir}: this run trained one actor per subject; distill supports runs with one shared actor")
    t_start = time.time()
    cfg = student_config(teacher.config, dcfg.hidden)
    _, stats, _ = restore_policy(run_dir, epoch=teacher.epoch, warn=lambda _t: None)
    norm = stats if teacher.config.ddpg.normalize_observations else None
    nets = make_networks(teacher.observation_size, teacher.action_size, cfg.ddpg.actor_hidden, cfg.ddpg.critic_hidden,
                         cfg.ddpg.actor_last_layer_scale)
    student_apply = lambda params, obs: nets.actor_apply(norm, params, obs)  # noqa: E731
    key = jax.random.PRNGKey(dcfg.seed)
    key, k_init = jax.random.split(key)
    params = nets.actor_init(k_init)
    opt, fit, loss = make_fit(student_apply, dcfg.learning_rate, dcfg.batch_size)
    opt_state = opt.init(params)

    subjects = list(teacher.subjects)
    t0 = time.time()
    eval_env = WalkerEnv(eval_env_config(teacher.env_config), subjects, (1.0,))
    train_env = WalkerEnv(teacher.env_config, subjects, (1.0,))
    log(f"distill: envs of {len(subjects)} subjects built in {time.time() - t0:.1f} s")
    steps = int(round(dcfg.rollout_seconds / eval_env.dt))
    n_eval = eval_env.n_combinations
    collect_eval = collector(eval_env, teacher.act, student_apply, n_eval, steps)
    collect = collector(train_env, teacher.act, student_apply, dcfg.walkers, steps)

    history = []
    t0 = time.time()
    obs_e, lab_e, _ = collect_eval(params, jnp.ones((n_eval,), bool), 0.0, jax.random.PRNGKey(1))
    key, k = jax.random.split(key)
    obs_t, lab_t, fell = collect(params, jnp.ones((dcfg.walkers,), bool), float(dcfg.exploration_sigma), k)
    data_obs, data_lab = [np.asarray(obs_e), np.asarray(obs_t)], [np.asarray(lab_e), np.asarray(lab_t)]
    log(f"distill: teacher rollouts ({len(obs_e)} evaluation + {len(obs_t)} noisy states) in {time.time() - t0:.1f} s")
    rng = np.random.default_rng(dcfg.seed)

    def split(obs, lab):
        idx = rng.permutation(len(obs))
        n_val = max(1, len(obs) // 10)
        return (obs[idx[n_val:]], lab[idx[n_val:]]), (obs[idx[:n_val]], lab[idx[:n_val]])

    train_sets, val_sets = [], []
    for o, y in zip(data_obs, data_lab):
        tr, va = split(o, y)
        train_sets.append(tr)
        val_sets.append(va)
    for it in range(dcfg.dagger_iterations + 1):
        if it > 0:
            frac = 0.5 ** it
            mask = jnp.asarray(np.arange(dcfg.walkers) < int(round(frac * dcfg.walkers)))
            key, k = jax.random.split(key)
            t0 = time.time()
            o, y, fell = collect(params, mask, 0.0, k)
            tr, va = split(np.asarray(o), np.asarray(y))
            train_sets.append(tr)
            val_sets.append(va)
            log(f"distill: DAgger {it}: {len(o)} states ({int(mask.sum())} of {dcfg.walkers} walkers on the teacher; "
                f"{int(np.asarray(fell)[~np.asarray(mask)].sum())} student walkers fell) in {time.time() - t0:.1f} s")
        obs = jnp.asarray(np.concatenate([s[0] for s in train_sets]))
        lab = jnp.asarray(np.concatenate([s[1] for s in train_sets]))
        vo = jnp.asarray(np.concatenate([s[0] for s in val_sets]))
        vl = jnp.asarray(np.concatenate([s[1] for s in val_sets]))
        key, k = jax.random.split(key)
        t0 = time.time()
        params, opt_state, train_mse = fit(params, opt_state, obs, lab, k, dcfg.epochs)
        val_mse = float(loss(params, vo, vl))
        history.append({"iteration": it, "samples": int(obs.shape[0]), "train_mse": train_mse, "val_mse": val_mse,
                        "fit_s": time.time() - t0,
                        "student_walkers_fell": None if it == 0 else int(np.asarray(fell)[~np.asarray(mask)].sum())})
        log(f"distill: fit {it}: {obs.shape[0]} samples, train MSE {train_mse:.2e}, validation MSE {val_mse:.2e} ({time.time() - t0:.1f} s)")

    n_teacher = count_parameters(restore_policy(run_dir, epoch=teacher.epoch, warn=lambda _t: None)[0])
    n_student = count_parameters(params)
    meta_extra = {"distilled_from": {"run_dir": str(run_dir), "epoch": int(teacher.epoch),
                                     "teacher_actor_hidden": list(teacher.config.ddpg.actor_hidden)},
                  "distill": {**dataclasses.asdict(dcfg), "history": history}}
    write_run(out_dir, teacher, cfg, train_env, params, meta_extra)
    log(f"distill: wrote the run folder {out_dir} (actor {list(dcfg.hidden)}, {n_student} parameters; teacher {n_teacher})")
    result: dict[str, Any] = {
        "format": "gait_mjx.distill/1", "teacher_run": str(run_dir), "student_run": str(out_dir),
        "teacher": {"actor_hidden": list(teacher.config.ddpg.actor_hidden), "actor_parameters": n_teacher, "epoch": int(teacher.epoch)},
        "student": {"actor_hidden": list(dcfg.hidden), "actor_parameters": n_student},
        "config": dataclasses.asdict(dcfg), "history": history,
    }
    if evaluate_both:
        student = load_trained_policy(out_dir)
        result["evaluation"] = evaluate_pair(teacher, student, log)
    result["elapsed_s"] = time.time() - t_start
    write_summary(out_dir, result)
    return result


def markdown(result: dict[str, Any]) -> str:
    f = lambda v, nd=5: "-" if v is None else (f"{v[0]:.{nd}f} ± {v[1]:.{nd}f}" if isinstance(v, (list, tuple)) else f"{v:.{nd}g}")  # noqa: E731
    L = [f"# Distillation of {result['teacher_run']} into {result['student_run']}", ""]
    L.append("| actor | hidden | parameters | hip RMSE (rad) | knee RMSE (rad) | falls | torque rate RMS (N*m/s) | effort (N^2*m^2) |")
    L.append("|---|---|---|---|---|---|---|---|")
    ev = result.get("evaluation") or {}
    for name in ("teacher", "student"):
        o = (ev.get(name) or {}).get("overall") or {}
        L.append(f"| {name} | {'-'.join(map(str, result[name]['actor_hidden']))} | {result[name]['actor_parameters']} | "
                 f"{f(o.get('hip_rmse_rad'))} | {f(o.get('knee_rmse_rad'))} | {o.get('falls', '-')} | "
                 f"{f(o.get('torque_rate_rms'), 4)} | {f(o.get('effort_nm2'), 5)} |")
    if ev.get("baseline"):
        o = ev["baseline"]["overall"]
        L.append(f"| {ev['baseline']['controller']} (no actor) | - | 0 | {f(o.get('hip_rmse_rad'))} | {f(o.get('knee_rmse_rad'))} | "
                 f"{o.get('falls', '-')} | {f(o.get('torque_rate_rms'), 4)} | {f(o.get('effort_nm2'), 5)} |")
    L += ["", "RMSE: gait-mjx eval's per-cycle RMSE over the kept stable cycles, mean ± sd over subjects (nominal masses, "
          "the run's subjects).", "", "| fit | samples | train MSE | validation MSE | student walkers fallen |", "|---|---|---|---|---|"]
    for h in result["history"]:
        L.append(f"| {h['iteration']} | {h['samples']} | {h['train_mse']:.2e} | {h['val_mse']:.2e} | {h['student_walkers_fell'] if h['student_walkers_fell'] is not None else '-'} |")
    return "\n".join(L) + "\n"


def write_summary(out_dir: pathlib.Path, result: dict[str, Any]) -> None:
    from gait_mjx.export.onnx_export import json_safe
    from gait_mjx.io_atomic import write_text

    write_text(out_dir / "distill.json", json.dumps(json_safe(result), indent=1))
    write_text(out_dir / "distill.md", markdown(result))
