"""The same walker stepped by MuJoCo's C engine (CPU, float64): evaluation, rendering, cross-checks.

``CWalker(env, combination=0)`` holds the ``MjModel`` that ``WalkerEnv`` built for one subject x
mass-scale combination (identical options: timestep, solver, iterations, contacts), an ``MjData``, and
the env's control law in NumPy (the NumPy twins of ``gait_mjx.control.pd``, ``gait_mjx.envs.rig`` and
``gait_mjx.data.fourier``, on the combination's ``WalkerSys`` gains and limits and the env's ``layout``), so that

* ``set_state(state)`` copies an (unbatched) MJX env state (qpos, qvel, body-weight support force);
* ``step_torque(tau)`` advances one physics step with the actuator torques ``tau`` (N*m);
* ``torque(phase, action)`` is the env's law at the current state (``undelayed_torque``: the same law on the
  joint state as it is now, not as the delayed sensors read it: the ILC's learning signal);
* ``control_step(action)`` advances one control step exactly as ``WalkerEnv.step`` does (PD on the
  reference at each physics sub-step, + residual_scale * action, clipped; the feedforward adapting online
  when the env's does; the PD on the joint state of ``control.sensing_delay_steps`` physics steps ago, the
  sensors' pipeline taken over from the MJX state's ``info["sensed"]``), returning the last torque;
* ``rollout_torques(tau[T, n_act])`` open-loop physics steps, returning qpos/qvel after each step.

``mjx_rollout_torques(env, state, taus)`` is the MJX counterpart (one jitted scan), used by the
agreement test (tests/envs/test_mujoco_c.py) and by experiments/bench_env.py.
"""

from __future__ import annotations

import collections
from typing import Callable

import jax
import jax.numpy as jnp
import mujoco
import numpy as np
from mujoco import mjx

from gait_mjx.control.adaptation import adapt_feedforward, adapt_step_size, adaptation_started, aligned_phases, aligned_signal
from gait_mjx.control.pd import compose_torque, leg_gravity_torque, pd_torque
from gait_mjx.data.fourier import fourier_eval_np
from gait_mjx.envs.walker_env import WalkerEnv


class CWalker:
    """One walker in MuJoCo C with the env's control law (see the module docstring)."""

    def __init__(self, env: WalkerEnv, combination: int = 0):
        self.env = env
        self.combination = int(combination)
        self.model: mujoco.MjModel = env.mj_models[self.combination]
        self.data = mujoco.MjData(self.model)
        subj, _ = env.combinations[self.combination]
        ref = env.subjects[subj]
        self._coeffs = np.asarray(ref.joint_coeffs, np.float64)
        self.stride_time_s = float(ref.stride_time_s)
        self._sys = jax.tree_util.tree_map(np.asarray, env.combination_sys(self.combination))
        self._kp, self._kd, self._lim = (np.asarray(x, np.float64) for x in (self._sys.kp, self._sys.kd, self._sys.torque_limit_nm))
        self._ff = np.asarray(self._sys.ff_coeffs, np.float64) if env.uses_feedforward else None
        self.phase = 0.0
        # the online adaptation's step per physics step (0: the feedforward held fixed; gait_mjx.control.adaptation)
        self._adapt_step = (adapt_step_size(float(self._sys.ff_adapt_per_cycle), env.physics_dt, self.stride_time_s)
                            if env.uses_feedforward_adaptation else 0.0)  # the walker's own gain (0: held)
        # the sensors' pipeline (control.sensing_delay_steps): the actuated joints' (angles, rates) of the k
        # physics steps before this one, oldest first; the PD reads the oldest
        self._past: collections.deque = collections.deque(maxlen=max(env.sensing_delay_steps, 1))

    def set_feedforward(self, coeffs: np.ndarray | None) -> None:
        """Use feedforward Fourier coefficients ``coeffs`` [n_act, 2H+1] (N*m) in the law (None = none); with the
        env's online adaptation on, they are where it starts."""
        self._ff = None if coeffs is None else np.asarray(coeffs, np.float64)

    @property
    def feedforward(self) -> np.ndarray | None:
        """The feedforward coefficients in force [n_act, 2H+1] (N*m; adapted so far, if the env adapts), or None."""
        return None if self._ff is None else self._ff.copy()

    def reference_q(self) -> np.ndarray:
        """Reference angles [7] (JOINTS order, rad) at the current phase."""
        return fourier_eval_np(self._coeffs, self.phase)[0]

    def set_state(self, state) -> None:
        """Copy an unbatched MJX env state (qpos, qvel, applied forces, phase)."""
        d = state.pipeline_state
        mujoco.mj_resetData(self.model, self.data)
        self.data.qpos[:] = np.asarray(d.qpos, np.float64)
        self.data.qvel[:] = np.asarray(d.qvel, np.float64)
        self.data.xfrc_applied[:] = np.asarray(d.xfrc_applied, np.float64)
        self.data.time = float(d.time)
        self.phase = float(state.info["phase"])
        if "ff_adapt" in state.info and self._ff is not None:
            self._ff = np.asarray(state.info["ff_adapt"], np.float64)
        mujoco.mj_forward(self.model, self.data)
        self._past.clear()
        if self.env.sensing_delay_steps:
            past = np.asarray(state.info["sensed"], np.float64) if "sensed" in state.info else None
            for i in range(self.env.sensing_delay_steps):  # as the env's reset: before the start the sensors read the start
                self._past.append(past[i].copy() if past is not None else self._sensed_now())

    def apply_rig(self) -> None:
        """Write the rig's forces of this physics step (the env's ``apply_rig``, in NumPy)."""
        env, d = self.env, self.data
        if env.uses_harness:
            d.xfrc_applied[env.layout.pelvis_body, 4] = env.harness_torque(d.qpos, d.qvel)
        if env.uses_applied_joint_forces:
            d.qfrc_applied[:] = env.applied_joint_forces(self._sys, d.qpos, d.qvel, d.time, xp=np)

    def sensed_by_pd(self) -> np.ndarray:
        """[2, n_act]: the actuated joints' angles and rates the PD reads now (with ``control.sensing_delay_steps``
        = k > 0, those of k physics steps ago)."""
        return (self._past[0] if self.env.sensing_delay_steps else self._sensed_now()).copy()

    def _sensed_now(self) -> np.ndarray:
        return self.env.sensed_joints(self.data.qpos, self.data.qvel, xp=np)

    def step_torque(self, tau: np.ndarray) -> None:
        if self.env.sensing_delay_steps:  # this step's state joins the sensors' pipeline; the oldest leaves it
            self._past.append(self._sensed_now())
        self.apply_rig()
        self.data.ctrl[:] = tau
        mujoco.mj_step(self.model, self.data)

    def torque(self, phase: float, action: np.ndarray) -> np.ndarray:
        """The env's control law (``WalkerEnv._torque``) in NumPy at the current state, reference ``phase``."""
        return self._torque(phase, action)[0]

    def undelayed_torque(self, phase: float, action: np.ndarray) -> np.ndarray:
        """The env's law at reference ``phase`` on the actuated joints' state as it is now (with
        ``control.sensing_delay_steps`` > 0 the law in the loop reads the state of k physics steps ago)."""
        return self._torque(phase, action, self._sensed_now())[0]

    def aligned_feedback(self, phase: float) -> tuple[np.ndarray, float]:
        """The online adaptation's "undelayed" signal at reference ``phase`` (``WalkerEnv._aligned_feedback``): the PD
        torque of what the sensors deliver now against the reference of the phase it was measured at, made the
        adaptation's signal with the feedforward in force (``aligned_signal``); and the phase it is learnt at."""
        env = self.env
        measured, learn = aligned_phases(phase, env.sensing_delay_steps, env.physics_dt, env.config.control.feedforward_lead_s,
                                         self.stride_time_s, xp=np)
        L, sensed = env.layout, self.sensed_by_pd()
        q, dq = fourier_eval_np(self._coeffs, measured)
        pd = pd_torque(sensed[0], sensed[1], q[L.act_ref], dq[L.act_ref] / self.stride_time_s, self._kp, self._kd)
        ff_m = ff_l = np.zeros_like(pd)
        if self._ff is not None:
            ff_m = fourier_eval_np(self._ff, measured)[0]
            ff_l = ff_m if env.config.control.feedforward_lead_shifts == "error" else fourier_eval_np(self._ff, learn)[0]
        return aligned_signal(pd, ff_m, ff_l, self._lim, xp=np), float(learn)

    def _torque(self, phase: float, action: np.ndarray, sensed: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
        """(applied torque, its PD part), as ``WalkerEnv._torque``; ``sensed`` [2, n_act]: the joint state the PD
        reads (default: the sensors' pipeline's, as the loop runs)."""
        L, m, d = self.env.layout, self.model, self.data
        q, dq = fourier_eval_np(self._coeffs, phase)
        dq = dq / self.stride_time_s
        if sensed is None:
            sensed = self._past[0] if self.env.sensing_delay_steps else self._sensed_now()
        fb = pd_torque(sensed[0], sensed[1], q[L.act_ref], dq[L.act_ref], self._kp, self._kd)
        pd = fb
        if self._ff is not None:
            pd = pd + fourier_eval_np(self._ff, phase)[0]
        grav = None
        if self.env.config.control.gravity_compensation:
            b, j = L.act_body, L.act_joint
            grav = leg_gravity_torque(d.subtree_com[b], m.body_subtreemass[b], d.xanchor[j], d.xaxis[j], m.opt.gravity, xp=np)
        return compose_torque(pd, action, self.env.config.control.residual_scale_nm, self._lim, grav, xp=np), fb

    def control_step(self, action: np.ndarray, on_physics_step: Callable[[], None] | None = None) -> np.ndarray:
        """One control step of the env's law (PD at each physics sub-step unless configured otherwise).

        ``on_physics_step()``, if given, is called after every physics sub-step (to read contacts, say);
        ``self.phase`` is still the control step's starting phase then."""
        env = self.env
        action = np.clip(np.asarray(action, np.float64), -1.0, 1.0)
        rate = 1.0 / self.stride_time_s
        adapting = bool(self._adapt_step) and self._ff is not None
        after_s = env.config.control.feedforward_adapt_after_s
        adapt_step = self._adapt_step * (float(adaptation_started(self.data.time, after_s, env.physics_dt, xp=np)) if after_s > 0 else 1.0)
        aligned = env.config.control.feedforward_signal == "undelayed"
        at_physics_rate = env.config.control.pd_at_physics_rate
        tau, fb = self._torque(self.phase, action)
        for j in range(env.substeps):
            ph = (self.phase + j * env.physics_dt * rate) % 1.0
            if at_physics_rate and (j > 0 or ph != self.phase):  # sub-step 0 at the step's own phase: the law above
                tau, fb = self._torque(ph, action)
            if adapting:  # what this physics step teaches the feedforward (as WalkerEnv.step)
                signal, ph_learn = self.aligned_feedback(ph) if aligned else (fb, ph)
            self.step_torque(tau)
            if adapting:
                self._ff = adapt_feedforward(self._ff, signal, ph_learn, adapt_step, xp=np,
                                             harmonics=env.config.control.feedforward_adapt_harmonics)
            if on_physics_step is not None:
                on_physics_step()
        self.phase = (self.phase + env.dt * rate) % 1.0
        return tau

    def rollout_torques(self, taus: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Open-loop physics steps with ``taus`` [T, n_act]; qpos and qvel after each step ([T, nq])."""
        qs, vs = [], []
        for tau in np.asarray(taus, np.float64):
            self.step_torque(tau)
            qs.append(self.data.qpos.copy())
            vs.append(self.data.qvel.copy())
        return np.array(qs), np.array(vs)


def mjx_rollout_torques(env: WalkerEnv, state, taus: jax.Array, sys=None) -> tuple[jax.Array, jax.Array]:
    """MJX physics steps from an unbatched env ``state`` with torques ``taus`` [T, n_act]: (qpos, qvel) [T, nq]."""
    sys = env.sys if sys is None else sys
    m = sys.model

    def body(d, tau):
        d = env.apply_rig(sys, d)
        d = mjx.step(m, d.replace(ctrl=tau))
        return d, (d.qpos, d.qvel)

    _, (qs, vs) = jax.lax.scan(body, state.pipeline_state, jnp.asarray(taus, jnp.float32))
    return qs, vs
