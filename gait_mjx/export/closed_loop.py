"""The controller in closed loop: recorded MJX rollouts (what the equivalence checks feed the graph) and the
MuJoCo C walker driven physics step by physics step by an exported controller, with the evaluation's metrics.

    rec = record_mjx(env, act, n_steps)                 # every combination of env, deterministic as eval's
    inputs = check_inputs(env, spec, rec, consts)        # graph inputs built from the recorded states
    c = drive_c_walker(env, combination, start, law, seconds=10.0)   # law(inputs) -> (torque, action)
    m = tracking_metrics(c.signals, env.dt, subject)     # gait-mjx eval's per-cycle metrics
"""

from __future__ import annotations

import dataclasses
from typing import Any, Callable, Mapping, Sequence

import numpy as np

from gait_mjx.export import controller as C


@dataclasses.dataclass
class Recording:
    """An MJX rollout of every env combination: ``signals[name]`` [N, T, ...] (NumPy), the start states."""

    signals: dict[str, np.ndarray]
    start: Any  # the batched reset State (slot i = combination i)
    dt: float

    def walker(self, i: int) -> dict[str, np.ndarray]:
        return {k: v[i] for k, v in self.signals.items()}

    def start_state(self, i: int):
        import jax

        return jax.tree.map(lambda x: x[i], self.start)


def record_mjx(env, act: Callable, n_steps: int, seed: int = 0) -> Recording:
    """``n_steps`` control steps of ``act(obs [N, obs]) -> action`` on every combination of ``env`` at once
    (brax's training wrap: one walker per combination; the env's own reset, so eval's deterministic one when
    ``env`` was built from ``evaluation.rollouts.eval_env_config``). Records, after each step, the env's
    ``walker_signals`` plus ``done``, and, *before* each step, what the controller saw: ``obs``, ``qpos``,
    ``qvel``, ``phase``, ``prev_action``, and the ``action`` taken."""
    import jax
    import jax.numpy as jnp

    from gait_mjx.envs.walker_env import walker_signals, wrap_for_training

    n = env.n_combinations
    venv = wrap_for_training(env, n, episode_length=int(n_steps) + 1)
    state0 = jax.jit(venv.reset)(jax.random.split(jax.random.PRNGKey(seed), n))

    def program(state):
        def body(carry, _):
            st, fallen = carry
            a = jnp.clip(jnp.asarray(act(st.obs), jnp.float32).reshape(n, -1), -1.0, 1.0)
            seen = {"obs": st.obs, "qpos": st.pipeline_state.qpos, "qvel": st.pipeline_state.qvel,
                    "phase_before": st.info["phase"], "prev_action": st.info["prev_action"], "action": a}
            ns = venv.step(st, a)
            fallen = fallen | (ns.done > 0.5)
            sig = jax.vmap(lambda s: walker_signals(env, s))(ns)
            sig.update(seen)
            sig["done"] = fallen
            return (ns, fallen), sig

        _, sigs = jax.lax.scan(body, (state, jnp.zeros((n,), bool)), None, length=int(n_steps))
        return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), sigs)

    out = jax.jit(program)(state0)
    return Recording(signals={k: np.asarray(v) for k, v in out.items()}, start=state0, dt=float(env.dt))


def check_inputs(env, spec: C.LawSpec, rec: Recording, consts: Sequence[C.SubjectConstants], reference_inputs: bool,
                 max_rows: int | None = None) -> dict[str, np.ndarray]:
    """Graph inputs (float32, batch first) from the recorded states of every combination: each state once as the
    first physics step of its control step (``policy_tick`` 1, ``held_action`` = the previous action) and once
    as a later one (tick 0, the action taken held, the phase of a later sub-step). With ``reference_inputs``
    each row carries its subject's constants. Also ``_combination`` and ``_step`` (not graph inputs)."""
    rows: dict[str, list] = {}
    n, T = rec.signals["qpos"].shape[:2]
    for c in range(n):
        w = rec.walker(c)
        k = T if max_rows is None else min(T, max(1, max_rows // (2 * n)))
        fell = np.flatnonzero(w["done"])
        k = min(k, int(fell[0]) + 1) if fell.size else k  # up to the fall: later states are frozen or reset
        sen = C.qpos_sensors(env.mj_models[c], w["qpos"][:k], w["qvel"][:k])
        sen["foot_contact"] = w["obs"][:k, 27:29]  # the env's own contact flags (observation entries 27:29)
        stride = float(consts[c].stride_time_s)
        for tick in (1, 0):
            j = 0 if tick else spec.substeps - 1
            block = dict(sen)
            block["gait_phase"] = np.array([C.phase_at(float(p), j, spec, stride) for p in w["phase_before"][:k]])[:, None]
            block["held_action"] = w["prev_action"][:k] if tick else w["action"][:k]
            block["policy_tick"] = np.full((k, 1), float(tick))
            if reference_inputs:
                for name, v in consts[c].arrays().items():
                    block[name] = np.broadcast_to(v, (k,) + v.shape)
            block["_combination"] = np.full(k, c)
            block["_step"] = np.arange(k)
            for name, v in block.items():
                rows.setdefault(name, []).append(np.asarray(v))
    return {k: np.concatenate(v).astype(np.int64 if k.startswith("_") else np.float32) for k, v in rows.items()}


# ---------------------------------------------------------------------------------------------- the C walker


@dataclasses.dataclass
class CRecord:
    """What ``drive_c_walker`` recorded after each control step (NumPy): walker_metrics' signals."""

    signals: dict[str, np.ndarray]
    seconds: float
    law_calls: int


def c_fallen(env, walker, leg_length_m: float) -> bool:
    """The env's fall test on the C walker's root (hip height, trunk pitch, finite state); the knee/head
    ground contact test is not repeated here."""
    t = env.config.termination
    q = walker.data.qpos
    return bool(not np.all(np.isfinite(q)) or not np.all(np.isfinite(walker.data.qvel))
                or q[1] < t.min_hip_height_frac * leg_length_m or abs(q[2]) > t.max_trunk_pitch_rad)


def drive_c_walker(env, combination: int, start_state, law: Callable[[Mapping[str, np.ndarray]], tuple[np.ndarray, np.ndarray]],
                   seconds: float = 10.0) -> CRecord:
    """The MuJoCo C walker of ``combination`` from ``start_state`` (an unbatched env State), driven for
    ``seconds`` by ``law(inputs) -> (torque [n_act], action [n_act])``, called once per physics step with the
    ``SENSOR_INPUTS`` of that step (unbatched, float32): the robot's loop. Phase bookkeeping as ``CWalker``.
    With ``env.control.sensing_delay_steps`` = k > 0 the actuated joints' angles and rates reach the law as the
    env's PD reads them, k physics steps late (``CWalker.sensed_by_pd``): a robot's sensors deliver them so."""
    from gait_mjx.envs.mujoco_c import CWalker

    spec = C.LawSpec.from_env_config(env.config)
    subj = env.subjects[env.combinations[combination][0]]
    stride = float(subj.stride_time_s)
    leg = float(np.asarray(env.combination_sys(combination).leg_length_m))
    radius = float(env.config.model.contact_radius_m)
    w = CWalker(env, combination)
    w.set_state(start_state)
    held = np.zeros(spec.n_act, np.float32)
    n_steps = int(round(seconds / env.dt))
    ix = C.qpos_indices(w.model)["joints"]
    act_ix = [C.JOINTS.index(a) for a in spec.actuated]  # the actuated joints among the joint sensors
    sig: dict[str, list] = {k: [] for k in ("q", "q_ref", "torque_nm", "foot_contact", "forward_velocity_mps", "done")}
    calls, fallen = 0, False
    for _ in range(n_steps):
        phase0 = w.phase
        tau = np.zeros(spec.n_act)
        for j in range(spec.substeps):
            x = C.c_walker_sensors(w, radius)
            if spec.sensing_delay_steps:
                late = w.sensed_by_pd()
                x["joint_angle_rad"] = x["joint_angle_rad"].copy()
                x["joint_rate_radps"] = x["joint_rate_radps"].copy()
                x["joint_angle_rad"][act_ix], x["joint_rate_radps"][act_ix] = late[0], late[1]
            x["gait_phase"] = np.array([C.phase_at(phase0, j, spec, stride)])
            x["held_action"] = held
            x["policy_tick"] = np.array([1.0 if j == 0 else 0.0])
            tau, held = law({k: np.asarray(v, np.float32) for k, v in x.items()})
            calls += 1
            w.step_torque(np.asarray(tau, np.float64))
        w.phase = (phase0 + env.dt * (1.0 / stride)) % 1.0
        fallen = fallen or c_fallen(env, w, leg)
        sig["q"].append(w.data.qpos[ix].copy())
        sig["q_ref"].append(w.reference_q())
        sig["torque_nm"].append(np.asarray(tau, np.float64))
        sig["foot_contact"].append(C.c_walker_sensors(w, radius)["foot_contact"])
        sig["forward_velocity_mps"].append(float(w.data.qvel[0]))
        sig["done"].append(fallen)
    return CRecord(signals={k: np.asarray(v) for k, v in sig.items()}, seconds=n_steps * env.dt, law_calls=calls)


def tracking_metrics(signals: Mapping[str, np.ndarray], dt: float, subject, cycles=None) -> dict[str, Any]:
    """``gait-mjx eval``'s metrics of one walker's record (``evaluation.metrics.walker_metrics``)."""
    from gait_mjx.evaluation.metrics import CycleConfig, walker_metrics

    cfg = cycles or CycleConfig(transient_cycles=2, keep_cycles=5)
    keep = ("q", "q_ref", "torque_nm", "foot_contact", "forward_velocity_mps", "done")
    return walker_metrics({k: signals[k] for k in keep if k in signals}, dt, cfg,
                          subject_speed_mps=float(subject.speed_mps), subject_stride_s=float(subject.stride_time_s))


def rmse_pair(m: Mapping[str, Any], metric: str = "per_cycle") -> tuple[float | None, float | None]:
    """(hip, knee) RMSE (rad) of a ``tracking_metrics`` result: ``per_cycle`` = the mean per-cycle RMSE over the
    kept cycles (gait-mjx eval's headline; None without kept cycles), ``record`` = over the whole usable record."""
    r = (m.get("rmse_rad") or {}) if metric == "per_cycle" else ((m.get("record") or {}).get("rmse_rad") or {})
    f = lambda k: None if r.get(k) is None else float(r[k][0] if isinstance(r[k], (list, tuple)) else r[k])  # noqa: E731
    return f("hip"), f("knee")


def common_metric(*results: Mapping[str, Any]) -> str:
    """``per_cycle`` when every result has kept cycles, else ``record`` (short checks, falls)."""
    return "per_cycle" if all(None not in rmse_pair(m) for m in results) else "record"
