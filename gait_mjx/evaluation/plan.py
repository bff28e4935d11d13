"""What an evaluation runs, and the one function that runs it: ``run_plan(policy, plan)``.

    plan = eval_plan(subjects, trained_ids, mass_scales=(0.95, 1.0, 1.05))      # what gait-mjx eval runs
    plan = sweep_plan(subjects, kp_scales=(1, 2), kd_scales=(1,), seeds=(0,))    # what gait-mjx sweep runs
    rollouts = run_plan(policy, plan)        # one Rollout per harmonic count (one compiled program each)

``policy`` is anything with ``act(obs) -> action`` (batched, jit-able; None: no policy, PD alone),
``observation_size`` (None: not checked), ``env_config`` and ``subjects``: the trainer's ``TrainedPolicy``
(``evaluate.load_run``), a test's ``SimplePolicy``, or ``pd_only(env_config)``.

A plan is subjects x link-mass scales x PD gain sets x reset seeds under a set of controllers, for a number
of control steps; every axis is a batching axis of one rollout program, which runs the walkers in fixed
blocks so that none depends on the others (``rollouts.run_rollouts``).
``gait-mjx eval`` turns its rollouts into the report (``evaluate.evaluate``), ``gait-mjx sweep`` into one
row per walker (``sweep.sweep``).
"""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, Sequence

import numpy as np

from gait_mjx.evaluation.metrics import CycleConfig
from gait_mjx.evaluation.rollouts import (
    CONTROLLERS,
    ROLLOUT_BLOCK_SLOTS,
    Rollout,
    RolloutError,
    check_mass_scales,
    eval_env_config,
    policy_act_factory,
    rollout_steps,
    run_rollouts,
)

NOMINAL = 1.0
RESETS = ("deterministic", "noisy", "training")


class EvaluationError(ValueError):
    """An evaluation that cannot run as asked (no checkpoint, incompatible subjects, bad option)."""


@dataclasses.dataclass
class SimplePolicy:
    """A policy given by a function (tests; evaluating PD before a run exists)."""

    act: Callable | None
    observation_size: int | None
    env_config: Any
    subjects: list
    name: str = "simple"


def pd_only(env_config, subjects: Sequence = ()) -> SimplePolicy:
    """No policy: only the PD controllers run (``gait-mjx sweep`` without a run, e.g. to tune gains)."""
    return SimplePolicy(act=None, observation_size=None, env_config=env_config, subjects=list(subjects), name="pd")


@dataclasses.dataclass(frozen=True)
class EvalPlan:
    """What to run: every subject x mass scale (but ``nominal_only`` subjects at 1.0 alone) x gain set x seed,
    under each controller, for ``n_steps`` control steps."""

    subjects: tuple
    mass_scales: tuple[float, ...] = (NOMINAL,)
    nominal_only: frozenset = frozenset()  # subject ids run at the nominal mass only (held out: generalisation)
    gain_scales: tuple[tuple[float, float], ...] | None = None  # (kp, kd) factors on the env's gains; None: its own
    seeds: tuple[int, ...] = (0,)
    controllers: tuple[str, ...] | None = None  # None: policy and pd (+ pd_ff with a feedforward)
    n_steps: int | None = None  # None: enough for the cycles of the slowest subject (rollouts.rollout_steps)
    cycles: CycleConfig = CycleConfig()
    reset: str = "deterministic"  # phase 0, no noise | "noisy": phase 0, the config's noise | "training": as trained
    record_qpos: bool = True  # (for the video)
    # walkers share the system leaves equal across combinations (the training's layout, randomization_fn), else
    # every leaf is per slot (eval's and the in-training probe's layout: plain PD agrees between them to the bit);
    # the two round differently in the last bit, which contacts amplify over a rollout
    share_equal: bool = False
    # gait-mjx eval: after the main rollouts, the subjects run at every mass scale again from this many perturbed
    # starts (``perturbed_plan``; 0 = none)
    perturbed_starts: int = 0
    # gait-mjx eval --speed-scales: the subjects retimed to other treadmill speeds (``speeds.retimed_walkers``), run
    # after the main rollouts in rollouts of their own at the nominal mass (``speeds_plan``); none by default
    retimed: tuple = ()

    def __post_init__(self):
        if not self.subjects:
            raise EvaluationError("no subjects to evaluate")
        ids = [s.subject_id for s in self.retimed]
        twice = sorted({i for i in ids if ids.count(i) > 1} | ({s.subject_id for s in self.subjects} & set(ids)))
        if twice:
            raise EvaluationError(f"--speed-scales: the retimed walkers {twice} are given twice or are among the subjects "
                                  "(two scales that print alike, or a subject at that speed already)")
        check_perturbed_starts(self.perturbed_starts)
        if self.reset not in RESETS:
            raise EvaluationError(f"reset {self.reset!r}: expected one of {RESETS}")
        if self.n_steps is not None and int(self.n_steps) < 1:
            raise RolloutError(f"--steps {self.n_steps}: control steps per rollout must be >= 1 (omit it for enough for the cycles)")
        for c in self.controllers or ():
            if c not in CONTROLLERS:
                raise RolloutError(f"unknown controller {c!r}; expected one of {CONTROLLERS}")


def eval_plan(subjects: Sequence, trained_ids: Sequence[str] = (), mass_scales: Sequence[float] | None = None,
              cycles: CycleConfig = CycleConfig(), n_steps: int | None = None, deterministic_reset: bool = True,
              perturbed_starts: int = 0, retimed: Sequence = ()) -> EvalPlan:
    """``gait-mjx eval``'s plan: the trained subjects at every mass scale (robustness; the nominal one always
    added, default ``default_mass_scales()``), the others (held out) at the nominal one; policy, plain PD
    and PD + feedforward. ``perturbed_starts``: see ``perturbed_plan``; ``retimed``: see ``speeds_plan``."""
    if not subjects:
        raise EvaluationError("no subjects to evaluate")
    scales = check_mass_scales(default_mass_scales() if mass_scales is None else mass_scales)
    if NOMINAL not in scales:
        scales = tuple(sorted(scales + (NOMINAL,)))
    trained = set(trained_ids)
    held_out = frozenset(s.subject_id for s in subjects if trained and s.subject_id not in trained)
    return EvalPlan(tuple(subjects), scales, held_out, cycles=cycles, n_steps=n_steps,
                    reset="deterministic" if deterministic_reset else "training", perturbed_starts=perturbed_starts,
                    retimed=tuple(retimed))


def check_perturbed_starts(n) -> int:
    """The number of perturbed starts (``--perturbed-starts``): an integer >= 0."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 0:
        raise EvaluationError(f"--perturbed-starts {n!r}: the number of perturbed starts must be an integer >= 0 (0 = off)")
    return int(n)


def perturbed_plan(plan: EvalPlan) -> EvalPlan | None:
    """The perturbed starts of ``plan`` (``gait-mjx eval --perturbed-starts N``): its subjects that run at every
    mass scale (the trained ones, not the held-out ``nominal_only``) at its mass scales under its controllers,
    from ``plan.perturbed_starts`` starts of the env config's own reset (``reset="training"``: its random phase
    and reset noise) with seeds 1..N; the rest of the plan as it is (cycles, steps, layout), as ``sweep_plan``
    with ``seeds`` and a noisy reset. None when there are no perturbed starts, no such subject, or no mass scale
    but the nominal one (nothing to compare)."""
    n = check_perturbed_starts(plan.perturbed_starts)
    subjects = tuple(s for s in plan.subjects if s.subject_id not in plan.nominal_only)
    if n == 0 or not subjects or len(plan.mass_scales) < 2:
        return None
    return dataclasses.replace(plan, subjects=subjects, nominal_only=frozenset(), seeds=tuple(range(1, n + 1)),
                               reset="training", record_qpos=False, perturbed_starts=0, retimed=())


def heldout_perturbed_plan(plan: EvalPlan) -> EvalPlan | None:
    """The held-out subjects of ``plan`` (its ``nominal_only``) from the same perturbed starts as ``perturbed_plan``'s
    (seeds 1..N, the env config's own reset), at the nominal mass only (no mass robustness is claimed for them):
    their tracking and smoothness over starts. Their own rollouts, apart from the training subjects' (whose numbers
    then do not depend on them). None without perturbed starts or held-out subjects."""
    n = check_perturbed_starts(plan.perturbed_starts)
    subjects = tuple(s for s in plan.subjects if s.subject_id in plan.nominal_only)
    if n == 0 or not subjects:
        return None
    return dataclasses.replace(plan, subjects=subjects, mass_scales=(NOMINAL,), nominal_only=frozenset(),
                               seeds=tuple(range(1, n + 1)), reset="training", record_qpos=False, perturbed_starts=0,
                               retimed=())


def speeds_plan(plan: EvalPlan) -> EvalPlan | None:
    """The retimed walkers of ``plan`` (its ``retimed``: ``gait-mjx eval --speed-scales``) at the nominal mass only
    (no mass robustness is claimed at other speeds), from the main rollouts' start (its reset, seeds, cycles and
    steps) under its controllers, in rollouts of their own: none of the other numbers then depends on them (the
    length of a rollout is that of its slowest subject). No video, so no qpos. None without retimed walkers."""
    if not plan.retimed:
        return None
    return dataclasses.replace(plan, subjects=plan.retimed, mass_scales=(NOMINAL,), nominal_only=frozenset(),
                               record_qpos=False, perturbed_starts=0, retimed=())


def sweep_plan(subjects: Sequence, controllers: Sequence[str] = ("policy", "pd"), mass_scales: Sequence[float] = (NOMINAL,),
               kp_scales: Sequence[float] = (1.0,), kd_scales: Sequence[float] = (1.0,), seeds: Sequence[int] = (0,),
               cycles: CycleConfig = CycleConfig(), n_steps: int | None = None, noisy_reset: bool = False) -> EvalPlan:
    """``gait-mjx sweep``'s plan: every subject x mass scale x (kp, kd) factor pair x seed; the training's layout."""
    kp = check_factors("kp scale", kp_scales)
    kd = check_factors("kd scale", kd_scales)
    return EvalPlan(tuple(subjects), check_mass_scales(mass_scales), gain_scales=tuple((a, b) for a in kp for b in kd),
                    seeds=tuple(int(s) for s in seeds), controllers=tuple(controllers), n_steps=n_steps, cycles=cycles,
                    reset="noisy" if noisy_reset else "deterministic", record_qpos=False, share_equal=True)


def check_factors(name: str, values: Sequence[float]) -> tuple[float, ...]:
    out = []
    for v in values:
        f = float(v)
        if not np.isfinite(f) or f < 0:
            raise RolloutError(f"{name}: {v!r} must be a factor >= 0 on the env's gains")
        out.append(f)
    if not out:
        raise RolloutError(f"{name}: give at least one factor")
    return tuple(out)


DEFAULT_MASS_SCALES_CPU = (0.9, 0.95, 1.0, 1.05, 1.1)
DEFAULT_MASS_SCALES_GPU = (0.9, 0.925, 0.95, 0.975, 1.0, 1.025, 1.05, 1.075, 1.1)


def default_mass_scales() -> tuple[float, ...]:
    import jax

    return DEFAULT_MASS_SCALES_GPU if jax.default_backend() == "gpu" else DEFAULT_MASS_SCALES_CPU


def plan_env_config(env_config, reset: str):
    """The env config the plan's rollouts run on (``EvalPlan.reset``)."""
    if reset == "training":
        return env_config
    cfg = eval_env_config(env_config, deterministic_reset=True)
    if reset == "noisy":
        cfg = dataclasses.replace(cfg, reset=dataclasses.replace(env_config.reset, random_phase=False))
    return cfg


def groups_by_harmonics(subjects: Sequence) -> list[list]:
    """Subjects grouped by their reference's harmonic count (one env, one compiled program per group)."""
    g: dict[int, list] = {}
    for s in subjects:
        g.setdefault(s.harmonics, []).append(s)
    return list(g.values())


def check_compatible(env, policy) -> None:
    if policy.observation_size is not None and int(env.observation_size) != int(policy.observation_size):
        raise EvaluationError(
            f"subjects {[s.subject_id for s in env.subjects]}: the env gives observations of size {env.observation_size}, "
            f"the policy takes {policy.observation_size} (a different env config, e.g. driven ankles); evaluate them "
            f"with a policy trained on a matching env"
        )


def run_plan(policy, plan: EvalPlan, log: Callable[[str], None] = print, prefix: str = "eval",
             feedforward: dict | None = None, feedforward_adapt: dict | None = None) -> list[Rollout]:
    """The plan's rollouts of ``policy``: one ``Rollout`` (slots with subject, mass scale, controller, gain set
    and seed) per harmonic count of the subjects. ``feedforward``: {subject_id: coefficients} already learnt
    for this env config (``feedforward_of`` earlier rollouts; the env learns the others); ``feedforward_adapt``:
    {subject_id: whether it adapts online} of those (``feedforward_adapt_of``)."""
    from gait_mjx.envs.walker_env import WalkerEnv

    env_cfg = plan_env_config(policy.env_config, plan.reset)
    act_factory = None if policy.act is None else policy_act_factory(policy)
    out = []
    for group in groups_by_harmonics(plan.subjects):
        env = WalkerEnv(env_cfg, group, plan.mass_scales, feedforward=feedforward, feedforward_adapt=feedforward_adapt)
        check_compatible(env, policy)
        combos = [c for c, (si, k) in enumerate(env.combinations) if k == NOMINAL or group[si].subject_id not in plan.nominal_only]
        steps = int(plan.n_steps) if plan.n_steps else rollout_steps([s.stride_time_s for s in group], env.dt, plan.cycles)
        ctrls = plan.controllers or (("policy", "pd") + (("pd_ff",) if env.uses_feedforward else ()))
        gains = None
        if plan.gain_scales is not None:
            kp, kd = np.asarray(env.sys.kp), np.asarray(env.sys.kd)
            gains = [(kp * a, kd * b) for a, b in plan.gain_scales]
        axes = "".join(f" x {n} {what}" for n, what in ((len(gains or ()), "gain sets"), (len(plan.seeds), "seeds")) if n > 1)
        walkers = len(combos) * len(ctrls) * len(gains or (None,)) * len(plan.seeds)
        log(f"{prefix}: {len(group)} subject(s), {len(combos)} subject x mass-scale combinations x {len(ctrls)} controllers{axes} = "
            f"{walkers} walkers, {steps} steps ({steps * env.dt:.1f} s) in blocks of {ROLLOUT_BLOCK_SLOTS}")
        t0 = time.time()
        out.append(run_rollouts(env, None, steps, controllers=ctrls, gains=gains, seeds=plan.seeds, record_qpos=plan.record_qpos,
                                act_factory=act_factory, combinations=combos, share_equal=plan.share_equal))
        log(f"{prefix}: rollouts done in {time.time() - t0:.1f} s")
    return out


def feedforward_of(rollouts: Sequence[Rollout]) -> dict | None:
    """{subject_id: feedforward coefficients} of the envs of ``rollouts`` (None where they have none): the
    same feedforward for later rollouts of those subjects, without learning it again."""
    ff: dict = {}
    for r in rollouts:
        if getattr(r.env, "uses_feedforward", False):
            ff.update(r.env.feedforward_coeffs)
    return ff or None


def feedforward_adapt_of(rollouts: Sequence[Rollout]) -> dict | None:
    """{subject_id: whether its feedforward adapts online} of the envs of ``rollouts`` (beside ``feedforward_of``)."""
    out: dict = {}
    for r in rollouts:
        if getattr(r.env, "uses_feedforward", False):
            out.update(r.env.feedforward_adapting)
    return out or None
