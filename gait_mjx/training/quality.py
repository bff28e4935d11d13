"""Quality measured inside training: the evaluation's per-cycle RMSE of the current actor, on the device.

    probe = make_quality_probe(cfg, subjects, trainer)       # builds the env and the jitted rollout once
    q = probe.evaluate(ts)           # QualityResult: quality/* (the actor) and quality_pd/* (plain PD) keys

What it runs is what ``gait-mjx eval`` runs for the nominal mass: the env config of
``gait_mjx.evaluation.rollouts.eval_env_config`` (phase-0 reset, no reset noise), no exploration noise, no
auto-reset, fallen walkers frozen (``rollouts.rollout_scan``, the same traced program), for
``rollout_steps`` control steps (2 transient + 10 kept cycles of the slowest subject + 2 strides).
The actor's parameters and normaliser are arguments of one jitted program (compiled once, at the first
call). Like ``gait-mjx eval`` it runs the policy slots and then the same walkers under plain PD (the action
times a 0/1 mask) in one batch, so every evaluation also gives PD's numbers. Its signals come to the host
once per evaluation and go through ``gait_mjx.evaluation.metrics.walker_metrics``, the function
``gait-mjx eval`` uses, with the same subject speed and stride time.

Equal to ``gait-mjx eval`` up to float rounding, not bit for bit: the evaluation bakes the actor's
parameters into its program as constants, this program takes them as arguments, and XLA rounds the two
differently in the last bit, and walking with contacts amplifies it (tests/training/test_quality.py: plain
PD, with no actor, agrees to the bit; the policy slots of a random actor within 1 % over 3.3 s). Over the
evaluation's ~17 s such differences grow: on the CPU, scaling a barely trained
actor's parameters by (1 + 1e-7) moved single subjects' hip RMSE by up to 0.017 rad (PD, which has no
actor, agrees exactly). A per-cycle RMSE of one deterministic rollout is therefore only as sharp as the
gait is stable; read single evaluations near the target with that in mind.

Slots: training ``t`` evaluates the subjects of ``training_subjects[t]`` (all subjects for one shared
training and for a sweep's members; its own subject for ``--per-subject``). ``pooled`` (per-subject runs)
makes the run's headline quality the mean over all trainings' slots (one controller set for the 5 subjects);
otherwise each training is a whole controller and the headline is the mean over trainings.

Per controller set: ``hip_rmse_rad`` / ``knee_rmse_rad`` = mean over subjects of each subject's mean
per-cycle RMSE (the evaluation's ``overall``; NaN if a subject had no stable cycle), ``falls`` = number
of subjects whose rollout fell, ``torque_rate_rms`` = mean over subjects of the torque-rate RMS over the kept
cycles (N*m/s, the evaluation's tables' sampling). ``reached`` = hip <= target, knee <= target, no fall, all
finite (the torque rate is logged, not a target). And at every evaluation, from the plain-PD walkers of the same
rollout: ``quality/smoother_than_pd``, how many of the ``quality/walkers`` subjects have a torque rate below plain
PD's (the smoothness goal's count; per training for a sweep), whether or not PD's own numbers are logged then.

With ``run.eval_mass_scales`` beyond 1.0 (e.g. 0.95,1,1.05) the same rollout also runs every subject at those
link-mass scales (the feedforward learnt at the nominal mass, as ``gait-mjx eval`` runs them), under the policy and
plain PD: ``quality/mass_worst_hip_pct`` / ``knee``, the largest RMSE change from a subject's nominal walker to it
at a scale within +-5 % (the evaluation's robustness goal, "worst subject"), and ``quality/mass_falls``. Every
headline number above stays the nominal walkers'. On a GPU the extra walkers cost little (the check is
latency-bound); on the CPU about their share of the walkers.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any, Callable, Sequence

import numpy as np

from gait_mjx.evaluation.metrics import (CycleConfig, change_pct, in_mass_claim, mean_rmse, torque_rate_all,
                                         track_worst_mass_change, walker_metrics)

SIGNALS = ("q", "q_ref", "torque_nm", "foot_contact", "done", "forward_velocity_mps")


@dataclasses.dataclass(frozen=True)
class QualityTarget:
    """Stop once every controller set reaches these (rad) with no fall; None = that joint not required."""

    hip_rmse_rad: float | None = None
    knee_rmse_rad: float | None = None

    @property
    def active(self) -> bool:
        return self.hip_rmse_rad is not None or self.knee_rmse_rad is not None


@dataclasses.dataclass
class QualityResult:
    record: dict[str, float]  # quality/<...> keys for metrics.jsonl / TensorBoard (headline + per subject)
    per_training: dict[str, list[float]]  # per training (several trainings only)
    reached: bool  # every controller set reached the target (False without a target)
    slots: list[dict[str, Any]]  # per slot: training, subject_id, the walker_metrics dict


def torque_rate_of(m: dict) -> float:
    """A walker's torque-rate RMS over its kept cycles (``metrics.torque_rate_all``), NaN without kept cycles (as the
    probe's RMSE)."""
    v = torque_rate_all(m)
    return math.nan if v is None else v


def overall(metrics: Sequence[dict]) -> dict[str, float]:
    """Mean over walkers of each walker's mean per-cycle hip / knee RMSE (NaN if one has none), falls, and the
    mean of their torque-rate RMS (``torque_rate_of``; NaN if one has none)."""
    def mean_of(j):
        v = [m["rmse_rad"][j][0] if m["rmse_rad"][j] is not None else math.nan for m in metrics]
        return float(np.mean(v)) if v else math.nan

    rates = [torque_rate_of(m) for m in metrics]
    return {"hip_rmse_rad": mean_of("hip"), "knee_rmse_rad": mean_of("knee"),
            "falls": float(sum(bool(m["fell"]) for m in metrics)),
            "torque_rate_rms": float(np.mean(rates)) if rates else math.nan}


def smoother_than_pd(policy: Sequence[dict], pd: Sequence[dict]) -> float:
    """How many walkers' torque-rate RMS is below plain PD's on the same walker (slot by slot; the smoothness goal's
    count; a walker without kept cycles under either controller does not count)."""
    return float(sum(torque_rate_of(a) < torque_rate_of(b) for a, b in zip(policy, pd)))


def reached(q: dict[str, float], target: QualityTarget) -> bool:
    if not target.active:
        return False
    for key, lim in (("hip_rmse_rad", target.hip_rmse_rad), ("knee_rmse_rad", target.knee_rmse_rad)):
        v = q[key]
        if not math.isfinite(v) or (lim is not None and v > lim):
            return False
    return q["falls"] == 0


class QualityProbe:
    """The jitted deterministic rollout of every training's subjects and the host-side metrics."""

    def __init__(self, env, actor_apply: Callable, num_trainings: int, training_subjects: Sequence[Sequence[int]],
                 normalize_observations: bool = True, n_steps: int | None = None, cycles: CycleConfig = CycleConfig(),
                 target: QualityTarget = QualityTarget(), pooled: bool = False, batched: bool | None = None,
                 device=None, program_key=None):
        """``env``: a WalkerEnv built with ``eval_env_config`` and mass scales (1.0,) (``make_quality_probe``);
        ``actor_apply(norm, params, obs)``; ``training_subjects[t]``: subject indices training t is
        evaluated on (the same count for every training); ``batched``: the actor parameters have a leading
        training axis (default: num_trainings > 1). ``program_key``: a hashable name of what the builder made
        this probe from (``gait_mjx.program_key``; ``make_quality_probe`` gives one), or None."""
        import jax
        import jax.numpy as jnp

        from gait_mjx.evaluation.rollouts import rollout_scan, rollout_steps

        self._program_key = program_key

        self.env = env
        self.num_trainings = int(num_trainings)
        self.batched = self.num_trainings > 1 if batched is None else bool(batched)
        subs = [list(map(int, s)) for s in training_subjects]
        if len(subs) != self.num_trainings or len({len(s) for s in subs}) != 1 or not subs[0]:
            raise ValueError(f"quality: training_subjects needs one equally long, non-empty list per training "
                             f"({self.num_trainings}), got {training_subjects!r}")
        self.cycles, self.target, self.pooled = cycles, target, bool(pooled)
        scales = [float(k) for k in env.mass_scales]
        n_sc = len(scales)
        nominal = [i for i, k in enumerate(scales) if abs(k - 1.0) < 1e-12]
        if not nominal:
            raise ValueError("quality: the probe's env needs the nominal mass scale 1.0")
        # per training: its subjects at the nominal mass, then at each other scale of the env (``mass_slots``);
        # ``row``: the slot's policy walker in the rollout (its plain-PD walker is ``n_rows`` further)
        comb, self.slots, self.mass_slots = [], [], []
        for t, ts in enumerate(subs):
            for si in nominal[:1] + [i for i in range(n_sc) if i != nominal[0]]:
                for s in ts:
                    slot = {"training": t, "subject_index": s, "subject_id": env.subjects[s].subject_id,
                            "mass_scale": scales[si], "row": len(comb)}
                    comb.append(s * n_sc + si)  # subject-major combinations
                    (self.slots if si == nominal[0] else self.mass_slots).append(slot)
        self.n_rows = len(comb)
        self.per_training = len(comb) // self.num_trainings  # walkers of one training (one policy half)
        self.n_steps = int(n_steps or rollout_steps([env.subjects[s].stride_time_s for s in sorted({x for ts in subs for x in ts})],
                                                    env.dt, cycles))
        comb2 = comb + comb  # policy slots, then the same walkers under plain PD (evaluate's layout)
        sys_v, in_axes = env.slot_sys(comb2)
        N, T, S = len(comb), self.num_trainings, self.per_training
        if env.uses_feedforward:  # the plain-PD slots run without the env's feedforward torque, as in eval
            from gait_mjx.evaluation.rollouts import per_slot_feedforward

            sys_v, in_axes = per_slot_feedforward(sys_v, in_axes, jnp.concatenate([jnp.ones(N), jnp.zeros(N)]))
        keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(0), int(c)) for c in comb2])  # as run_rollouts
        mask = jnp.concatenate([jnp.ones((N, 1), jnp.float32), jnp.zeros((N, 1), jnp.float32)])
        act_size = int(env.action_size)
        use_norm = bool(normalize_observations)
        batched_params = self.batched

        def program(params, stats, mask, sys_v, keys):
            def policy_actions(obs):
                st = stats if use_norm else None
                if batched_params:  # [2 T S, obs] -> [T, 2 S, obs]: each training acts on its slots
                    o = jnp.swapaxes(obs.reshape((2, T, S) + obs.shape[1:]), 0, 1).reshape((T, 2 * S) + obs.shape[1:])
                    a = jax.vmap(lambda p, s_, x: actor_apply(s_, p, x), in_axes=(0, 0 if use_norm else None, 0))(params, st, o)
                    a = jnp.swapaxes(a.reshape((T, 2, S, act_size)), 0, 1)
                else:
                    a = actor_apply(st, params, obs)
                return jnp.asarray(a, jnp.float32).reshape(2 * N, act_size)

            sig = rollout_scan(env, policy_actions, sys_v, in_axes, mask, keys, self.n_steps, record_qpos=False)
            return {k: sig[k] for k in SIGNALS}

        self._program = jax.jit(program)
        self._compiled = self._compiler = None  # compile()'s executable; set_compiler's
        self.device = device or jax.devices()[0]
        self._sys_v = jax.device_put(sys_v, self.device)
        self._keys = jax.device_put(keys, self.device)
        self._mask = jax.device_put(mask, self.device)

    def signals(self, actor_params, normalizer) -> dict[str, np.ndarray]:
        """Every slot's recorded signals {name: [2 N, T, ...]} on the host (one transfer): the N policy slots,
        then the same N walkers under plain PD."""
        import jax

        # committed to the probe's device: an uncommitted state (init's) and a committed one (an epoch's)
        # would be two cache keys, i.e. a second compilation
        if any(isinstance(x, jax.Array) and not x.is_fully_addressable for x in jax.tree.leaves((actor_params, normalizer))):
            from gait_mjx.agents.ddpg.sharding import tree_to_host  # a multi-host run: each process evaluates a copy

            actor_params, normalizer = tree_to_host((actor_params, normalizer))
        actor_params, normalizer = jax.device_put((actor_params, normalizer), self.device)
        if self._compiled is None and self._compiler is not None:
            self.compile(actor_params, normalizer, self._compiler)
        run = self._program if self._compiled is None else self._compiled
        out = run(actor_params, normalizer, self._mask, self._sys_v, self._keys)
        return {k: np.asarray(v) for k, v in jax.device_get(out).items()}

    def lower(self, actor_params, normalizer):
        """The probe's program lowered for parameters of these shapes (arrays or ``jax.ShapeDtypeStruct``s,
        e.g. ``trainer.abstract_state()``'s), placed as ``signals`` places them: ``jax.stages.Lowered``."""
        import jax

        def placed(x):
            return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=jax.sharding.SingleDeviceSharding(self.device))

        params, stats = jax.tree.map(placed, (actor_params, normalizer))
        return self._program.lower(params, stats, self._mask, self._sys_v, self._keys)

    def key(self, actor_params, normalizer):
        """The probe program's ``gait_mjx.program_key`` for parameters of these shapes, or None without a
        ``program_key``."""
        if self._program_key is None:
            return None
        from gait_mjx.program_key import program_key

        return program_key(("QualityProbe", self._program_key, self.n_steps), actor_params, normalizer, self._mask,
                           self._sys_v, self._keys)

    def compile(self, actor_params, normalizer, compiler: Callable | None = None):
        """Compile ``lower(...)`` ahead of time (``compiler(name, lower, key)`` may hand over one compiled
        elsewhere: ``gait_mjx.training.precompile``); ``signals`` then runs it. Returns the executable."""
        if compiler is None:
            self._compiled = self.lower(actor_params, normalizer).compile()
        else:
            self._compiled = compiler("probe", lambda: self.lower(actor_params, normalizer), self.key(actor_params, normalizer))
        return self._compiled

    def set_compiler(self, compiler: Callable | None) -> None:
        """The first ``signals`` compiles through ``compiler`` (``compile``) instead of jit's own compile."""
        self._compiler = compiler

    def metrics(self, signals: dict[str, np.ndarray], offset: int = 0, slots: Sequence[dict] | None = None) -> list[dict]:
        """``walker_metrics`` of every slot of ``slots`` (default the nominal-mass ones, ``self.slots``: what
        ``gait-mjx eval`` computes there); ``offset`` ``n_rows``: their plain-PD walkers."""
        out = []
        for slot in self.slots if slots is None else slots:
            subj = self.env.subjects[slot["subject_index"]]
            w = {k: v[offset + slot["row"]] for k, v in signals.items()}
            out.append(walker_metrics(w, self.env.dt, self.cycles, subject_speed_mps=subj.speed_mps,
                                      subject_stride_s=subj.stride_time_s))
        return out

    def evaluate(self, ts, pd: bool = True) -> QualityResult:
        """Quality of the actor in TrainingState ``ts`` (``quality/*``) and, with ``pd``, of plain PD on the
        same walkers (``quality_pd/*``, from the same rollout)."""
        t0 = time.monotonic()
        sig = self.signals(ts.actor_params, ts.normalizer)
        mets = self.metrics(sig)
        q = self.summarize(mets, "quality", 0.0)
        # plain PD runs in the same rollout (the action masked), so its walkers are always there to compare with
        mets_pd = self.metrics(sig, self.n_rows)
        self._count_smoother(q, mets, mets_pd)
        if self.mass_slots:
            self._mass_change(q, "quality", mets, self.metrics(sig, 0, self.mass_slots))
        if pd:
            q_pd = self.summarize(mets_pd, "quality_pd", 0.0)
            if self.mass_slots:
                self._mass_change(q_pd, "quality_pd", mets_pd, self.metrics(sig, self.n_rows, self.mass_slots))
            q.record.update(q_pd.record)
            q.per_training.update(q_pd.per_training)
        q.record.pop("quality_pd/eval_s", None)
        q.record["quality/eval_s"] = time.monotonic() - t0
        return q

    def controller_sets(self) -> list[list[int]]:
        """The slot indices of each controller set: all slots for one training or pooled per-subject trainings,
        else one list per training (whose numbers then also go under ``per_training``)."""
        if self.pooled or self.num_trainings == 1:
            return [list(range(len(self.slots)))]
        return [[i for i, s in enumerate(self.slots) if s["training"] == t] for t in range(self.num_trainings)]

    def _count_smoother(self, q: QualityResult, mets: list[dict], mets_pd: list[dict]) -> None:
        """``quality/smoother_than_pd``: walkers whose torque-rate RMS is below plain PD's (``smoother_than_pd``), of
        ``quality/walkers``, per controller set (the headline the mean over sets, as for the RMSE)."""
        sets = self.controller_sets()
        per = [smoother_than_pd([mets[i] for i in ix], [mets_pd[i] for i in ix]) for ix in sets]
        q.record["quality/smoother_than_pd"] = float(np.mean(per))
        q.record["quality/walkers"] = float(len(sets[0]))
        if len(sets) > 1:
            q.per_training["quality/smoother_than_pd"] = per

    def _mass_change(self, q: QualityResult, prefix: str, mets: list[dict], mets_mass: list[dict]) -> None:
        """``{prefix}/mass_worst_{hip,knee}_pct``: per controller set, the largest change of a subject's mean per-cycle
        RMSE from its nominal-mass walker (``mets``) to the same subject at a scale within the method's +-5 %
        (``mets_mass``, the ``mass_slots``; ``gait-mjx eval``'s "worst subject"); ``{prefix}/mass_falls``: walkers of
        those that fell. The headline is the mean over sets, as for the RMSE; per training for several."""
        worst: dict[str, list[float]] = {"hip": [], "knee": []}
        falls = []
        for ix in self.controller_sets():
            t = self.slots[ix[0]]["training"]
            nominal = {self.slots[i]["subject_id"]: mets[i] for i in ix}
            w: dict[str, float | None] = {}
            n_fell = 0
            for slot, m in zip(self.mass_slots, mets_mass):
                if (not self.pooled and slot["training"] != t) or not in_mass_claim(slot["mass_scale"]):
                    continue
                n_fell += bool(m["fell"])
                track_worst_mass_change(w, slot["mass_scale"], {
                    j: change_pct(mean_rmse(m, j), mean_rmse(nominal[slot["subject_id"]], j)) for j in worst})
            for j in worst:
                worst[j].append(math.nan if w.get(j) is None else w[j])
            falls.append(float(n_fell))
        for j in ("hip", "knee"):
            q.record[f"{prefix}/mass_worst_{j}_pct"] = float(np.mean(worst[j]))
        q.record[f"{prefix}/mass_falls"] = float(sum(falls))
        if len(falls) > 1:
            for j in ("hip", "knee"):
                q.per_training[f"{prefix}/mass_worst_{j}_pct"] = worst[j]
            q.per_training[f"{prefix}/mass_falls"] = falls

    def summarize(self, mets: list[dict], prefix: str = "quality", eval_s: float = 0.0) -> QualityResult:
        sets = [overall([mets[i] for i in ix]) for ix in self.controller_sets()]
        multi = len(sets) > 1  # several trainings, each its own controller set: per-training lists too
        head = {"hip_rmse_rad": float(np.mean([q["hip_rmse_rad"] for q in sets])),
                "knee_rmse_rad": float(np.mean([q["knee_rmse_rad"] for q in sets])),
                "falls": float(sum(q["falls"] for q in sets)),
                "torque_rate_rms": float(np.mean([q["torque_rate_rms"] for q in sets]))}
        ok = [reached(q, self.target) for q in sets]
        rec = {f"{prefix}/{k}": v for k, v in head.items()}
        rec[f"{prefix}/reached"] = float(all(ok)) if self.target.active else 0.0
        rec[f"{prefix}/eval_s"] = float(eval_s)
        per: dict[str, list[float]] = {}
        if multi:
            for k in ("hip_rmse_rad", "knee_rmse_rad", "falls", "torque_rate_rms"):
                per[f"{prefix}/{k}"] = [q[k] for q in sets]
            per[f"{prefix}/reached"] = [float(x) for x in ok]
        # per subject: over the trainings that evaluate it (mean; falls summed)
        for sid in dict.fromkeys(s["subject_id"] for s in self.slots):
            ms = [m for m, s in zip(mets, self.slots) if s["subject_id"] == sid]
            q = overall(ms)
            for k in ("hip_rmse_rad", "knee_rmse_rad", "torque_rate_rms"):
                rec[f"{prefix}/{sid}/{k}"] = q[k]
            rec[f"{prefix}/{sid}/fell"] = q["falls"]
            if multi:
                for k in ("hip_rmse_rad", "knee_rmse_rad", "torque_rate_rms"):
                    per[f"{prefix}/{sid}/{k}"] = [overall([m])[k] for m in ms]
                per[f"{prefix}/{sid}/fell"] = [overall([m])["falls"] for m in ms]
        slots = [{**s, "metrics": m} for s, m in zip(self.slots, mets)]
        return QualityResult(rec, per, bool(self.target.active and all(ok)), slots)


def make_quality_probe(cfg, subjects, trainer, n_steps: int | None = None, cycles: CycleConfig | None = None) -> QualityProbe:
    """The probe of a walker training (``gait_mjx.training.run.make_trainer``'s trainer): the run's subjects
    at nominal mass on the evaluation's env config; per-subject runs evaluate each training on its subject.
    ``cycles``: default the evaluation's with ``run.eval_keep_cycles`` kept cycles (10, as gait-mjx eval)."""
    if cycles is None:
        cycles = dataclasses.replace(CycleConfig(), keep_cycles=int(getattr(cfg.run, "eval_keep_cycles", 10)))
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.rollouts import eval_env_config

    # the feedforward depends on the config, not on the reset: the training env's is reused, not re-learnt
    env = WalkerEnv(eval_env_config(cfg.env), list(subjects), tuple(cfg.run.eval_mass_scales),
                    feedforward=trainer.env.feedforward_coeffs,
                    feedforward_adapt=trainer.env.feedforward_adapting)
    T = trainer.num_trainings
    per_subject = bool(cfg.run.per_subject) and len(subjects) > 1
    subs = [[t] for t in range(T)] if per_subject else [list(range(len(subjects)))] * T
    target = QualityTarget(cfg.run.stop_hip_rmse_rad, cfg.run.stop_knee_rmse_rad)
    key = ("make_quality_probe", env.program_key, repr(cfg), T, per_subject, bool(trainer.batched), repr(trainer.device))
    return QualityProbe(env, trainer.networks.actor_apply, T, subs, cfg.ddpg.normalize_observations, n_steps=n_steps,
                        cycles=cycles, target=target, pooled=per_subject, batched=trainer.batched, device=trainer.device,
                        program_key=key)


def check_quality_config(run) -> None:
    """One-line ConfigError naming the key for a bad in-training quality setting (before anything compiles)."""
    from gait_mjx.config import ConfigError

    if run.eval_every_epochs < 0:
        raise ConfigError(f"config key 'run.eval_every_epochs': must be >= 0 (0 = never), got {run.eval_every_epochs}")
    for key in ("stop_hip_rmse_rad", "stop_knee_rmse_rad"):
        v = getattr(run, key)
        if v is not None and not (math.isfinite(v) and v > 0):
            raise ConfigError(f"config key 'run.{key}': must be > 0 rad (or none), got {v}")
        if v is not None and run.eval_every_epochs <= 0:
            raise ConfigError(f"config key 'run.{key}': a quality target needs run.eval_every_epochs > 0 (it is measured there)")
