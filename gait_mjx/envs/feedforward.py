"""Feedforward torque of a subject's gait, found by iterative learning control (ILC) on the MuJoCo C twin.

Gait is periodic, so the torque that makes the walker follow the reference is a function of the gait
phase. ILC finds it the way a repetitive-control loop on the robot would: run the gait under
``PD + tau_ff(phase)``, take the mean applied torque per phase over the steady cycles, and move the
feedforward towards it:

    tau_ff <- (1 - gain) * tau_ff + gain * fourier_fit(phase, tau_applied)        (per iteration)

At convergence the PD part vanishes where the reference is followed, so ``tau_ff`` is the inverse dynamics
of the reference *on this walker in this rig* (contacts, lifters, harness included), which the two-link
model cannot give for a stance leg. The iteration with the lowest hip + knee RMSE is kept (iteration 0 is
plain PD, so the result is never worse than PD on the learning rollout). The torque is a Fourier series
of ``harmonics`` harmonics per actuated joint, ``[n_act, 2H+1]``, evaluated by
``gait_mjx.data.fourier.fourier_eval`` in the MJX env and by its NumPy twin ``fourier_eval_np`` in C.

Learnt per subject on the nominal link masses (the robot does not know a mass error), from the env's
deterministic reset at phase 0; the residual policy is then trained on top of it.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from gait_mjx.data.fourier import fit_fourier


@dataclasses.dataclass(frozen=True)
class FeedforwardResult:
    coeffs: np.ndarray  # [n_act, 2H+1] N*m, the kept iteration's feedforward
    rmse_rad: list[tuple[float, float]]  # (hip, knee) RMSE of every iteration (0 = plain PD)
    best_iteration: int


def rollout_pd_ff(env, combination: int, start_state, ff: np.ndarray | None, steps: int, skip: int):
    """``steps`` control steps of PD + feedforward ``ff`` (None: plain PD) with a zero residual on the MuJoCo
    C twin from ``start_state``: the phases and applied torques [T - skip, n_act] after ``skip`` steps, the
    (hip, knee) RMSE after ``skip`` (inf if the walker fell or went non-finite), and whether it stayed up."""
    from gait_mjx.envs.mujoco_c import CWalker

    zero = np.zeros(env.action_size)
    hk, hr = env.layout.tracked_qpos, env.layout.tracked_ref
    w = CWalker(env, combination)
    w.set_state(start_state)
    w.set_feedforward(ff)
    phases, taus, errs = [], [], []
    for t in range(steps):
        phase0 = w.phase
        tau = w.control_step(zero)
        if t >= skip:
            phases.append(phase0)
            taus.append(tau)
            errs.append(w.data.qpos[hk] - w.reference_q()[hr])
    e = np.asarray(errs)
    ok = bool(np.all(np.isfinite(e)) and w.data.qpos[1] > 0.5 * float(env.combination_sys(combination).leg_length_m))
    rm = np.sqrt(np.mean(e**2, axis=0)) if ok else np.full(4, np.inf)
    return np.asarray(phases), np.asarray(taus), (float(np.mean(rm[[0, 2]])), float(np.mean(rm[[1, 3]]))), ok


def learn_feedforward(env, combination: int, start_state, iterations: int, harmonics: int, gain: float,
                      seconds: float = 5.0, transient_s: float = 2.0) -> FeedforwardResult:
    """ILC on combination ``combination`` of ``env`` (a WalkerEnv) from ``start_state`` (an unbatched env state).

    Each iteration runs ``seconds`` of the control law with a zero residual in MuJoCo C and fits the applied
    torque over the samples after ``transient_s``."""
    ff = np.zeros((env.action_size, 2 * harmonics + 1))
    best, best_err, history = ff.copy(), np.inf, []
    steps = int(round(seconds / env.dt))
    skip = int(round(transient_s / env.dt))
    for it in range(iterations + 1):
        phases, taus, err, ok = rollout_pd_ff(env, combination, start_state, ff, steps, skip)
        history.append(err)
        if sum(err) < best_err:
            best, best_err = ff.copy(), sum(err)
        if it < iterations and ok:
            fit = fit_fourier(phases, taus, harmonics)
            ff = (1.0 - gain) * ff + gain * fit
    best_it = int(np.argmin([sum(h) for h in history]))
    return FeedforwardResult(coeffs=best, rmse_rad=history, best_iteration=best_it)
