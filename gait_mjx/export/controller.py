"""The walker's control law of one physics step as a pure JAX function of sensor values: what gets exported.

The env (``gait_mjx.envs.walker_env.WalkerEnv.step``) and its MuJoCo C twin (``CWalker.control_step``) apply,
at every physics step ``j`` (``sim.timestep_s``, 2 ms) of a control step (``sim.control_dt_s``, 10 ms):

    a   = clip(actor(normalise(obs)), -1, 1)        at j = 0 only (the residual is held over the control step)
    tau = clip( Kp (q_ref - q) + Kd (dq_ref - dq)   on the reference at the sub-step's phase
                + ff(phase)                         the subject's feedforward (``WalkerSys.ff_coeffs``), if any
                + residual_scale * a,  -limit, +limit )

:func:`control_step` is that law for one walker and one physics step, written with the package's own
pieces (``gait_mjx.data.fourier.fourier_eval``, ``gait_mjx.control.pd.pd_torque`` / ``compose_torque``, the
trained ``TrainedPolicy.act``); ``policy_tick`` says whether this physics step starts a control step (the
actor runs and its action is returned) or not (``held_action`` is kept). The observation it builds is the
env's (``WalkerEnv`` docstring, "Observation"), from sensor values instead of an ``mjx.Data``; the tests
hold it equal to the env's own. Not part of the law: the rig's forces (treadmill carriage, foot lifters,
harness: the robot's hardware) and gravity compensation (it needs the model's subtree centres of mass; a
run that uses it is refused).

Sensors (per walker; JOINTS = hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l, trunk):
``SENSOR_INPUTS`` below, in that order; the subject's constants either baked (``SubjectConstants``) or
passed as ``REFERENCE_INPUTS``.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Mapping

import jax
import jax.numpy as jnp
import numpy as np

from gait_mjx.control.pd import compose_torque, pd_torque
from gait_mjx.data.fourier import fourier_eval
from gait_mjx.data.reference import JOINTS

TRACKED = ("hip_r", "knee_r", "hip_l", "knee_l")
ANKLES = ("ankle_r", "ankle_l")
CONTACT_SITES = ("heel_r", "toe_r", "heel_l", "toe_l")
CONTACT_HEIGHT_M = 0.005  # the env's foot-contact flag: a heel or toe sphere within 5 mm of the floor

_J = {j: i for i, j in enumerate(JOINTS)}


class ExportError(ValueError):
    """A run or an option that cannot be exported (names the file or flag and what is expected)."""


# (name, size, unit, meaning): size "n_act" = the actuated joints, "obs" = the observation size
SENSOR_INPUTS: tuple[tuple[str, object, str, str], ...] = (
    ("joint_angle_rad", 7, "rad", "joint angles in JOINTS order (hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l, trunk "
     "pitch from vertical); flexion / forward lean positive (README 'Angles and signs')"),
    ("joint_rate_radps", 7, "rad/s", "their rates, same order"),
    ("pelvis_height_m", 1, "m", "height of the pelvis (hip joint) above the floor"),
    ("pelvis_velocity_mps", 2, "m/s", "pelvis velocity: forward, vertical (up positive)"),
    ("foot_contact", 2, "1", "foot contact flags (right, left): 1 when the heel or toe is on the floor, else 0"),
    ("gait_phase", 1, "1", "gait phase in [0, 1): 0 at right foot strike, advancing at 1 / stride_time_s per second"),
    ("held_action", "n_act", "1", "the residual action in force (the graph's previous 'action' output; zeros at the start)"),
    ("policy_tick", 1, "1", "1 at the first physics step of a control step (the actor runs), 0 at the others (the action is held)"),
)
REFERENCE_INPUTS: tuple[tuple[str, object, str, str], ...] = (
    ("ref_joint_coeffs", (7, "K"), "rad", "the subject's reference: Fourier coefficients [a0, a1..aH, b1..bH] of each JOINTS angle over the phase"),
    ("ref_ff_coeffs", ("n_act", "Kff"), "N*m", "the subject's feedforward torque: Fourier coefficients per actuated joint (zeros: none)"),
    ("ref_stride_time_s", 1, "s", "the subject's stride time (the reference rates are d/dphase / stride time)"),
    ("ref_speed_mps", 1, "m/s", "the subject's walking speed (an observation entry)"),
    ("leg_length_m", 1, "m", "the walker's standing leg length (the observation's pelvis height is divided by it)"),
)
OUTPUTS: tuple[tuple[str, object, str, str], ...] = (
    ("torque_nm", "n_act", "N*m", "joint torques to apply now, in actuator order (hip_r, knee_r, hip_l, knee_l[, ankle_r, ankle_l])"),
    ("action", "n_act", "1", "the residual action in force after this step, in [-1, 1]: feed it back as held_action"),
    ("observation", "obs", "mixed", "the policy's observation at this step (WalkerEnv docstring's table), for checking the sensor plumbing"),
)


@dataclasses.dataclass(frozen=True)
class LawSpec:
    """What the env's config fixes for every subject: gains and limits (actuator order), residual scale, rates."""

    actuated: tuple[str, ...]
    kp: tuple[float, ...]  # N*m/rad
    kd: tuple[float, ...]  # N*m*s/rad
    limit_nm: tuple[float, ...]
    residual_scale_nm: float
    feedforward: bool
    control_dt_s: float
    physics_dt_s: float
    pd_at_physics_rate: bool
    # the robot's sensing delay the law was trained with (env.control.sensing_delay_steps, physics steps): not
    # part of the law, which reads the sensors as they arrive; the closed-loop check feeds it delayed joints
    sensing_delay_steps: int = 0

    @property
    def n_act(self) -> int:
        return len(self.actuated)

    @property
    def observation_size(self) -> int:
        return 30 + self.n_act

    @classmethod
    def from_env_config(cls, cfg, where: str = "run") -> "LawSpec":
        from gait_mjx.envs.walker_model import actuated_names

        ctl = cfg.control
        if ctl.gravity_compensation:
            raise ExportError(f"{where}: env.control.gravity_compensation = true cannot be exported (it needs the model's "
                              "subtree centres of mass, no sensor gives them); expected false")
        if ctl.adapts_feedforward:
            raise ExportError(f"{where}: env.control.feedforward_adapt_per_cycle = {ctl.feedforward_adapt_per_cycle!r} cannot "
                              "be exported (the exported law holds the feedforward fixed); pass --hold-feedforward to export "
                              "the law with the ILC's feedforward held (its checks then run the env without adaptation), or expected 0")
        actuated = actuated_names(cfg.model)
        kp, kd, lim = (tuple(float(v) for v in np.asarray(x)) for x in ctl.gains(cfg.model.ankle_driven))
        return cls(actuated=tuple(actuated), kp=kp, kd=kd, limit_nm=lim, residual_scale_nm=float(ctl.residual_scale_nm),
                   feedforward=ctl.feedforward_iterations > 0, control_dt_s=float(cfg.sim.control_dt_s),
                   physics_dt_s=float(cfg.sim.timestep_s), pd_at_physics_rate=bool(ctl.pd_at_physics_rate),
                   sensing_delay_steps=int(ctl.sensing_delay_steps))

    @property
    def substeps(self) -> int:
        return int(round(self.control_dt_s / self.physics_dt_s))

    def sizes(self, harmonics: int | None = None, ff_harmonics: int | None = None) -> dict[str, int]:
        d = {"n_act": self.n_act, "obs": self.observation_size}
        if harmonics is not None:
            d["K"] = 2 * harmonics + 1
        if ff_harmonics is not None:
            d["Kff"] = 2 * ff_harmonics + 1
        return d


@dataclasses.dataclass(frozen=True)
class SubjectConstants:
    """One subject's constants of the law (float32 NumPy, exactly the env's ``WalkerSys`` leaves)."""

    subject_id: str
    joint_coeffs: np.ndarray  # [7, 2H+1] rad
    ff_coeffs: np.ndarray  # [n_act, 2H_ff+1] N*m (zeros without a feedforward)
    stride_time_s: float
    speed_mps: float
    leg_length_m: float

    @classmethod
    def from_env(cls, env, combination: int) -> "SubjectConstants":
        """From combination ``combination`` of a WalkerEnv (its ``combination_sys``; the feedforward the env learnt)."""
        sys = env.combination_sys(combination)
        sid = env.subjects[env.combinations[combination][0]].subject_id
        f32 = lambda x: np.asarray(x, np.float32)  # noqa: E731
        ff = f32(sys.ff_coeffs) if env.uses_feedforward else np.zeros_like(f32(sys.ff_coeffs))
        return cls(subject_id=sid, joint_coeffs=f32(sys.ref.joint_coeffs), ff_coeffs=ff,
                   stride_time_s=float(f32(sys.ref.stride_time_s)), speed_mps=float(f32(sys.ref.speed_mps)),
                   leg_length_m=float(f32(sys.leg_length_m)))

    def arrays(self) -> dict[str, np.ndarray]:
        """The ``REFERENCE_INPUTS`` of this subject (unbatched, float32)."""
        f = lambda x: np.asarray(x, np.float32).reshape(-1)  # noqa: E731
        return {"ref_joint_coeffs": np.asarray(self.joint_coeffs, np.float32), "ref_ff_coeffs": np.asarray(self.ff_coeffs, np.float32),
                "ref_stride_time_s": f(self.stride_time_s), "ref_speed_mps": f(self.speed_mps), "leg_length_m": f(self.leg_length_m)}

    @property
    def harmonics(self) -> int:
        return (self.joint_coeffs.shape[-1] - 1) // 2

    @property
    def ff_harmonics(self) -> int:
        return (self.ff_coeffs.shape[-1] - 1) // 2


# ---------------------------------------------------------------------------------------------- the law


def _idx(names) -> jnp.ndarray:
    return jnp.asarray([_J[n] for n in names])


def reference_joints(joint_coeffs: jax.Array, stride_time_s: jax.Array, phase: jax.Array) -> tuple[jax.Array, jax.Array]:
    """Reference angles (rad) and rates (rad/s) [7] at ``phase`` (``data.reference.reference_state``'s joint part)."""
    q, dq_dp, _ = fourier_eval(joint_coeffs, phase)
    return q, dq_dp / stride_time_s


def observation(q: jax.Array, dq: jax.Array, pelvis_height_m, pelvis_velocity_mps, foot_contact, phase, prev_action,
                q_ref: jax.Array, dq_ref: jax.Array, leg_length_m, speed_mps) -> jax.Array:
    """The env's observation [30 + n_act] (``WalkerEnv`` docstring) from sensors; ``q``/``dq`` [7] in JOINTS order."""
    hk, ank, tr = _idx(TRACKED), _idx(ANKLES), _J["trunk"]
    ang = 2.0 * jnp.pi * phase
    obs = jnp.concatenate([
        q[hk], 0.1 * dq[hk], q[ank], 0.1 * dq[ank],
        jnp.stack([jnp.sin(ang), jnp.cos(ang)]),
        q_ref[hk], 0.1 * dq_ref[hk],
        jnp.stack([q[tr], 0.1 * dq[tr]]),
        jnp.reshape(pelvis_height_m / leg_length_m, (1,)),
        jnp.reshape(pelvis_velocity_mps, (2,)),
        jnp.reshape(foot_contact, (2,)),
        jnp.reshape(speed_mps, (1,)),
        prev_action,
    ])
    return obs.astype(jnp.float32)


def torque(spec: LawSpec, q, dq, q_ref, dq_ref, ff_coeffs, phase, action) -> jax.Array:
    """PD on the reference (+ feedforward) + residual_scale * clip(action), clipped (N*m; actuator order)."""
    act = _idx(spec.actuated)
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    pd = pd_torque(q[act], dq[act], q_ref[act], dq_ref[act], f(spec.kp), f(spec.kd))
    if spec.feedforward:
        pd = pd + fourier_eval(ff_coeffs, phase)[0]
    return compose_torque(pd, action, spec.residual_scale_nm, f(spec.limit_nm))


def _prepare(sensors: Mapping[str, jax.Array], subject: Mapping[str, jax.Array]):
    """(q, dq, q_ref, dq_ref, phase, held action, observation) of one walker."""
    f = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    q, dq = f(sensors["joint_angle_rad"]), f(sensors["joint_rate_radps"])
    phase = jnp.reshape(f(sensors["gait_phase"]), ())
    held = jnp.clip(f(sensors["held_action"]), -1.0, 1.0)
    stride = jnp.reshape(f(subject["ref_stride_time_s"]), ())
    q_ref, dq_ref = reference_joints(f(subject["ref_joint_coeffs"]), stride, phase)
    obs = observation(q, dq, f(sensors["pelvis_height_m"]), f(sensors["pelvis_velocity_mps"]), f(sensors["foot_contact"]),
                      phase, held, q_ref, dq_ref, jnp.reshape(f(subject["leg_length_m"]), ()),
                      jnp.reshape(f(subject["ref_speed_mps"]), ()))
    return q, dq, q_ref, dq_ref, phase, held, obs


def _finish(spec: LawSpec, q, dq, q_ref, dq_ref, phase, held, new_action, tick, ff_coeffs):
    """(torque, action in force) of one walker, given the actor's ``new_action``."""
    new = jnp.clip(jnp.reshape(new_action, (spec.n_act,)).astype(jnp.float32), -1.0, 1.0)
    action = jnp.where(jnp.reshape(jnp.asarray(tick, jnp.float32), ()) > 0.5, new, held)
    return torque(spec, q, dq, q_ref, dq_ref, jnp.asarray(ff_coeffs, jnp.float32), phase, action), action


def control_step(spec: LawSpec, act: Callable[[jax.Array], jax.Array], sensors: Mapping[str, jax.Array],
                 subject: Mapping[str, jax.Array]) -> dict[str, jax.Array]:
    """One physics step of the law for one walker: ``sensors`` (``SENSOR_INPUTS`` names, unbatched), ``subject``
    (``REFERENCE_INPUTS`` names); ``act(obs [1, obs]) -> action [1, n_act]``. Returns the ``OUTPUTS``."""
    q, dq, q_ref, dq_ref, phase, held, obs = _prepare(sensors, subject)
    tau, action = _finish(spec, q, dq, q_ref, dq_ref, phase, held, act(obs[None, :])[0], sensors["policy_tick"],
                          subject["ref_ff_coeffs"])
    return {"torque_nm": tau, "action": action, "observation": obs}


def batched_law(spec: LawSpec, act: Callable, subject: SubjectConstants | None = None) -> Callable:
    """``fn(*inputs)`` over a leading batch axis, inputs in ``input_names(subject is None)`` order; returns
    the ``OUTPUTS`` as a tuple. With ``subject`` its constants are baked in, else they are inputs. The actor
    runs once on the batch of observations (``act(obs [B, obs])``), the rest is vmapped per walker."""
    names = input_names(subject is None)
    ref_names = [k for k, _, _, _ in REFERENCE_INPUTS]
    baked = None if subject is None else {k: jnp.asarray(v) for k, v in subject.arrays().items()}

    def fn(*xs):
        d = dict(zip(names, xs))
        sensors = {k: d[k] for k, _, _, _ in SENSOR_INPUTS}
        if baked is None:
            sub, axes = {k: d[k] for k in ref_names}, 0
        else:
            sub, axes = baked, None
        q, dq, q_ref, dq_ref, phase, held, obs = jax.vmap(_prepare, in_axes=(0, axes))(sensors, sub)
        new = act(obs)
        tau, action = jax.vmap(lambda *a: _finish(spec, *a), in_axes=(0,) * 8 + (axes,))(
            q, dq, q_ref, dq_ref, phase, held, new, sensors["policy_tick"], sub["ref_ff_coeffs"])
        return tau, action, obs

    return fn


def input_names(reference_inputs: bool) -> list[str]:
    return [n for n, _, _, _ in SENSOR_INPUTS] + ([n for n, _, _, _ in REFERENCE_INPUTS] if reference_inputs else [])


def input_shapes(spec: LawSpec, subject_like: SubjectConstants, reference_inputs: bool, batch: object = "B") -> list[tuple]:
    """Shapes (with a leading ``batch``) of the inputs, in ``input_names`` order."""
    sizes = spec.sizes(subject_like.harmonics, subject_like.ff_harmonics)
    rows = list(SENSOR_INPUTS) + (list(REFERENCE_INPUTS) if reference_inputs else [])
    out = []
    for _, size, _, _ in rows:
        dims = size if isinstance(size, tuple) else (size,)
        out.append((batch,) + tuple(sizes.get(d, d) if isinstance(d, str) else d for d in dims))
    return out


# ---------------------------------------------------------------------------------------------- sensors of a simulated walker


def qpos_indices(model) -> dict[str, np.ndarray]:
    """qpos (= qvel) indices in a walker ``model`` (mujoco.MjModel) of the JOINTS entries and the pelvis x, z."""
    from gait_mjx.envs.walker_model import qpos_index

    joints = np.array([qpos_index(model, "root_pitch" if j == "trunk" else j) for j in JOINTS])
    return {"joints": joints, "pelvis": np.array([qpos_index(model, "root_x"), qpos_index(model, "root_z")])}


def qpos_sensors(model, qpos, qvel) -> dict[str, np.ndarray]:
    """Joint and pelvis sensors of a walker's ``qpos``/``qvel`` [..., nq] (NumPy or JAX arrays)."""
    ix = qpos_indices(model)
    j, (px, pz) = ix["joints"], ix["pelvis"]
    return {"joint_angle_rad": qpos[..., j], "joint_rate_radps": qvel[..., j], "pelvis_height_m": qpos[..., pz:pz + 1],
            "pelvis_velocity_mps": qvel[..., np.array([px, pz])]}


def c_walker_sensors(walker, contact_radius_m: float) -> dict[str, np.ndarray]:
    """Sensors (float64) of a ``gait_mjx.envs.mujoco_c.CWalker`` as the env reads its own state after a step:
    positions and rates now, foot contacts from the site positions MuJoCo computed at the step's start."""
    from gait_mjx.envs.walker_model import site_ids

    d = walker.data
    out = qpos_sensors(walker.model, d.qpos, d.qvel)
    ids = site_ids(walker.model)
    z = np.array([d.site_xpos[ids[s], 2] for s in CONTACT_SITES]) - contact_radius_m
    c = (z < CONTACT_HEIGHT_M).astype(np.float64)
    out["foot_contact"] = np.array([max(c[0], c[1]), max(c[2], c[3])])
    return out


def phase_at(phase0: float, substep: int, spec: LawSpec, stride_time_s: float) -> float:
    """The phase of physics sub-step ``substep`` of a control step starting at ``phase0`` (as ``CWalker`` computes it)."""
    return (phase0 + substep * spec.physics_dt_s * (1.0 / stride_time_s)) % 1.0
