"""Feedforward torque of a subject's gait, found by iterative learning control (ILC) on the MuJoCo C twin.

Gait is periodic, so the torque that makes the walker follow the reference is a function of the gait
phase. ILC finds it the way a repetitive-control loop on the robot would: run the gait under
``PD + tau_ff(phase)``, take the mean applied torque per phase over the steady cycles, and move the
feedforward towards it:

    tau_ff <- (1 - gain) * tau_ff + gain * fourier_fit(phase, tau_applied)        (per iteration)

(``control.feedforward_signal=undelayed``: instead of the applied torque of each control step, the law's torque on
the joints' present state at every physics step, at its own phase, moved ``control.feedforward_lead_s`` earlier;
``rollout_pd_ff``.) At convergence the PD part vanishes where the reference is followed, so ``tau_ff`` is the inverse dynamics
of the reference *on this walker in this rig* (contacts, lifters, harness included), which the two-link
model cannot give for a stance leg. The iteration with the lowest hip + knee RMSE is kept (iteration 0 is
plain PD, so the result is never worse than PD on the learning rollout). The torque is a Fourier series
of ``harmonics`` harmonics per actuated joint, ``[n_act, 2H+1]``, evaluated by
``gait_mjx.data.fourier.fourier_eval`` in the MJX env and by its NumPy twin ``fourier_eval_np`` in C.

Learnt per subject on the nominal link masses (the robot does not know a mass error), from the env's
deterministic reset at phase 0; the residual policy is then trained on top of it. The env runs the subjects'
``learn_feedforward`` in worker processes where the host has the cores (``gait_mjx.envs.feedforward_workers``).

The C twin and the MJX walker are the same model in two engines, but a gait this close to two attractors
can go different ways in them: for held-out subject 2014031 the C twin's best iteration tracks at
0.011 rad in C and puts the MJX walker into a forward-leaning, toe-walking gait (0.26 rad) after ~4 s.
With ``control.feedforward_check_s`` > 0, ``check_on_mjx`` runs every iteration's feedforward on the MJX
walker itself (one batched rollout of all subjects x iterations) and the best there is kept (iteration 0,
plain PD, is a candidate, so the kept one is never worse than PD on that rollout by more than
``CHECK_TIE_FRACTION``): of the iterations within 5 % of the best there, the one the C twin scores lowest,
so that the choice does not hang on a batch-size-dependent rounding of a sensitive gait.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gait_mjx.control.pd import FEEDFORWARD_SIGNALS
from gait_mjx.data.fourier import design_matrix, fit_fourier


@dataclasses.dataclass(frozen=True)
class FeedforwardResult:
    coeffs: np.ndarray  # [n_act, 2H+1] N*m, the kept iteration's feedforward
    rmse_rad: list[tuple[float, float]]  # (hip, knee) RMSE of every iteration (0 = plain PD) on the C twin
    best_iteration: int
    candidates: np.ndarray | None = None  # [iterations + 1, n_act, 2H+1] N*m: every iteration's feedforward
    check_rmse_rad: list[tuple[float, float]] | None = None  # the same on the MJX walker (check_on_mjx), if run
    # with the online adaptation on: plain PD with the adaptation off on the MJX walker (hip, knee), and whether
    # the kept feedforward adapts (False: no candidate adapting beat it, and the subject keeps plain PD, held)
    check_held_pd_rmse_rad: tuple[float, float] | None = None
    adapt: bool = True


def rollout_pd_ff(env, combination: int, start_state, ff: np.ndarray | None, steps: int, skip: int,
                  signal: str = "applied", lead_s: float = 0.0):
    """``steps`` control steps of PD + feedforward ``ff`` (None: plain PD) with a zero residual on the MuJoCo
    C twin from ``start_state``: the phases and torques after ``skip`` steps, the (hip, knee) RMSE after
    ``skip`` (inf if the walker fell or went non-finite), and whether it stayed up.

    ``signal`` (``control.feedforward_signal``) picks the torques: "applied" = the applied torque of every control
    step [T - skip, n_act] (its last physics step's), labelled with the step's starting phase; "undelayed" = at
    every physics step [(T - skip) * substeps, n_act], the law's torque on the joint state as it is then (not as
    ``control.sensing_delay_steps`` delayed sensors read it), labelled with that step's own phase. ILC on the first
    drives the mean *sensed* PD torque to zero, which leaves a true error of about the delay times the joint rate,
    and fits torques 4 physics steps (8 ms) off their phase; on the second the true error's. ``lead_s``
    (``control.feedforward_lead_s``): every label moved that much earlier (an ILC's learning lead; what it moves,
    the whole torque or only its PD part: ``control.feedforward_lead_shifts``, ``lead_error_only``)."""
    from gait_mjx.envs.mujoco_c import CWalker

    if signal not in FEEDFORWARD_SIGNALS:
        raise ValueError(f"rollout_pd_ff: signal must be one of {FEEDFORWARD_SIGNALS}, got {signal!r}")
    zero = np.zeros(env.action_size)
    hk, hr = env.layout.tracked_qpos, env.layout.tracked_ref
    w = CWalker(env, combination)
    w.set_state(start_state)
    w.set_feedforward(ff)
    phases, taus, errs = [], [], []
    rate = env.physics_dt / w.stride_time_s  # phase per physics step
    lead = lead_s / w.stride_time_s  # phase
    for t in range(steps):
        phase0 = w.phase
        if signal == "undelayed" and t >= skip:
            sub = iter(range(1, env.substeps + 1))

            def record():  # after physics step j of this control step: the state at phase0 + j * rate
                ph = (phase0 + next(sub) * rate) % 1.0
                phases.append((ph - lead) % 1.0)
                taus.append(w.undelayed_torque(ph, zero))

            tau = w.control_step(zero, record)
        else:
            tau = w.control_step(zero)
            if t >= skip:
                phases.append((phase0 - lead) % 1.0)
                taus.append(tau)
        if t >= skip:
            errs.append(w.data.qpos[hk] - w.reference_q()[hr])
    e = np.asarray(errs)
    ok = bool(np.all(np.isfinite(e)) and w.data.qpos[1] > 0.5 * float(env.combination_sys(combination).leg_length_m))
    rm = np.sqrt(np.mean(e**2, axis=0)) if ok else np.full(4, np.inf)
    return np.asarray(phases), np.asarray(taus), (float(np.mean(rm[[0, 2]])), float(np.mean(rm[[1, 3]]))), ok


def lead_error_only(taus: np.ndarray, label_phases: np.ndarray, ff: np.ndarray, lead: float) -> np.ndarray:
    """The torques ``taus`` [N, n_act] (N*m) of ``rollout_pd_ff``, sampled at phase ``label_phases + lead`` and
    labelled ``label_phases``, with their feedforward part ``ff`` [n_act, 2H+1] moved back to its label
    (``control.feedforward_lead_shifts=error``): classic ILC's lead, u_k+1(phase) = u_k(phase) + L e_k(phase + lead),
    shifts the error (the PD part), not the feedforward already applied. Fitting the torques as sampled ("torque")
    shifts ``ff`` too, whose fixed point leaves a PD torque of ff(phase) - ff(phase + lead) (lead times the
    feedforward's rate). ``lead`` 0: ``taus`` unchanged."""
    if lead == 0.0:
        return taus
    h = (ff.shape[-1] - 1) // 2
    return taus - design_matrix(label_phases + lead, h) @ ff.T + design_matrix(label_phases, h) @ ff.T


def learn_feedforward(env, combination: int, start_state, iterations: int, harmonics: int, gain: float,
                      seconds: float = 5.0, transient_s: float = 2.0, derivative_weight: float = 0.0) -> FeedforwardResult:
    """ILC on combination ``combination`` of ``env`` (a WalkerEnv) from ``start_state`` (an unbatched env state).

    Each iteration runs ``seconds`` of the control law with a zero residual in MuJoCo C and fits the torques of
    ``control.feedforward_signal`` (``rollout_pd_ff``) over the samples after ``transient_s`` (``derivative_weight`` > 0: a smoothing fit, see
    ``gait_mjx.data.fourier.fit_fourier``; measured by ``experiments/feedforward_choice.py --derivative-weights``)."""
    ff = np.zeros((env.action_size, 2 * harmonics + 1))
    lead = env.config.control.feedforward_lead_s / float(env.subjects[env.combinations[combination][0]].stride_time_s)  # phase, as rollout_pd_ff's
    best, best_err, history, candidates = ff.copy(), np.inf, [], []
    steps = int(round(seconds / env.dt))
    skip = int(round(transient_s / env.dt))
    for it in range(iterations + 1):
        phases, taus, err, ok = rollout_pd_ff(env, combination, start_state, ff, steps, skip,
                                              env.config.control.feedforward_signal, env.config.control.feedforward_lead_s)
        history.append(err)
        candidates.append(ff.copy())
        if sum(err) < best_err:
            best, best_err = ff.copy(), sum(err)
        if it < iterations and ok:
            if env.config.control.feedforward_lead_shifts == "error":
                taus = lead_error_only(taus, phases, ff, lead)
            fit = fit_fourier(phases, taus, harmonics, derivative_weight)
            ff = (1.0 - gain) * ff + gain * fit
    best_it = int(np.argmin([sum(h) for h in history]))
    return FeedforwardResult(coeffs=best, rmse_rad=history, best_iteration=best_it, candidates=np.stack(candidates))


def _check_program(env, axes, n: int, steps: int, skip: int, rates: bool = False):
    """The jitted batched rollout of ``check_on_mjx``: (sys_v, state0) -> (fell [n], squared errors [n, 4]); with
    ``rates`` also the summed mean squares over the actuated joints of the applied torque's rate [n], sampled at the
    control rate after ``skip`` (``info["torque"]``, the tables' sampling) and at the physics rate
    (``info["torque_rate_sq_physics"]``), for ``check_rates_on_mjx``."""
    import jax
    import jax.numpy as jnp

    hk, hr = env.layout.tracked_qpos, env.layout.tracked_ref
    zero = jnp.zeros((n, env.action_size), jnp.float32)

    def run(sys_v, state):
        if env.uses_feedforward_adaptation:  # each slot adapts from its candidate, as the env's reset starts from the kept one
            state = state.replace(info={**state.info, "ff_adapt": sys_v.ff_coeffs.astype(jnp.float32)})

        def body(carry, t):
            st, fell, sq, *acc = carry
            ns = jax.vmap(env.step_with_sys, in_axes=(axes, 0, 0))(sys_v, st, zero)
            e = ns.pipeline_state.qpos[:, hk] - ns.info["q_ref"][:, hr]
            fell = fell | (ns.done > 0.5) | ~jnp.all(jnp.isfinite(e), axis=-1)
            sq = sq + jnp.where((t >= skip) & ~fell[:, None], jnp.square(e), 0.0)
            if rates:
                d = (ns.info["torque"] - st.info["torque"]) / env.dt
                acc = [acc[0] + jnp.where((t > skip) & ~fell, jnp.mean(jnp.square(d), axis=-1), 0.0),
                       acc[1] + jnp.where((t >= skip) & ~fell, jnp.mean(ns.info["torque_rate_sq_physics"], axis=-1), 0.0)]
            return (ns, fell, sq, *acc), None

        init = (state, jnp.zeros((n,), bool), jnp.zeros((n, len(hk)), jnp.float32))
        if rates:
            init = init + (jnp.zeros((n,), jnp.float32), jnp.zeros((n,), jnp.float32))
        (_, fell, sq, *acc), _ = jax.lax.scan(body, init, jnp.arange(steps))
        return (fell, sq, *acc)

    return jax.jit(run)


def _check_inputs(env, combinations, coeffs, seconds: float, transient_s: float, adapt=None, rates: bool = False):
    import jax.numpy as jnp

    sys_v, axes = env.slot_sys(combinations)  # every leaf batched (the adaptation's gain included)
    sys_v = sys_v.replace(ff_coeffs=jnp.asarray(coeffs, jnp.float32))
    if adapt is not None:  # [N] 0 / 1: the slots whose feedforward is held (0) though the env adapts
        sys_v = sys_v.replace(ff_adapt_per_cycle=sys_v.ff_adapt_per_cycle * jnp.asarray(adapt, jnp.float32))
    steps = int(round(seconds / env.dt))
    skip = int(round(transient_s / env.dt))
    return _check_program(env, axes, len(combinations), steps, skip, rates), sys_v, steps, skip


def check_key(env, combinations, seconds: float, transient_s: float, sys_v, state0) -> tuple:
    """The ``gait_mjx.program_key`` of ``check_on_mjx``'s program for these slots and arguments."""
    from gait_mjx.program_key import program_key

    steps, skip = int(round(seconds / env.dt)), int(round(transient_s / env.dt))
    return program_key(("check_on_mjx", env.program_key, tuple(int(c) for c in combinations), steps, skip), sys_v, state0)


def compile_lowered(name: str, lowered, key=None):
    """The default ``compiler``: compile ``lowered`` (a ``jax.stages.Lowered``, or a function of no arguments
    that lowers it) here and now. A ``compiler(name, lowered, key)`` -> compiled executable may instead hand
    over one compiled before (``gait_mjx.training.precompile.Precompile.compile``): ``key``
    (``gait_mjx.program_key``) names the program without lowering it."""
    return (lowered() if callable(lowered) else lowered).compile()


def _hip_knee_rmse(sq, scored_steps: int) -> np.ndarray:
    """[N, 2]: the (hip, knee) RMSE (rad, mean of the two legs) from the check program's summed squared errors
    ``sq`` [N, 4] (hip_r, knee_r, hip_l, knee_l) over ``scored_steps`` control steps."""
    rm = np.sqrt(np.asarray(sq, np.float64) / max(scored_steps, 1))
    return np.stack([rm[:, [0, 2]].mean(axis=1), rm[:, [1, 3]].mean(axis=1)], axis=1)


def check_on_mjx(env, combinations, starts, coeffs: np.ndarray, seconds: float, transient_s: float,
                 compiler=compile_lowered, adapt=None) -> np.ndarray:
    """PD + feedforward with a zero residual on the MJX walker, one batched rollout over slots.

    ``env``: a WalkerEnv with the feedforward on; slot i runs combination ``combinations[i]`` with the
    feedforward ``coeffs[i]`` ([N, n_act, 2H+1] N*m) from the unbatched env state ``starts[i]`` for
    ``seconds``. Returns [N, 2]: the (hip, knee) RMSE (rad) after ``transient_s``, inf for a slot that fell
    or went non-finite (as ``rollout_pd_ff`` scores the C twin). ``compiler("check", lowered)`` compiles
    the rollout (see ``compile_lowered``). ``adapt`` [N] (0 / 1): with the env's online adaptation on, the slots
    that hold their feedforward (0) instead (the same program: the gain is walker data)."""
    import jax

    program, sys_v, steps, skip = _check_inputs(env, combinations, coeffs, seconds, transient_s, adapt)
    state0 = stack_states(starts)
    key = check_key(env, combinations, seconds, transient_s, sys_v, state0)
    fell, sq = jax.device_get(compiler("check", lambda: program.lower(sys_v, state0), key)(sys_v, state0))
    out = _hip_knee_rmse(sq, steps - skip)
    out[np.asarray(fell)] = np.inf
    return out


def check_rates_on_mjx(env, combinations, starts, coeffs: np.ndarray, seconds: float, transient_s: float,
                       adapt=None) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``check_on_mjx``'s rollout (the same slots and arguments), also measuring the torque's smoothness: (the (hip,
    knee) RMSE [N, 2] rad, the torque-rate RMS over the actuated joints [N] N*m/s at the control rate (the tables'
    sampling) and [N] at the physics rate, both after ``transient_s``, and [N] whether the slot fell or went
    non-finite; a fallen slot's numbers stop where it fell). A diagnostic (``experiments/feedforward_candidates_rate.py``),
    compiled here and now: the check itself (``keep_best_on_mjx``) does not rank by smoothness."""
    import jax

    program, sys_v, steps, skip = _check_inputs(env, combinations, coeffs, seconds, transient_s, adapt, rates=True)
    fell, sq, rate_c, rate_p = jax.device_get(program(sys_v, stack_states(starts)))
    return (_hip_knee_rmse(sq, steps - skip), np.sqrt(np.asarray(rate_c, np.float64) / max(steps - skip - 1, 1)),
            np.sqrt(np.asarray(rate_p, np.float64) / max(steps - skip, 1)), np.asarray(fell))


def stack_states(states):
    """Unbatched env states stacked into one batch on the default device, as the check's program takes them.

    Stacked on the host and put on the device once: ``jnp.stack`` per leaf compiles a small program for every
    leaf shape on its first use (~4 s for the check's ~100 leaves on a cold start); the values, dtypes and
    placement are the same."""
    import jax

    host = jax.tree.map(lambda *x: np.stack(x), *jax.device_get(list(states)))
    return jax.device_put(host, jax.devices()[0])


def lower_check(env, combinations, start_shape, seconds: float, transient_s: float, starts=None, coeffs=None):
    """``check_on_mjx``'s program for these slots, lowered (``jax.stages.Lowered``): for the start state's
    shapes ``start_shape`` (unbatched, ``jax.eval_shape`` of the twin's reset) and a zero feedforward (it is an
    argument), or for the given ``starts`` and ``coeffs`` as ``check_on_mjx`` lowers it. The first is the
    second's program before the ILC has run (``gait_mjx.training.precompile``)."""
    return lower_check_keyed(env, combinations, start_shape, seconds, transient_s, starts, coeffs)[0]


def lower_check_keyed(env, combinations, start_shape, seconds: float, transient_s: float, starts=None, coeffs=None):
    """``(lower_check(...), check_key(...))``: the lowered program and its ``gait_mjx.program_key``."""
    import jax

    n = len(combinations)
    if coeffs is None:
        coeffs = np.zeros((n, env.action_size, 2 * env.config.control.feedforward_harmonics + 1))
    program, sys_v, _, _ = _check_inputs(env, combinations, coeffs, seconds, transient_s)
    if starts is not None:
        state0 = stack_states(starts)
    else:
        # the real starts are a jitted reset's outputs, committed to the default device: a different signature otherwise
        placed = jax.sharding.SingleDeviceSharding(jax.devices()[0])
        state0 = jax.tree.map(lambda x: jax.ShapeDtypeStruct((n,) + tuple(x.shape), x.dtype, sharding=placed), start_shape)
    return program.lower(sys_v, state0), check_key(env, combinations, seconds, transient_s, sys_v, state0)


# MJX scores within this fraction of the best on the MJX walker count as equal, and the C twin ranks them: a gait
# near two attractors scores differently in batches of another size (2014001's iterations 7 and 8: 0.0197 / 0.0195
# with the five default subjects, 0.0195 / 0.0196 beside one other subject; hip + knee RMSE, rad), while the C
# twin runs one walker alone. The gait changes the check is for cost 2-30 x, far outside it.
CHECK_TIE_FRACTION = 0.05


def pick_candidate(check_rmse, twin_rmse, tie_fraction: float = CHECK_TIE_FRACTION) -> int:
    """The kept candidate: of those whose hip + knee RMSE on the MJX walker (``check_rmse``, [(hip, knee)] per
    candidate) is within ``tie_fraction`` of the lowest there, the one with the lowest on the C twin
    (``twin_rmse``, the same), the first of equals. Without a finite MJX score, candidate 0 (plain PD)."""
    mjx = np.asarray([sum(e) for e in check_rmse], np.float64)
    finite = np.isfinite(mjx)
    if not finite.any():
        return 0
    near = np.flatnonzero(finite & (mjx <= mjx[finite].min() * (1.0 + tie_fraction)))
    twin = np.asarray([sum(twin_rmse[k]) for k in near], np.float64)
    return int(near[int(np.argmin(np.where(np.isnan(twin), np.inf, twin)))])


def keep_best_on_mjx(env, learnt, seconds: float, transient_s: float, compiler=compile_lowered,
                     tie_fraction: float = CHECK_TIE_FRACTION) -> list[FeedforwardResult]:
    """``learnt``: ``(combination, start_state, FeedforwardResult)`` per walker. Every candidate of every result
    runs in one ``check_on_mjx`` rollout on its walker from its start; each result comes back keeping the
    candidate ``pick_candidate`` chooses (the lowest hip + knee RMSE there, near-equals ranked by the C twin),
    with ``check_rmse_rad`` filled in. With the env's online adaptation on, every candidate adapts from where it
    starts, and one more slot per walker runs plain PD with the adaptation off: where it beats every adapting
    candidate (the adaptation walking a subject into another gait), the walker keeps plain PD, held
    (``adapt`` False): the check never leaves a subject worse than plain PD."""
    adapting = env.uses_feedforward_adaptation
    slots = [(w, k, True) for w, (_, _, res) in enumerate(learnt) for k in range(len(res.candidates))]
    if adapting:
        slots += [(w, 0, False) for w in range(len(learnt))]
    err = check_on_mjx(env, [learnt[w][0] for w, _, _ in slots], [learnt[w][1] for w, _, _ in slots],
                       np.stack([learnt[w][2].candidates[k] for w, k, _ in slots]), seconds, transient_s, compiler,
                       np.asarray([a for _, _, a in slots], np.float32) if adapting else None)
    out = []
    for w, (_, _, res) in enumerate(learnt):
        mine = [tuple(float(x) for x in err[j]) for j, (sw, _, a) in enumerate(slots) if sw == w and a]
        held = next((tuple(float(x) for x in err[j]) for j, (sw, _, a) in enumerate(slots) if sw == w and not a), None)
        scores, twin = (mine, res.rmse_rad) if held is None else (mine + [held], list(res.rmse_rad) + [res.rmse_rad[0]])
        k = pick_candidate(scores, twin, tie_fraction)
        keep_held = held is not None and k == len(mine)  # plain PD, held, is the best there
        k = 0 if keep_held else k
        out.append(dataclasses.replace(res, coeffs=res.candidates[k], best_iteration=k, check_rmse_rad=mine,
                                       check_held_pd_rmse_rad=held, adapt=not keep_held))
    return out


def learn_subjects(env, subject_indices, compiler=None) -> tuple[dict[int, FeedforwardResult], dict[str, float]]:
    """The feedforward of each subject of ``env`` (a WalkerEnv with the feedforward on) in ``subject_indices``.

    ILC (``learn_feedforward``) on each subject's nominal-mass walker of the MuJoCo C twin
    (``env.feedforward_twin()``), from its deterministic phase-0 reset, in worker processes on a host with the
    cores (``gait_mjx.envs.feedforward_workers``; ``GAIT_MJX_ILC_WORKERS``); then, with
    ``control.feedforward_check_s`` > 0, every iteration on the MJX walker (``keep_best_on_mjx``, compiled by
    ``compiler``, default ``compile_lowered``). Returns ({subject index: FeedforwardResult}, wall times in s of
    the start states ``start_s`` (the reset's compile, mostly; the workers start up meanwhile), the ILC beyond them
    ``ilc_s`` and the check ``check_s``, its compile included)."""
    import time

    from gait_mjx.envs.feedforward_workers import learn_feedforward_started

    ctl = env.config.control
    todo = list(subject_indices)
    timing: dict[str, float] = {}
    twin = env.feedforward_twin()
    nominal = [env.nominal_combination(i) for i in todo]

    def start_states():  # called by the ILC once its worker processes are launched (they start up meanwhile)
        t = time.monotonic()
        out = env.feedforward_start_states(nominal, twin)
        timing["start_s"] = time.monotonic() - t
        return out

    t0 = time.monotonic()
    results, start_list = learn_feedforward_started(
        twin, nominal, start_states, ctl.feedforward_iterations, ctl.feedforward_harmonics, ctl.feedforward_gain,
        seconds=ctl.feedforward_window_s, transient_s=ctl.feedforward_transient_s)
    timing["ilc_s"] = time.monotonic() - t0 - timing["start_s"]  # the ILC beyond the start states
    starts = list(zip(nominal, start_list))  # (nominal combination, its start state)
    if ctl.feedforward_check_s > 0:  # every iteration's feedforward on the MJX walker itself; keep the best there
        t0 = time.monotonic()
        results = keep_best_on_mjx(env, [(c, st, res) for (c, st), res in zip(starts, results)], ctl.feedforward_check_s,
                                   ctl.feedforward_transient_s, compiler or compile_lowered)
        timing["check_s"] = time.monotonic() - t0
    return dict(zip(todo, results)), timing
