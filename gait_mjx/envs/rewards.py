"""The method's reward (Eq. 27) as seven named terms, and Eq. 28's effort.

    Q = r_speed - p_trunk + r_survival - p_zhip - p_za - p_pd - p_effort

Each term function returns its raw (unscaled, non-negative) value; ``combine`` multiplies by the
configured rate scale (per second) and by the control period, and gives bonuses a + sign and penalties
a - sign. The scales are rates so that a 10 s episode's return does not depend on the control rate.

=========== ===================================================== ============ =========================
term        raw value                                             unit         default scale (per s)
=========== ===================================================== ============ =========================
r_speed     exp(-((v_x - v_ref) / sigma_v)^2)                     1 (0..1)     20   (sigma_v = 0.3 m/s)
p_trunk     pitch^2 (trunk pitch from vertical; upright = 0)      rad^2        20
r_survival  1 while not fallen                                    1            20
p_zhip      (z_hip - z_hip_ref(phase))^2                          m^2          500
p_za        sum_feet max(0, z_ankle_ref(phase) - z_ankle)^2        m^2          500
            (z_ref: by default the walker's own hip/ankle heights in the reference pose, lowest heel/toe
            on the floor - env config ``height_reference="model"``; "reference" uses the file's heights)
p_pd        sum_{hip,knee x 2} (q - q_ref(phase))^2               rad^2        50
p_effort    sum_i tau_i^2 (Eq. 28, eta = scale * dt)              (N*m)^2      1e-4
r_track     mean_{hip,knee x 2} exp(-((q - q_ref) / sigma_q)^2)    1 (0..1)     0 (off; sigma_q 0.05 rad)
p_smooth    sum_i (a_i - a_prev_i)^2 (action rate of the residual) 1            0 (off)
p_residual  sum_i a_i^2 (size of the residual action)              1            0 (off)
p_trate     sum_i ((tau_i - tau_prev_i) / dt)^2 (applied torque   (N*m/s)^2    0 (off)
            rate between control steps, at the last physics step: what the evaluation's torque-rate RMS
            measures, PD + feedforward + residual together)
p_trate_    sum_i mean_j ((tau_ij - tau_i,j-1) / dt_phys)^2 (the   (N*m/s)^2    0 (off)
physics     applied torque's rate at every physics step j of the control step: what the evaluation's
            physics-rate sampling measures, a buzz faster than the control rate included)
=========== ===================================================== ============ =========================

``r_track``, ``p_smooth``, ``p_residual``, ``p_trate`` and ``p_trate_physics`` are not in Eq. 27: a bounded tracking bonus (its gradient does
not vanish near zero error the way a quadratic's does relative to the other terms, and a large error cannot
swamp the return), a penalty on how fast the residual changes (the method's smoothness claim), and one on
how large it is (residual RL's usual regulariser: the residual departs from PD only where that pays), and
one on the rate of the whole applied torque (the evaluation's smoothness metric itself: PD's own torque
changes are in it, so the policy is charged for the PD torque its motion causes), and the same at the physics
rate (the delayed PD loop's buzz, which the control-rate samples alias, included). All
are off by default; the named configs set them (``gait_mjx.training.config.rehab_env_config``).

Scale of a 10 s episode (1000 steps at 100 Hz): a perfect tracker that walks at the subject's speed
and stays up collects r_survival + r_speed = 200 + 200 = 400 minus its effort (hip/knee torques of
~20-40 N*m rms: ~2-6); with model-consistent height references its height/clearance terms are ~0:
about 390. The stopping rule "mean over
100 episodes > 250" then needs episodes that stay up most of the 10 s at roughly the right speed;
a walker falling after t seconds scores at most 40 * t.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

TERMS = ("r_speed", "p_trunk", "r_survival", "p_zhip", "p_za", "p_pd", "p_effort", "r_track", "p_smooth", "p_residual",
         "p_trate", "p_trate_physics")
SIGNS = {"r_speed": 1.0, "p_trunk": -1.0, "r_survival": 1.0, "p_zhip": -1.0, "p_za": -1.0, "p_pd": -1.0, "p_effort": -1.0,
         "r_track": 1.0, "p_smooth": -1.0, "p_residual": -1.0, "p_trate": -1.0,
         "p_trate_physics": -1.0}


@dataclasses.dataclass(frozen=True)
class RewardConfig:
    """Rate scales (per second) of the seven Eq. 27 terms and the extra ones (r_track, p_smooth, p_residual, p_trate,
    p_trate_physics), and their tolerances."""

    r_speed: float = 20.0
    p_trunk: float = 20.0
    r_survival: float = 20.0
    p_zhip: float = 500.0
    p_za: float = 500.0
    p_pd: float = 50.0
    p_effort: float = 1e-4
    r_track: float = 0.0
    p_smooth: float = 0.0
    p_residual: float = 0.0
    p_trate: float = 0.0
    p_trate_physics: float = 0.0
    speed_sigma_mps: float = 0.3
    track_sigma_rad: float = 0.05

    def scales(self) -> dict[str, float]:
        return {t: float(getattr(self, t)) for t in TERMS}


def r_speed(forward_velocity: jax.Array, target_speed: jax.Array, sigma: float) -> jax.Array:
    """exp(-((v - v_ref) / sigma)^2): 1 at the subject's walking speed."""
    return jnp.exp(-jnp.square((forward_velocity - target_speed) / sigma))


def p_trunk(trunk_pitch: jax.Array) -> jax.Array:
    """Trunk pitch squared (rad^2): upright = 0."""
    return jnp.square(trunk_pitch)


def r_survival(done: jax.Array) -> jax.Array:
    """1 while the walker is up, 0 on the step it falls."""
    return 1.0 - done.astype(jnp.float32)


def p_zhip(hip_height: jax.Array, hip_height_ref: jax.Array) -> jax.Array:
    """Pelvis (hip joint) height error squared (m^2)."""
    return jnp.square(hip_height - hip_height_ref)


def p_za(ankle_heights: jax.Array, ankle_heights_ref: jax.Array) -> jax.Array:
    """Swing-foot clearance: squared shortfall of each ankle's height below its reference (m^2).

    Only a foot lower than its reference counts; in stance the reference is at the ground height, so
    the term acts in swing (toe stubbing / dragging), as the method's 'swing foot clearance'."""
    return jnp.sum(jnp.square(jnp.maximum(ankle_heights_ref - ankle_heights, 0.0)), axis=-1)


def p_pd(q: jax.Array, q_ref: jax.Array) -> jax.Array:
    """Imitation: sum of squared hip/knee tracking errors (rad^2)."""
    return jnp.sum(jnp.square(q - q_ref), axis=-1)


def r_track(q: jax.Array, q_ref: jax.Array, sigma: float) -> jax.Array:
    """Bounded tracking bonus: mean over joints of exp(-((q - q_ref) / sigma)^2), 1 at zero error."""
    return jnp.mean(jnp.exp(-jnp.square((q - q_ref) / sigma)), axis=-1)


def p_smooth(action: jax.Array, prev_action: jax.Array) -> jax.Array:
    """Action rate: sum of squared changes of the residual action from the previous control step."""
    return jnp.sum(jnp.square(action - prev_action), axis=-1)


def p_residual(action: jax.Array) -> jax.Array:
    """Size of the residual action: sum of its squares."""
    return jnp.sum(jnp.square(action), axis=-1)


def p_trate(torque: jax.Array, prev_torque: jax.Array, dt: float) -> jax.Array:
    """Applied-torque rate: sum of squared (tau - tau_prev) / dt between control steps ((N*m/s)^2)."""
    return jnp.sum(jnp.square((torque - prev_torque) / dt), axis=-1)


def p_trate_physics(rate_sq: jax.Array) -> jax.Array:
    """Applied-torque rate at the physics rate ((N*m/s)^2): the sum over joints of ``rate_sq`` [..., n], each joint's
    mean over the control step's physics steps of the squared rate (``walker_env.physics_rate_sq``)."""
    return jnp.sum(rate_sq, axis=-1)


def p_effort(torque: jax.Array) -> jax.Array:
    """Eq. 28 without eta: sum of squared joint torques ((N*m)^2)."""
    return jnp.sum(jnp.square(torque), axis=-1)


def combine(raw: dict[str, jax.Array], config: RewardConfig, dt: float) -> tuple[jax.Array, dict[str, jax.Array]]:
    """Signed, scaled contribution of each term over one control step, and their sum (the reward)."""
    scales = config.scales()
    parts = {t: SIGNS[t] * scales[t] * dt * raw[t] for t in TERMS}
    total = sum(parts.values())
    return total, parts
