"""The rehabilitation rig's forces on the walker: harness, pelvis carriage (treadmill) and foot lifters.

A treadmill gait trainer of the Lokomat type holds the patient's pelvis over a treadmill (free to move
vertically, held fore-aft), unloads part of the body weight, holds the trunk upright, and lifts the
forefoot in swing with elastic foot lifters. Each piece is one pure function here, written once for
both engines: ``xp`` is ``jax.numpy`` for the MJX env and ``numpy`` for the MuJoCo C twin
(``gait_mjx.envs.mujoco_c``), so the two step the same law.

======================  ================================================================  ===========
piece                   law                                                                acts on
======================  ================================================================  ===========
body-weight support     F_z = fraction * m * g (constant force)                            HAT CoM
support damper          F_z = -c_z * v_z (a damper in the support's vertical guide)        root_z
trunk harness           tau = -k_p * pitch - c_p * pitch_rate                              root_pitch
pelvis carriage         F_x = -k_x * (x - v_belt * t) - c_x * (v_x - v_belt)               root_x
foot lifter             tau = k_l * max(0, rest - ankle) (dorsiflexion +; one-sided)       each ankle
======================  ================================================================  ===========

**The treadmill, as a frame.** A belt running backwards at ``v_belt`` under a pelvis held still is, by
Galilean invariance, the same mechanics as a pelvis carried forward at ``v_belt`` over a floor at rest:
a belt at constant speed is an inertial frame. The walker therefore keeps its static floor (the cheapest
MJX contact, sphere-plane) and the carriage holds the pelvis at ``x = v_belt * t``: every force, contact
and joint motion is the one on the treadmill; positions in the belt's frame are ``x - v_belt * t``
(the pelvis held within millimetres, the stance foot moving backwards at the belt speed). The carriage's
spring-damper is stiff (default 300 N/m per kg of body mass, about 21 kN/m at 70 kg, damping ratio ~0.9)
and applied as a pure force on ``root_x`` (no pitch moment, as a pelvis hold at the hip joints).

**The support's damper.** A constant unloading force leaves only 1 - fraction of gravity to hold the walker
on the belt: at 80 % support a push-off that a loaded walker absorbs lifts it off (a take-off at 0.3 m/s flies
2 cm for about 0.3 s at 0.2 g) and it lands on either foot, mid-stride. A trainer's vertical guide is not
frictionless (the parallelogram that carries the pelvis and the orthosis, the support's cable and its
controller); ``support.vertical_damping_ns_per_m_per_kg`` models that as a viscous force on ``root_z``, which
takes a hop's energy while the gait's slow vertical motion (a few cm at stride rate) costs little.

**Foot lifters** are elastic straps that pull the forefoot up. Here: a dorsiflexion torque on the ankle,
``k_l * max(0, rest - ankle)``, one-sided (a strap pulls, never pushes), scaled by body mass like the
passive ankle spring. In stance the ground carries the foot and the strap hardly matters; in swing it
holds the foot dorsiflexed so the toe clears the belt.
"""

from __future__ import annotations

from typing import Any


def harness_pitch_torque_nm(pitch: Any, pitch_rate: Any, stiffness_nm_per_rad: float, damping_nms_per_rad: float) -> Any:
    """Torque (N*m) of the trunk harness about the pitch axis: -k * pitch - c * pitch_rate."""
    return -stiffness_nm_per_rad * pitch - damping_nms_per_rad * pitch_rate


def support_damping_force_n(vz_mps: Any, damping_ns_per_m: Any) -> Any:
    """Vertical force (N) of the damper in the body-weight support's guide: -c * v_z."""
    return -damping_ns_per_m * vz_mps


def carriage_force_n(x_m: Any, vx_mps: Any, time_s: Any, belt_speed_mps: Any,
                     stiffness_n_per_m: Any, damping_ns_per_m: Any) -> Any:
    """Fore-aft force (N) of the pelvis carriage that holds the pelvis at ``belt_speed * t``."""
    return -stiffness_n_per_m * (x_m - belt_speed_mps * time_s) - damping_ns_per_m * (vx_mps - belt_speed_mps)


def lifter_torque_nm(ankle_rad: Any, stiffness_nm_per_rad: Any, rest_angle_rad: float, xp: Any) -> Any:
    """Dorsiflexion torque (N*m, >= 0) of an elastic foot lifter: k * max(0, rest - ankle)."""
    return stiffness_nm_per_rad * xp.maximum(rest_angle_rad - ankle_rad, 0.0)
