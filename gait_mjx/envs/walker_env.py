"""The MJX environment of the subject-scaled walker: PD tracking of the reference gait plus a residual.

``WalkerEnv(config, subjects, mass_scales=(1.0,))`` is an unbatched ``brax.envs.base.Env``. Its ``sys``
attribute is a :class:`WalkerSys` pytree (MJX model + reference + scales) of one walker, so brax's
``brax.envs.wrappers.training.wrap(env, episode_length, randomization_fn=env.randomization_fn(n))``
batches it over subjects x link-mass scales (slot i -> combination i % n_combinations, combinations
ordered subject-major: (s0, k0), (s0, k1), ..., (s1, k0), ...).

Control step (``sim.control_dt_s``, default 0.01 s = 100 Hz) = ``sim.substeps`` physics steps
(``sim.timestep_s``, default 0.002 s). The action (the DDPG residual) is held over the control step;
the PD law is re-evaluated at every physics step on the reference at the sub-step's phase
(``control.pd_at_physics_rate``; the robot's low-level loop), else held too.

Action
======
=============  ========================================================================================
a [n_act]      in [-1, 1] (clipped); n_act = 4: hip_r, knee_r, hip_l, knee_l (+ ankle_r, ankle_l when
               ``model.ankle_driven``). Torque = clip(PD + [gravity comp] + residual_scale_nm * a, +-limit)
=============  ========================================================================================

Observation (``observation_size`` = 30 + n_act; angles rad, rates rad/s, heights m, speeds m/s)
============  ===  ======================================================================================
slice         n    content
============  ===  ======================================================================================
0:4           4    q of hip_r, knee_r, hip_l, knee_l (the method's state)
4:8           4    0.1 * dq of the same joints
8:10          2    q of ankle_r, ankle_l
10:12         2    0.1 * dq of the ankles
12:14         2    sin(2 pi phase), cos(2 pi phase)
14:18         4    reference q of hip_r, knee_r, hip_l, knee_l at the phase
18:22         4    0.1 * reference dq of the same
22:24         2    trunk pitch, 0.1 * trunk pitch rate
24            1    hip (pelvis) height / standing leg length
25:27         2    pelvis forward and vertical velocity
27:29         2    foot contact flags (right, left): heel or toe sphere within 5 mm of the floor
29            1    the subject's walking speed (target of r_speed)
30:30+n_act   n    previous action
============  ===  ======================================================================================

Reward (per control step; terms and default scales in ``gait_mjx.envs.rewards``)
    Q = r_speed - p_trunk + r_survival - p_zhip - p_za - p_pd - p_effort (Eq. 27; p_effort Eq. 28);
    ``state.metrics["reward/<term>"]`` holds each signed, scaled contribution (they sum to the reward).
    p_zhip / p_za compare with ``WalkerSys.height_coeffs``: by default (``height_reference="model"``) the
    walker's own hip/ankle heights in the reference pose with the lowest heel/toe on the floor.

Reset (reference state initialisation)
    phase ~ U[0, 1) (``reset.random_phase``; else 0); joint angles (hip, knee, ankle, trunk pitch) and
    rates = the reference at that phase + U(+-reset.noise_q_rad) / U(+-reset.noise_dq_radps); root height
    such that the lowest heel/toe sphere touches the floor; root velocity (``reset.root_velocity``):
    "stance_foot" (default) sets it so that the lowest heel/toe point is at rest (consistent with the
    reference joint rates: the stance foot does not slide and the first step has no impact), "speed"
    sets the forward velocity to the subject's speed and the vertical one to the reference hip-height
    rate. Body-weight support, if any, is set here.

Termination (``state.done``; truncation at 10 s is brax's EpisodeWrapper's, kept in ``info["truncation"]``)
    - hip height < ``termination.min_hip_height_frac`` * standing leg length (default 0.6), or
    - |trunk pitch| > ``termination.max_trunk_pitch_rad`` (default 0.8 rad), or
    - a non-foot body at the ground: a knee or the head below ``termination.min_body_height_m`` (0.1 m), or
    - a non-finite position or velocity (observation and reward are then zeroed).

state.info: ``phase`` (at the next step's start), ``prev_action``, ``torque`` (N*m, last physics step),
``torque_mean`` (N*m, its mean over the control step's physics steps), ``torque_rate_sq_physics`` ((N*m/s)^2, the mean
over the step of the squared physics-rate torque rate, ``physics_rate_sq``; the evaluation's samplings of smoothness),
``carriage_force`` (N, the treadmill's fore-aft hold on the pelvis after the step; 0 without it),
``q_ref``/``dq_ref`` [7] (JOINTS order, at ``phase``), ``subject_index``, ``mass_scale``, ``rng``; with the
online adaptation on, ``ff_adapt`` [n_act, 2H+1] (N*m, the feedforward in force; the ILC's at reset); with
``control.sensing_delay_steps`` = k > 0, ``sensed`` [k, 2, n_act] (rad, rad/s: the actuated joints' angles and
rates of the k physics steps before the next one, oldest first; the PD reads the oldest, so it acts on the state
of k physics steps ago, a robot's sensing and bus delay; the start state at reset). The observation and the
reward read the present state.

Body-weight support (``support.fraction``, 0 = off): a constant vertical force fraction * m * g applied
(``xfrc_applied``) at the trunk's (HAT's) centre of mass, as a constant-force harness unloads a patient.
Optionally the harness also holds the trunk upright: a pitch torque -k * pitch - c * pitch_rate
(``support.pitch_stiffness_nm_per_rad``, ``support.pitch_damping_nms_per_rad``; 0 = off), updated
every physics step. Both are off by default.

The rest of the rig (``gait_mjx.envs.rig``, applied by ``apply_rig`` before every physics step; off by
default, on in the named configs): the treadmill (``treadmill.enabled``: the pelvis carried fore-aft at the
belt speed by a stiff spring-damper on root_x, free vertically; ``state.info["carriage_force"]``), the support's
vertical damper (``support.vertical_damping_ns_per_m_per_kg``: -c * v_z on root_z, so an unloaded walker's push-off
does not throw it off the belt) and elastic foot lifters (``lifter.*``: a one-sided dorsiflexion torque on each ankle).

Feedforward (``control.feedforward_iterations`` > 0): a torque of the gait phase per subject,
``WalkerSys.ff_coeffs`` (Fourier, N*m), learnt when the env is built by iterative learning control on the
MuJoCo C twin (``gait_mjx.envs.feedforward``) and added to PD: torque = clip(PD + ff(phase) + residual).
With ``control.feedforward_check_s`` > 0 the kept ILC iteration is the one that tracks best on this MJX
walker itself (``check_on_mjx``, one batched rollout; near-equals there ranked by the C twin), not on the C
twin alone. What each ILC iteration fits is ``control.feedforward_signal`` ("applied": the applied torque per
control step; "undelayed", the named configs': the law's torque on the joints' present state per physics step,
which under a sensing delay drives the true error, not the sensed one, to zero) with its labels moved
``control.feedforward_lead_s`` earlier. With ``control.feedforward_adapt_per_cycle`` > 0 (0.25 in the named configs: ``docs/envs.md``) the
feedforward also adapts while walking, by feedback-error learning at every physics step
(``gait_mjx.control.adaptation``) on the signal ``control.feedforward_signal`` names ("applied": the loop's PD
torque; "undelayed": the PD on the delay-aligned error, learnt ``feedforward_lead_s`` earlier), from the ILC's
at every reset, at the walker's own gain ``WalkerSys.ff_adapt_per_cycle`` (0 on the plain-PD slots of a batched
rollout, and for a subject whose MJX check kept plain PD held: ``feedforward_adapting``).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Mapping, Sequence

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from brax.envs.base import Env, State
from flax import struct
from mujoco import mjx

from gait_mjx.control.adaptation import adapt_feedforward, adapt_step_size, adaptation_started, aligned_phases, aligned_signal
from gait_mjx.control.pd import compose_torque, leg_gravity_torque, pd_torque
from gait_mjx.data.fourier import fourier_eval, fourier_eval_np
from gait_mjx.data.reference import GaitReference, ReferenceError, SubjectReference, reference_state
from gait_mjx.envs import rewards as R
from gait_mjx.envs import rig
from gait_mjx.envs.anthropometry import body_segments
from gait_mjx.envs.walker_model import WalkerLayout, actuated_names, build_model, walker_layout


from gait_mjx.envs.walker_config import (  # noqa: F401  (re-exported: the env's options live there)
    EnvConfigError,
    FootLifterConfig,
    ResetConfig,
    SupportConfig,
    TerminationConfig,
    TreadmillConfig,
    WalkerEnvConfig,
    default_env_config,
)


@struct.dataclass
class WalkerSys:
    """Everything per walker that brax's DomainRandomizationVmapWrapper swaps: model, reference, scales, gains.

    The PD gains and torque limits are per walker too (all walkers of an env share the config's), so a gain
    sweep is one more batching axis of ``kp`` / ``kd`` (``gait_mjx.evaluation.rollouts``)."""

    model: mjx.Model
    ref: GaitReference
    mass_scale: jax.Array
    subject_index: jax.Array
    leg_length_m: jax.Array
    body_mass_kg: jax.Array  # of the (scaled) model
    height_coeffs: jax.Array  # [3, 2H+1] Fourier coefficients of (hip, ankle_r, ankle_l) heights used by the reward
    ff_coeffs: jax.Array  # [n_act, 2H_ff+1] feedforward torque of the phase (N*m; gait_mjx.envs.feedforward), 0 if off
    ff_adapt_per_cycle: jax.Array  # online adaptation's gain per stride (control.feedforward_adapt_per_cycle; 0 = held fixed)
    kp: jax.Array  # [n_act] PD stiffness (N*m/rad), actuator order
    kd: jax.Array  # [n_act] PD damping (N*m*s/rad)
    torque_limit_nm: jax.Array  # [n_act] symmetric torque limit (N*m)


# Static fields of mjx.Model that may differ between subjects but are unused by this model (no height
# fields); unified to their element-wise maximum so that all walkers share one pytree structure.
_UNIFIABLE_STATIC = ("geom_rbound_hfield",)


def _unify_static(models: list[mjx.Model]) -> list[mjx.Model]:
    def walk(objs):
        first = objs[0]
        changes = {}
        for f in dataclasses.fields(first):
            vals = [getattr(o, f.name) for o in objs]
            v0 = vals[0]
            if dataclasses.is_dataclass(v0) and not isinstance(v0, type):
                new = walk(vals)
                if new is not None:
                    changes[f.name] = new
            elif isinstance(v0, np.ndarray) and not isinstance(v0, jax.Array):
                if any(v.shape != v0.shape or not np.array_equal(v, v0) for v in vals[1:]):
                    if f.name not in _UNIFIABLE_STATIC:
                        raise EnvConfigError(f"walker models differ in static field {f.name!r}; they cannot share one batch")
                    changes[f.name] = [np.maximum.reduce(vals)] * len(vals)
        if not changes:
            return None
        return [o.replace(**{k: (v[i] if isinstance(v, list) else v[i]) for k, v in changes.items()}) for i, o in enumerate(objs)]

    out = walk(models)
    return models if out is None else out


# a heel / toe sphere this close to the floor (m) is in contact (the eval's foot strikes, WalkerEnv._foot_contact)
CONTACT_GAP_M = 0.005

# WalkerSys leaves that the feedforward's learning and its MJX check fill in per subject (WalkerEnv.slot_sys batches them)
LEARNT_SYS_LEAVES = ("ff_coeffs", "ff_adapt_per_cycle")


class WalkerEnv(Env):
    """Planar walker tracking a subject's reference gait (see the module docstring for the tables)."""

    def __init__(self, config: WalkerEnvConfig, subjects: Sequence[SubjectReference], mass_scales: Sequence[float] = (1.0,),
                 feedforward: Mapping[str, np.ndarray] | None = None, compiler: Callable | None = None,
                 feedforward_adapt: Mapping[str, bool] | None = None):
        """``feedforward``: {subject_id: coeffs [n_act, 2H+1] N*m} already learnt for this config (another env's
        ``feedforward_coeffs``, e.g. the training env's for the quality probe); subjects not in it are learnt.
        ``feedforward_adapt``: {subject_id: whether its feedforward adapts online} of those (another env's
        ``feedforward_adapting``; a subject not in it adapts as the config says).
        ``compiler(name, lower, key)``: compiles the MJX check of the ILC's iterations (default: here and now,
        ``feedforward.compile_lowered``; ``gait_mjx.training.precompile`` hands over one compiled meanwhile)."""
        config.validate()
        if not subjects:
            raise EnvConfigError("WalkerEnv: no subjects given")
        mass_scales = tuple(float(k) for k in mass_scales)
        if not mass_scales or any(not (0.5 <= k <= 1.5) for k in mass_scales):
            raise EnvConfigError(f"WalkerEnv: mass_scales {mass_scales!r} must each lie in 0.5..1.5")
        for s in subjects:
            s.validate(where="WalkerEnv")
            if s.harmonics < config.min_harmonics:
                raise ReferenceError(
                    f"WalkerEnv: subject {s.subject_id!r} has {s.harmonics} harmonics; at least "
                    f"min_harmonics = {config.min_harmonics} are needed for a gait cycle"
                )
        hs = {s.harmonics for s in subjects}
        if len(hs) != 1:
            raise ReferenceError(f"WalkerEnv: subjects have different harmonic counts {sorted(hs)}")
        self.config = config
        self.subjects = list(subjects)
        self.mass_scales = mass_scales
        self._actuated = actuated_names(config.model)
        self._n_act = len(self._actuated)
        kp, kd, limit = config.control.gains(config.model.ankle_driven)

        self.mj_models: list[mujoco.MjModel] = []
        self.combinations: list[tuple[int, float]] = []
        segs = []
        for i, s in enumerate(self.subjects):
            seg = body_segments(s.height_m, s.mass_kg, where=f"subject {s.subject_id!r}")
            for k in mass_scales:
                self.mj_models.append(
                    build_model(seg, config.model, config.sim, mass_scale=k, name="walker",
                                torque_limits_nm=config.control.torque_limits())
                )
                self.combinations.append((i, k))
                segs.append(seg)
        self.layout: WalkerLayout = walker_layout(self.mj_models[0], self._actuated)
        self._radius = float(config.model.contact_radius_m)
        self._dt = float(config.sim.control_dt_s)
        self._substeps = config.sim.substeps
        self._phys_dt = float(config.sim.timestep_s)

        mjx_models = _unify_static([mjx.put_model(m, impl="jax") for m in self.mj_models])
        if config.height_reference == "model":
            hcoeffs = [self._model_heights(c) for c in range(len(self.combinations))]
        else:
            hcoeffs = [np.asarray(self.subjects[i].height_coeffs) for i, _ in self.combinations]
        refs = [GaitReference.from_subject(s) for s in self.subjects]
        self._sys_list = [
            WalkerSys(
                model=mjx_models[c],
                ref=refs[i],
                mass_scale=jnp.asarray(k, jnp.float32),
                subject_index=jnp.asarray(i, jnp.int32),
                leg_length_m=jnp.asarray(segs[c].leg_length_m, jnp.float32),
                body_mass_kg=jnp.asarray(float(self.mj_models[c].body_mass.sum()), jnp.float32),
                height_coeffs=jnp.asarray(hcoeffs[c], jnp.float32),
                ff_coeffs=jnp.zeros((self._n_act, 2 * config.control.feedforward_harmonics + 1), jnp.float32),
                ff_adapt_per_cycle=jnp.asarray(config.control.feedforward_adapt_per_cycle, jnp.float32),
                kp=kp, kd=kd, torque_limit_nm=limit,
            )
            for c, (i, k) in enumerate(self.combinations)
        ]
        self.sys = self._sys_list[0]
        self.feedforward_results: dict = {}
        self.feedforward_timing_s: dict[str, float] = {}  # wall time of the start states ("start_s"), the ILC ("ilc_s") and the MJX check ("check_s")
        if self.uses_feedforward:
            self._learn_feedforward(dict(feedforward or {}), compiler, dict(feedforward_adapt or {}))

    # ------------------------------------------------------------------ feedforward (gait_mjx.envs.feedforward)
    @property
    def uses_feedforward(self) -> bool:
        return self.config.control.feedforward_iterations > 0

    @property
    def program_key(self) -> tuple:
        """What this env's traced programs depend on besides their arguments (``gait_mjx.program_key``): the
        config, the subjects and the mass scales. Everything learnt or measured per walker (the feedforward,
        the reference, the scales) is in its ``WalkerSys``, an argument of the programs, not a constant."""
        return ("WalkerEnv", repr(self.config), tuple(s.subject_id for s in self.subjects), self.mass_scales)

    @property
    def sensing_delay_steps(self) -> int:
        """Physics steps by which the PD's joint angles and rates lag the state (``control.sensing_delay_steps``;
        state.info["sensed"] holds them when > 0)."""
        return int(self.config.control.sensing_delay_steps)

    @property
    def uses_feedforward_adaptation(self) -> bool:
        """Whether the feedforward adapts online (``control.feedforward_adapt_per_cycle`` > 0; state.info["ff_adapt"])."""
        return self.uses_feedforward and self.config.control.adapts_feedforward

    @property
    def feedforward_coeffs(self) -> dict[str, np.ndarray]:
        """{subject_id: the feedforward coefficients [n_act, 2H+1] N*m of its walkers} (zeros without one)."""
        out = {}
        for c, (i, _) in enumerate(self.combinations):
            out.setdefault(self.subjects[i].subject_id, np.asarray(self._sys_list[c].ff_coeffs))
        return out

    @property
    def feedforward_adapting(self) -> dict[str, bool]:
        """{subject_id: whether its feedforward adapts online} (False everywhere without the adaptation; False
        for a subject whose MJX check kept plain PD held, ``FeedforwardResult.adapt``)."""
        out = {}
        for c, (i, _) in enumerate(self.combinations):
            out.setdefault(self.subjects[i].subject_id,
                           bool(self.uses_feedforward_adaptation and float(self._sys_list[c].ff_adapt_per_cycle) > 0))
        return out

    def nominal_combination(self, subject_index: int) -> int:
        """The combination of subject ``subject_index`` whose mass scale is nearest 1 (where its ILC runs)."""
        combos = [c for c, (si, _) in enumerate(self.combinations) if si == subject_index]
        return min(combos, key=lambda c: abs(self.combinations[c][1] - 1.0))

    def feedforward_twin(self) -> "WalkerEnv":
        """The env the ILC runs in (on the MuJoCo C twin): this config without a feedforward, a deterministic
        phase-0 reset, the same subjects and mass scales."""
        cfg = self.config
        plain = dataclasses.replace(
            cfg, control=dataclasses.replace(cfg.control, feedforward_iterations=0, feedforward_adapt_per_cycle=0.0),
            reset=dataclasses.replace(cfg.reset, random_phase=False, noise_q_rad=0.0, noise_dq_radps=0.0))
        return WalkerEnv(plain, self.subjects, self.mass_scales)

    def feedforward_start_states(self, combinations: Sequence[int], twin: "WalkerEnv | None" = None) -> list[State]:
        """Where the ILC and the MJX check start on each combination: the twin's deterministic phase-0 reset
        (``twin``: this env's ``feedforward_twin()``, built if not given), one jitted reset for all, waited for."""
        twin = self.feedforward_twin() if twin is None else twin
        reset = jax.jit(twin.reset_with_sys)
        out = [reset(twin.combination_sys(c), jax.random.PRNGKey(0)) for c in combinations]
        jax.block_until_ready(out)
        return out

    def feedforward_check_combinations(self, subject_indices: Sequence[int]) -> list[int]:
        """The combination of every slot of the MJX check (``feedforward.keep_best_on_mjx``) of these subjects:
        each subject's nominal walker once per ILC iteration (0 = plain PD included), then, with the online
        adaptation on, once more per subject (plain PD held)."""
        n = self.config.control.feedforward_iterations + 1
        combos = [self.nominal_combination(i) for i in subject_indices for _ in range(n)]
        if self.uses_feedforward_adaptation:
            combos += [self.nominal_combination(i) for i in subject_indices]
        return combos

    def _learn_feedforward(self, known: dict[str, np.ndarray], compiler: Callable | None = None,
                           known_adapt: dict[str, bool] | None = None) -> None:
        """Every subject's feedforward into its walkers: ``feedforward.learn_subjects`` (ILC on the nominal walker,
        the MJX check) for the subjects not in ``known``; those in it take its coefficients (checked for shape)
        and, from ``known_adapt``, whether they adapt. A subject whose check kept plain PD held
        (``FeedforwardResult.adapt`` False) gets the adaptation's gain 0 on its walkers."""
        shape = (self._n_act, 2 * self.config.control.feedforward_harmonics + 1)
        for sid, ff in known.items():
            if np.shape(ff) != shape or not np.all(np.isfinite(ff)):
                raise EnvConfigError(f"WalkerEnv: feedforward of subject {sid!r} must be finite with shape {shape} "
                                     f"(control.feedforward_harmonics), got {np.shape(ff)}")
        todo = [i for i, s in enumerate(self.subjects) if s.subject_id not in known]
        learnt = {i: known[s.subject_id] for i, s in enumerate(self.subjects) if s.subject_id in known}
        if todo:
            from gait_mjx.envs.feedforward import learn_subjects

            results, timing = learn_subjects(self, todo, compiler)
            self.feedforward_timing_s.update(timing)
            for i, res in results.items():
                self.feedforward_results[self.subjects[i].subject_id] = res
                learnt[i] = res.coeffs
        adapts = {i: (known_adapt or {}).get(s.subject_id, True) for i, s in enumerate(self.subjects)}
        adapts.update({i: bool(self.feedforward_results[self.subjects[i].subject_id].adapt) for i in todo})
        for i, ff in learnt.items():
            ff = jnp.asarray(ff, jnp.float32)
            for c in [c for c, (si, _) in enumerate(self.combinations) if si == i]:
                sys = self._sys_list[c].replace(ff_coeffs=ff)
                if not adapts[i]:
                    sys = sys.replace(ff_adapt_per_cycle=jnp.zeros_like(sys.ff_adapt_per_cycle))
                self._sys_list[c] = sys
        self.sys = self._sys_list[0]

    def reset_with_sys(self, sys: WalkerSys, rng: jax.Array) -> State:
        """``reset(rng)`` of the walker ``sys`` (jit-able with ``sys`` as an argument; vmap it over a batch)."""
        old = self.sys
        self.sys = sys
        try:
            return self.reset(rng)
        finally:
            self.sys = old

    def step_with_sys(self, sys: WalkerSys, state: State, action: jax.Array) -> State:
        """``step(state, action)`` of the walker ``sys`` (as ``reset_with_sys``)."""
        old = self.sys
        self.sys = sys
        try:
            return self.step(state, action)
        finally:
            self.sys = old

    def _model_heights(self, c: int, n: int = 100) -> np.ndarray:
        """Fourier coefficients [3, 2H+1] of the model's hip and ankle heights in the reference pose
        (lowest heel/toe sphere on the floor) over one cycle, for combination ``c``."""
        from gait_mjx.data.fourier import fit_fourier

        m = self.mj_models[c]
        d = mujoco.MjData(m)
        s = self.subjects[self.combinations[c][0]]
        coeffs = np.asarray(s.joint_coeffs, np.float64)
        L = self.layout
        phases = np.arange(n) / n
        out = []
        for p in phases:
            q = fourier_eval_np(coeffs, p)[0]
            d.qpos[:] = 0.0
            d.qpos[L.joints_qpos] = q
            d.qpos[1] = m.qpos0[1]
            mujoco.mj_kinematics(m, d)
            bottom = d.site_xpos[L.contact_sites, 2].min() - self._radius
            hip = d.site_xpos[L.hip_site, 2] - bottom
            ank = d.site_xpos[L.ankle_sites, 2] - bottom
            out.append([hip, ank[0], ank[1]])
        return fit_fourier(phases, np.array(out), s.harmonics)

    # ------------------------------------------------------------------ brax Env API
    @property
    def observation_size(self) -> int:
        return 30 + self._n_act

    @property
    def action_size(self) -> int:
        return self._n_act

    @property
    def backend(self) -> str:
        return "mjx"

    @property
    def dt(self) -> float:
        return self._dt

    @property
    def substeps(self) -> int:
        """Physics steps per control step."""
        return self._substeps

    @property
    def physics_dt(self) -> float:
        """The physics time step (s)."""
        return self._phys_dt

    @property
    def n_combinations(self) -> int:
        return len(self._sys_list)

    def combination_sys(self, index: int) -> WalkerSys:
        """The WalkerSys of combination ``index`` (subject-major over subjects x mass scales)."""
        return self._sys_list[index]

    def randomization_fn(self, num_envs: int) -> Callable[[WalkerSys], tuple[WalkerSys, WalkerSys]] | None:
        """brax ``randomization_fn`` spreading the combinations over ``num_envs`` slots (i -> i % n).

        Returns None for a single subject and mass scale. Leaves that are equal across combinations keep
        in_axes None (not copied per env). The returned ``fn(sys, rng=None)`` also takes brax trainers'
        ``rng`` keyword (its leading size then sets the batch)."""
        n = len(self._sys_list)
        if n == 1:
            return None
        if num_envs < 1:
            raise EnvConfigError(f"randomization_fn: num_envs = {num_envs!r} must be >= 1")
        cache: dict[int, tuple[WalkerSys, WalkerSys]] = {num_envs: self._batched_sys(num_envs)}

        def fn(_sys: WalkerSys, rng: jax.Array | None = None) -> tuple[WalkerSys, WalkerSys]:
            # brax's own trainers call randomization_fn(sys, rng=keys[num_envs_per_device]); the keys only
            # tell the batch size here (the layout is deterministic)
            n_envs = num_envs if rng is None else int(np.shape(rng)[0])
            if n_envs not in cache:
                cache[n_envs] = self._batched_sys(n_envs)
            return cache[n_envs]

        return fn

    def _batched_sys(self, num_envs: int) -> tuple[WalkerSys, WalkerSys]:
        return self.slot_sys(np.arange(num_envs) % len(self._sys_list), share_equal=True)

    def slot_sys(self, combinations: Sequence[int], share_equal: bool = False) -> tuple[WalkerSys, WalkerSys]:
        """The systems of ``combinations`` (one per slot, subject-major indices) stacked for ``jax.vmap``:
        ``(sys_v, in_axes)``. ``share_equal``: a leaf equal across all the env's combinations stays one
        unbatched copy (in_axes None, as ``randomization_fn`` lays it out); else every leaf is batched. The leaves
        the ILC and its check fill in (``LEARNT_SYS_LEAVES``) are always batched: whether the check leaves every
        subject adapting must not change the program (the background compile's placeholder cannot know it)."""
        learnt = [any(getattr(k, "name", None) in LEARNT_SYS_LEAVES for k in path)
                  for path, _ in jax.tree_util.tree_flatten_with_path(self._sys_list[0])[0]]
        flat = [jax.tree_util.tree_flatten(s) for s in jax.device_get(self._sys_list)]  # one transfer, not one per leaf
        treedef = flat[0][1]
        for _, td in flat[1:]:
            if td != treedef:
                raise EnvConfigError("walker systems differ in structure; they cannot share one batch")
        leaves_per = list(zip(*[f[0] for f in flat]))  # per leaf: tuple over combinations
        shared = jax.tree_util.tree_leaves(self._sys_list[0])  # an unbatched leaf stays combination 0's own (device) array
        idx = np.asarray(combinations, dtype=int)
        out_leaves, axes = [], []
        for vals, is_learnt in zip(leaves_per, learnt):
            arrs = [np.asarray(v) for v in vals]
            if share_equal and not is_learnt and all(a.shape == arrs[0].shape and np.array_equal(a, arrs[0]) for a in arrs[1:]):
                out_leaves.append(shared[len(out_leaves)])
                axes.append(None)
            else:
                out_leaves.append(jnp.asarray(np.stack(arrs)[idx]))
                axes.append(0)
        return jax.tree_util.tree_unflatten(treedef, out_leaves), jax.tree_util.tree_unflatten(treedef, axes)

    def combination_of_slot(self, num_envs: int) -> np.ndarray:
        """Combination index of each of ``num_envs`` slots (as ``randomization_fn`` lays them out)."""
        return np.arange(num_envs) % len(self._sys_list)

    # ------------------------------------------------------------------ the rig (gait_mjx.envs.rig)
    @property
    def uses_applied_joint_forces(self) -> bool:
        """Whether the rig applies joint-space forces (pelvis carriage, support damper, foot lifters) at every physics step."""
        cfg = self.config
        return cfg.treadmill.enabled or cfg.lifter.stiffness_nm_per_rad_per_kg > 0 or cfg.support.vertical_damping_ns_per_m_per_kg > 0

    def belt_speed_mps(self, sys: WalkerSys) -> jax.Array:
        """Treadmill belt speed (m/s) of a walker: belt_speed_scale x its subject's walking speed."""
        return self.config.treadmill.belt_speed_scale * sys.ref.speed_mps

    def carriage_force(self, sys: WalkerSys, qpos, qvel, time_s):
        """Fore-aft force (N) of the pelvis carriage (0 without the treadmill); NumPy or JAX arrays alike."""
        tm = self.config.treadmill
        if not tm.enabled:
            return 0.0 * qpos[0]
        mass = sys.body_mass_kg / sys.mass_scale  # the rig is set for the nominal patient
        return rig.carriage_force_n(qpos[0], qvel[0], time_s, self.belt_speed_mps(sys),
                                    tm.pelvis_stiffness_n_per_m_per_kg * mass, tm.pelvis_damping_ns_per_m_per_kg * mass)

    def applied_joint_forces(self, sys: WalkerSys, qpos, qvel, time_s, xp=jnp):
        """``qfrc_applied`` [nv] of the rig: the carriage on root_x, the support's damper on root_z, the foot
        lifters on the ankles (the rig's settings scale with the subject's nominal mass, not a mass error's)."""
        lf = self.config.lifter
        mass = sys.body_mass_kg / sys.mass_scale
        f = xp.zeros(self.mj_models[0].nv, dtype=qpos.dtype)
        fx = self.carriage_force(sys, qpos, qvel, time_s)
        fz = rig.support_damping_force_n(qvel[1], self.config.support.vertical_damping_ns_per_m_per_kg * mass)
        ankles = self.layout.ankle_qpos
        lift = rig.lifter_torque_nm(qpos[ankles], lf.stiffness_nm_per_rad_per_kg * mass, lf.rest_angle_rad, xp)
        if xp is np:
            f[0] = fx
            f[1] = fz
            f[ankles] = lift
            return f
        return f.at[0].set(fx).at[1].set(fz).at[ankles].set(lift)

    @property
    def uses_harness(self) -> bool:
        """Whether the trunk harness applies a pitch torque (``harness_torque``) at every physics step."""
        sup = self.config.support
        return sup.pitch_stiffness_nm_per_rad > 0 or sup.pitch_damping_nms_per_rad > 0

    def harness_torque(self, qpos, qvel):
        """Trunk-harness pitch torque (N*m); applied as ``xfrc_applied[pelvis, 4]``."""
        sup = self.config.support
        return rig.harness_pitch_torque_nm(qpos[2], qvel[2], sup.pitch_stiffness_nm_per_rad, sup.pitch_damping_nms_per_rad)

    def apply_rig(self, sys: WalkerSys, d: mjx.Data) -> mjx.Data:
        """``d`` with the rig's forces of this physics step (harness, carriage, lifters) written in."""
        if self.uses_harness:
            d = d.replace(xfrc_applied=d.xfrc_applied.at[self.layout.pelvis_body, 4].set(self.harness_torque(d.qpos, d.qvel)))
        if self.uses_applied_joint_forces:
            d = d.replace(qfrc_applied=self.applied_joint_forces(sys, d.qpos, d.qvel, d.time))
        return d

    # ------------------------------------------------------------------ helpers
    def _torque(self, sys: WalkerSys, d: mjx.Data, phase: jax.Array, action: jax.Array,
                ff_adapt: jax.Array | None = None, sensed: jax.Array | None = None) -> tuple[jax.Array, jax.Array]:
        """The control law (gait_mjx.control.pd; its NumPy twin runs in gait_mjx.envs.mujoco_c.CWalker.torque):
        (applied torque, the PD part alone). ``ff_adapt``: the online adaptation's feedforward coefficients
        (``state.info["ff_adapt"]``) in place of ``sys.ff_coeffs``. ``sensed`` [2, n_act]: the actuated joints'
        angles and rates the PD reads (a delayed measurement), in place of ``d``'s."""
        L = self.layout
        rs = reference_state(sys.ref, phase)
        q = d.qpos[L.act_qpos] if sensed is None else sensed[0]
        dq = d.qvel[L.act_qpos] if sensed is None else sensed[1]
        fb = pd_torque(q, dq, rs.q[L.act_ref], rs.dq[L.act_ref], sys.kp, sys.kd)
        pd = fb
        if self.uses_feedforward:
            pd = pd + fourier_eval(sys.ff_coeffs if ff_adapt is None else ff_adapt, phase)[0]
        grav = None
        if self.config.control.gravity_compensation:
            m = sys.model
            grav = leg_gravity_torque(
                d.subtree_com[L.act_body], m.body_subtreemass[L.act_body],
                d.xanchor[L.act_joint], d.xaxis[L.act_joint], m.opt.gravity,
            )
        return compose_torque(pd, action, self.config.control.residual_scale_nm, sys.torque_limit_nm, grav), fb

    def _aligned_feedback(self, sys: WalkerSys, ff: jax.Array, sensed: jax.Array, phase: jax.Array) -> tuple[jax.Array, jax.Array]:
        """The online adaptation's "undelayed" signal at reference ``phase`` (its NumPy twin:
        ``CWalker.aligned_feedback``): (the PD torque [n_act] of the ``sensed`` [2, n_act] joints against the reference
        of the phase they were measured at, as ``gait_mjx.control.adaptation.aligned_signal`` makes it with the feedforward
        ``ff``; the phase it is learnt at, ``control.feedforward_lead_s`` earlier: ``aligned_phases``)."""
        L = self.layout
        measured, learn = aligned_phases(phase, self.sensing_delay_steps, self._phys_dt, self.config.control.feedforward_lead_s,
                                         sys.ref.stride_time_s)
        rs = reference_state(sys.ref, measured)
        pd = pd_torque(sensed[0], sensed[1], rs.q[L.act_ref], rs.dq[L.act_ref], sys.kp, sys.kd)
        ff_m = fourier_eval(ff, measured)[0]
        ff_l = ff_m if self.config.control.feedforward_lead_shifts == "error" else fourier_eval(ff, learn)[0]
        return aligned_signal(pd, ff_m, ff_l, sys.torque_limit_nm), learn

    def sensed_joints(self, qpos, qvel, xp=jnp):
        """[2, n_act]: the actuated joints' angles and rates of ``qpos`` / ``qvel``, what the sensors read at this
        step (the entries of ``state.info["sensed"]``); NumPy or JAX arrays alike."""
        return xp.stack([qpos[self.layout.act_qpos], qvel[self.layout.act_qpos]])

    def _foot_contact(self, d: mjx.Data) -> jax.Array:
        z = d.site_xpos[self.layout.contact_sites, 2] - self._radius
        c = (z < CONTACT_GAP_M).astype(jnp.float32)
        return jnp.stack([jnp.maximum(c[0], c[1]), jnp.maximum(c[2], c[3])])

    def _obs(self, sys: WalkerSys, d: mjx.Data, phase: jax.Array, prev_action: jax.Array) -> jax.Array:
        L = self.layout
        rs = reference_state(sys.ref, phase)
        qpos, qvel = d.qpos, d.qvel
        ang = 2.0 * jnp.pi * phase
        obs = jnp.concatenate([
            qpos[L.tracked_qpos],
            0.1 * qvel[L.tracked_qpos],
            qpos[L.ankle_qpos],
            0.1 * qvel[L.ankle_qpos],
            jnp.stack([jnp.sin(ang), jnp.cos(ang)]),
            rs.q[L.tracked_ref],
            0.1 * rs.dq[L.tracked_ref],
            jnp.stack([qpos[2], 0.1 * qvel[2]]),
            jnp.stack([qpos[1] / sys.leg_length_m]),
            qvel[0:2],
            self._foot_contact(d),
            jnp.stack([sys.ref.speed_mps]),
            prev_action,
        ])
        return obs.astype(jnp.float32)

    def _fallen(self, sys: WalkerSys, d: mjx.Data) -> jax.Array:
        t = self.config.termination
        low_hip = d.qpos[1] < t.min_hip_height_frac * sys.leg_length_m
        tilted = jnp.abs(d.qpos[2]) > t.max_trunk_pitch_rad
        body_down = jnp.min(d.site_xpos[self.layout.nonfoot_sites, 2]) < t.min_body_height_m
        finite = jnp.all(jnp.isfinite(d.qpos)) & jnp.all(jnp.isfinite(d.qvel))
        return low_hip | tilted | body_down | ~finite

    # ------------------------------------------------------------------ reset / step
    def reset(self, rng: jax.Array) -> State:
        sys = self.sys
        m = sys.model
        cfg = self.config
        rng, k_phase, k_q, k_dq = jax.random.split(rng, 4)
        if cfg.reset.random_phase:
            phase = jax.random.uniform(k_phase, (), jnp.float32)
        else:
            phase = jnp.zeros((), jnp.float32)
        rs = reference_state(sys.ref, phase)
        nq = self.mj_models[0].nq
        noise_q = jax.random.uniform(k_q, (7,), jnp.float32, -1.0, 1.0) * cfg.reset.noise_q_rad
        noise_dq = jax.random.uniform(k_dq, (7,), jnp.float32, -1.0, 1.0) * cfg.reset.noise_dq_radps
        qj = rs.q + noise_q
        dqj = rs.dq + noise_dq
        L = self.layout
        qpos = jnp.zeros(nq, jnp.float32).at[L.joints_qpos].set(qj).at[1].set(sys.leg_length_m)
        d = mjx.make_data(m)
        qvel = jnp.zeros(nq, jnp.float32).at[L.joints_qpos].set(dqj)

        def contact_points(qp):
            return mjx.kinematics(m, d.replace(qpos=qp)).site_xpos[L.contact_sites]

        pts, vel = jax.jvp(contact_points, (qpos,), (qvel,))
        lowest = jnp.argmin(pts[:, 2])
        bottom = pts[lowest, 2] - self._radius
        qpos = qpos.at[1].set(sys.leg_length_m - bottom)
        if cfg.reset.root_velocity == "stance_foot":
            qvel = qvel.at[0].set(-vel[lowest, 0]).at[1].set(-vel[lowest, 2])
        else:
            qvel = qvel.at[0].set(sys.ref.speed_mps).at[1].set(rs.dheights[0])
        force = cfg.support.fraction * sys.body_mass_kg * (-m.opt.gravity[2])
        xfrc = jnp.zeros((self.mj_models[0].nbody, 6), jnp.float32).at[L.pelvis_body, 2].set(force)
        d = d.replace(qpos=qpos, qvel=qvel, xfrc_applied=xfrc, ctrl=jnp.zeros(self.mj_models[0].nu, jnp.float32))
        # Positions only (kinematics and subtree centres of mass): what the observation, the fall test and the
        # first step's control law and rig read of d. The first step's mjx.step runs the whole forward pass
        # from qpos / qvel again (its solver starts from qacc_warmstart, which a forward pass here would not
        # set), so the trajectory is the one after mjx.forward (the same bits on the 2-core CPU: a 2-minute
        # cpu-config training logged 119 of 119 records equal), and the reset compiles in about half the time
        # (no collision, constraints or solver: 3.7 s against 7.7 s there), the first thing the feedforward's
        # setup waits for.
        d = mjx.com_pos(m, mjx.kinematics(m, d))
        prev_action = jnp.zeros(self._n_act, jnp.float32)
        obs = self._obs(sys, d, phase, prev_action)
        info = {
            "phase": phase,
            "prev_action": prev_action,
            "torque": jnp.zeros(self._n_act, jnp.float32),
            "torque_mean": jnp.zeros(self._n_act, jnp.float32),
            "torque_rate_sq_physics": jnp.zeros(self._n_act, jnp.float32),
            "carriage_force": jnp.zeros((), jnp.float32),
            "q_ref": rs.q.astype(jnp.float32),
            "dq_ref": rs.dq.astype(jnp.float32),
            "subject_index": sys.subject_index,
            "mass_scale": sys.mass_scale,
            "rng": rng,
        }
        if self.uses_feedforward_adaptation:  # the online adaptation starts from the ILC's feedforward
            info["ff_adapt"] = sys.ff_coeffs.astype(jnp.float32)
        if self.sensing_delay_steps:  # before the start the sensors read the start
            info["sensed"] = jnp.broadcast_to(self.sensed_joints(d.qpos, d.qvel), (self.sensing_delay_steps, 2, self._n_act)).astype(jnp.float32)
        metrics = {f"reward/{t}": jnp.zeros((), jnp.float32) for t in R.TERMS}
        zero = jnp.zeros((), jnp.float32)
        return State(pipeline_state=d, obs=obs, reward=zero, done=zero, metrics=metrics, info=info)

    def step(self, state: State, action: jax.Array) -> State:
        sys = self.sys
        m = sys.model
        cfg = self.config
        action = jnp.clip(action.astype(jnp.float32), -1.0, 1.0)
        phase0 = state.info["phase"]
        rate = 1.0 / sys.ref.stride_time_s
        d0 = state.pipeline_state
        adapting = self.uses_feedforward_adaptation
        ff0 = state.info["ff_adapt"] if adapting else None
        step_size = adapt_step_size(sys.ff_adapt_per_cycle, self._phys_dt, sys.ref.stride_time_s)  # 0 where the slot's feedforward is off
        if adapting and cfg.control.feedforward_adapt_after_s > 0:  # held until the start's transient is over
            step_size = step_size * adaptation_started(d0.time, cfg.control.feedforward_adapt_after_s, self._phys_dt, xp=jnp)
        aligned = cfg.control.feedforward_signal == "undelayed"  # adapt on the delay-aligned error, not the loop's PD
        delayed = self.sensing_delay_steps > 0
        past0 = state.info["sensed"] if delayed else None  # [k, 2, n_act]: the k physics steps before this one, oldest first
        tau_hold, fb_hold = self._torque(sys, d0, phase0, action, ff0, past0[0] if delayed else None)

        def substep(carry, j):
            d, tau_sq, ff, past = carry
            ph = jnp.mod(phase0 + j * self._phys_dt * rate, 1.0)
            if cfg.control.pd_at_physics_rate:
                tau, fb = self._torque(sys, d, ph, action, ff, past[0] if delayed else None)
            else:
                tau, fb = tau_hold, fb_hold
            if adapting:  # what this physics step teaches the feedforward (gait_mjx.control.adaptation)
                signal, ph_learn = (self._aligned_feedback(sys, ff, past[0] if delayed else self.sensed_joints(d.qpos, d.qvel), ph)
                                    if aligned else (fb, ph))
            if delayed:  # this step's state joins the sensors' pipeline; the oldest leaves it
                past = jnp.concatenate([past[1:], self.sensed_joints(d.qpos, d.qvel)[None].astype(past.dtype)])
            d = self.apply_rig(sys, d)
            d = mjx.step(m, d.replace(ctrl=tau))
            if adapting:  # feedback-error learning on this physics step's signal
                ff = adapt_feedforward(ff, signal, ph_learn, step_size, harmonics=cfg.control.feedforward_adapt_harmonics)
            return (d, tau_sq + jnp.square(tau), ff, past), tau

        (d, tau_sq, ff_new, past_new), taus = jax.lax.scan(
            substep, (d0, jnp.zeros(self._n_act, jnp.float32), ff0, past0), jnp.arange(self._substeps, dtype=jnp.float32)
        )
        tau_last = taus[-1]
        phase = jnp.mod(phase0 + self._dt * rate, 1.0).astype(jnp.float32)
        rs = reference_state(sys.ref, phase)
        z_ref, _, _ = fourier_eval(sys.height_coeffs, phase)
        done = self._fallen(sys, d).astype(jnp.float32)

        L = self.layout
        ankle_z = d.site_xpos[L.ankle_sites, 2]
        rate_sq_physics = physics_rate_sq(taus, state.info["torque"], self._phys_dt)
        raw = {
            "r_speed": R.r_speed(d.qvel[0], sys.ref.speed_mps, cfg.reward.speed_sigma_mps),
            "p_trunk": R.p_trunk(d.qpos[2]),
            "r_survival": R.r_survival(done),
            "p_zhip": R.p_zhip(d.qpos[1], z_ref[0]),
            "p_za": R.p_za(ankle_z, z_ref[1:3]),
            "p_pd": R.p_pd(d.qpos[L.tracked_qpos], rs.q[L.tracked_ref]),
            "p_effort": jnp.sum(tau_sq) / self._substeps,  # Eq. 28 over the control step (mean tau^2)
            "r_track": R.r_track(d.qpos[L.tracked_qpos], rs.q[L.tracked_ref], cfg.reward.track_sigma_rad),
            "p_smooth": R.p_smooth(action, state.info["prev_action"]),
            "p_residual": R.p_residual(action),
            # 0 on an episode's first step: reset's torque is exactly zero (no previous control step)
            "p_trate": jnp.where(jnp.any(state.info["torque"] != 0.0), R.p_trate(tau_last, state.info["torque"], self._dt), 0.0),
            "p_trate_physics": R.p_trate_physics(rate_sq_physics),
        }
        reward, parts = R.combine(raw, cfg.reward, self._dt)
        obs = self._obs(sys, d, phase, action)
        ok = jnp.all(jnp.isfinite(obs)) & jnp.isfinite(reward)
        obs = jnp.where(ok, obs, 0.0)
        reward = jnp.where(ok, reward, 0.0)
        metrics = {f"reward/{t}": jnp.where(ok, parts[t], 0.0).astype(jnp.float32) for t in R.TERMS}
        info = dict(state.info)
        info.update(
            phase=phase, prev_action=action, torque=tau_last, torque_mean=jnp.mean(taus, axis=0),
            torque_rate_sq_physics=rate_sq_physics,
            carriage_force=jnp.asarray(self.carriage_force(sys, d.qpos, d.qvel, d.time), jnp.float32),
            q_ref=rs.q.astype(jnp.float32), dq_ref=rs.dq.astype(jnp.float32),
        )
        if adapting:
            info.update(ff_adapt=jnp.where(jnp.all(jnp.isfinite(ff_new)), ff_new, ff0))
        if delayed:
            info.update(sensed=past_new)
        return state.replace(pipeline_state=d, obs=obs, reward=reward.astype(jnp.float32), done=done, metrics=metrics, info=info)


def physics_rate_sq(taus: jax.Array, prev: jax.Array, dt: float) -> jax.Array:
    """[n_act]: the mean over a control step of the squared torque rate at the physics rate ((N*m/s)^2): ``taus``
    [substeps, n_act] the step's applied torques, ``prev`` [n_act] the previous step's last one (all zero on an
    episode's first step, which then counts from its own first torque, as ``p_trate`` does)."""
    prev = jnp.where(jnp.any(prev != 0.0), prev, taus[0])
    return jnp.mean(jnp.square(jnp.diff(jnp.concatenate([prev[None], taus]), axis=0) / dt), axis=0)


def walker_signals(env: WalkerEnv, state: State) -> dict[str, jax.Array]:
    """Per-walker diagnostics of an unbatched ``state`` (vmap for batches); units in the keys' names."""
    d = state.pipeline_state
    return {
        "q": d.qpos[env.layout.joints_qpos],
        "dq": d.qvel[env.layout.joints_qpos],
        "q_ref": state.info["q_ref"],
        "dq_ref": state.info["dq_ref"],
        "torque_nm": state.info["torque"],
        "torque_mean_nm": state.info["torque_mean"],
        "torque_rate_sq_physics": state.info["torque_rate_sq_physics"],
        "foot_contact": env._foot_contact(d),
        "hip_height_m": d.qpos[1],
        "ankle_heights_m": d.site_xpos[env.layout.ankle_sites, 2],
        "forward_velocity_mps": d.qvel[0],
        "carriage_force_n": state.info["carriage_force"],
        "phase": state.info["phase"],
    }


def wrap_for_training(env: WalkerEnv, num_envs: int, episode_length: int | None = None, action_repeat: int = 1):
    """brax's training wrap (vmap over subjects x mass scales, EpisodeWrapper, AutoReset).

    Reset the result with ``jax.random.split(key, num_envs)``."""
    from brax.envs.wrappers.training import wrap

    length = env.config.episode_length_steps if episode_length is None else int(episode_length)
    return wrap(env, episode_length=length, action_repeat=action_repeat, randomization_fn=env.randomization_fn(num_envs))
