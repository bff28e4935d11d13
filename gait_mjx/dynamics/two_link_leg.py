"""The method's two-link leg as a MuJoCo model (``MjSpec``): thigh and shank, hip fixed in space.

Built from the same parameters as the analytic model, :class:`gait_mjx.dynamics.two_link.TwoLinkParams`
(or from a subject's :class:`gait_mjx.envs.anthropometry.BodySegments` through
:func:`gait_mjx.dynamics.two_link.leg_params`), so the two can be checked against each other.

Topology and conventions (identical to ``two_link.py`` and to the walker's leg)::

    world (x forward, z up, gravity -g z)
     +- thigh (hinge ``hip``, axis -y, at the origin)      CoM c1 below the hip on the thigh axis
         +- shank (hinge ``knee``, axis +y, l1 below)     CoM c2 below the knee on the shank axis
             [+- foot (welded, no joint, l2 below the knee)   with ``foot_body=True``]

* ``qpos = [q_hip, q_knee]`` one to one with the analytic ``q`` (and ``qvel = dq``): the hip axis -y makes
  positive ``q_hip`` swing the thigh forward (+x), the knee axis +y makes positive ``q_knee`` swing the
  shank backward relative to the thigh, so the shank's absolute angle is ``q_hip - q_knee``.
* Actuators: ``motor`` ``hip`` and ``knee`` (gear 1, ctrl = torque in N*m), optional ``ctrlrange``.
* Joint damping = the analytic viscous friction ``fv1``, ``fv2``; armature 0 (the analytic model has no
  reflected motor inertia); no joint limits, no contacts (visual geoms only, massless).
* Inertia is explicit per body (mass, CoM, ``inertia = [i, i, i]``; the hinges about y only see the
  y moment). With ``foot_body=True`` the shank carries the bare shank and a welded ``foot`` body carries
  the foot, at the place ``leg_params(include_foot=True)`` assumes; MuJoCo then combines the two
  itself, which checks the lumping.
* Sites: ``hip``, ``knee``, ``ankle``.
* Default integrator RK4 with a 1 ms step (float64, MuJoCo C): the checks of energy conservation and of
  the Lyapunov function need an accurate integrator, not the walker's fast Euler.
"""

from __future__ import annotations

import mujoco
import numpy as np

from gait_mjx.dynamics.two_link import TwoLinkParams, foot_offset_from_knee, leg_params

JOINT_NAMES = ("hip", "knee")
_INTEGRATORS = {
    "euler": mujoco.mjtIntegrator.mjINT_EULER,
    "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
    "implicit": mujoco.mjtIntegrator.mjINT_IMPLICIT,
    "rk4": mujoco.mjtIntegrator.mjINT_RK4,
}


def _inertial(body, mass: float, com_z: float, inertia: float) -> None:
    body.explicitinertial = True
    body.mass = float(mass)
    body.ipos = [0.0, 0.0, float(com_z)]
    body.inertia = [float(inertia)] * 3


def build_spec(
    params: TwoLinkParams | None = None,
    *,
    segments=None,
    foot_body: bool = False,
    damping: bool = True,
    timestep_s: float = 0.001,
    integrator: str = "rk4",
    torque_limits_nm: tuple[float, float] | None = None,
    name: str = "two_link_leg",
) -> mujoco.MjSpec:
    """The two-link leg as an ``MjSpec``.

    Give ``params`` (a ``TwoLinkParams``) or ``segments`` (a ``BodySegments``; the parameters are then
    ``leg_params(segments, include_foot=True)``). ``foot_body=True`` (needs ``segments``) models the foot
    as its own welded body instead of lumping it into the shank. ``damping=False`` drops the viscous
    friction. ``torque_limits_nm = (hip, knee)`` limits the motors to +-limit (None: unlimited).
    """
    if params is None and segments is None:
        raise ValueError("two_link_leg: give params (TwoLinkParams) or segments (BodySegments)")
    if foot_body and segments is None:
        raise ValueError("two_link_leg: foot_body=True needs segments (the foot's own mass and inertia)")
    if params is None:
        params = leg_params(segments, include_foot=True)
    if not isinstance(params, TwoLinkParams):
        raise ValueError(f"two_link_leg: params must be a TwoLinkParams, got {type(params).__name__}")
    params.validate("two_link_leg params")
    if not (np.isfinite(timestep_s) and 0 < float(timestep_s) <= 0.01):
        raise ValueError(f"two_link_leg: timestep_s = {timestep_s!r}, expected 0 < dt <= 0.01 s")
    if integrator not in _INTEGRATORS:
        raise ValueError(f"two_link_leg: integrator {integrator!r}, expected one of {sorted(_INTEGRATORS)}")
    if torque_limits_nm is not None:
        if len(torque_limits_nm) != 2 or not all(np.isfinite(v) and v > 0 for v in torque_limits_nm):
            raise ValueError(f"two_link_leg: torque_limits_nm = {torque_limits_nm!r}, expected (hip, knee) > 0 N*m")
    p = params.to_dict()

    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.option.timestep = float(timestep_s)
    spec.option.integrator = _INTEGRATORS[integrator]
    spec.option.gravity = [0.0, 0.0, -p["g"]]
    spec.option.enableflags |= int(mujoco.mjtEnableBit.mjENBL_ENERGY)
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    spec.compiler.inertiafromgeom = mujoco.mjtInertiaFromGeom.mjINERTIAFROMGEOM_FALSE

    world = spec.worldbody
    world.add_light(name="light", pos=[0, -1, 1.5], dir=[0, 1, -1])
    world.add_site(name="hip", pos=[0, 0, 0], size=[0.015, 0, 0])

    thigh = world.add_body(name="thigh", pos=[0, 0, 0])
    thigh.add_joint(
        name="hip", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, -1, 0], armature=0.0,
        damping=p["fv1"] if damping else 0.0, limited=mujoco.mjtLimited.mjLIMITED_FALSE,
    )
    _inertial(thigh, p["m1"], -p["c1"], p["i1"])
    thigh.add_geom(
        name="thigh", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -p["l1"]], size=[0.04, 0, 0],
        contype=0, conaffinity=0, mass=0.0, rgba=[0.8, 0.3, 0.3, 1],
    )

    shank = thigh.add_body(name="shank", pos=[0, 0, -p["l1"]])
    shank.add_joint(
        name="knee", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], armature=0.0,
        damping=p["fv2"] if damping else 0.0, limited=mujoco.mjtLimited.mjLIMITED_FALSE,
    )
    shank.add_site(name="knee", pos=[0, 0, 0], size=[0.015, 0, 0])
    shank.add_site(name="ankle", pos=[0, 0, -p["l2"]], size=[0.015, 0, 0])
    shank.add_geom(
        name="shank", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -p["l2"]], size=[0.03, 0, 0],
        contype=0, conaffinity=0, mass=0.0, rgba=[0.3, 0.3, 0.8, 1],
    )
    if foot_body:
        sh, ft = segments.shank, segments.foot
        _inertial(shank, sh.mass_kg, -sh.com_from_proximal_m, sh.inertia_kgm2)
        foot = shank.add_body(name="foot", pos=[0, 0, -float(sh.length_m)])
        _inertial(foot, ft.mass_kg, -(foot_offset_from_knee(segments) - float(sh.length_m)), ft.inertia_kgm2)
        foot.add_geom(
            name="foot", type=mujoco.mjtGeom.mjGEOM_BOX, pos=[0.3 * ft.length_m, 0, -0.5 * segments.ankle_height_m],
            size=[0.5 * ft.length_m, 0.04, 0.5 * segments.ankle_height_m], contype=0, conaffinity=0, mass=0.0,
            rgba=[0.3, 0.3, 0.3, 1],
        )
    else:
        _inertial(shank, p["m2"], -p["c2"], p["i2"])

    for i, joint in enumerate(JOINT_NAMES):
        act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.gear = [1, 0, 0, 0, 0, 0]
        if torque_limits_nm is not None:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
            act.ctrlrange = [-float(torque_limits_nm[i]), float(torque_limits_nm[i])]
        else:
            act.ctrllimited = mujoco.mjtLimited.mjLIMITED_FALSE
    world.add_camera(name="side", pos=[0, -2.0, -0.3], xyaxes=[1, 0, 0, 0, 0, 1])
    return spec


def build_model(params: TwoLinkParams | None = None, **kwargs) -> mujoco.MjModel:
    """Compile :func:`build_spec` into an ``MjModel`` (same arguments)."""
    return build_spec(params, **kwargs).compile()


def set_state(model: mujoco.MjModel, data: mujoco.MjData, q, dq=(0.0, 0.0)) -> None:
    """Set ``qpos = q``, ``qvel = dq`` (the analytic coordinates) and run forward kinematics."""
    data.qpos[:] = np.asarray(q, dtype=np.float64)
    data.qvel[:] = np.asarray(dq, dtype=np.float64)
    mujoco.mj_forward(model, data)


def full_mass_matrix(model: mujoco.MjModel, data: mujoco.MjData) -> np.ndarray:
    """Dense joint-space inertia [2, 2] from ``mj_fullM`` (after ``mj_forward``)."""
    m = np.zeros((model.nv, model.nv))
    mujoco.mj_fullM(model, data, m)
    return m


def mujoco_energy(model: mujoco.MjModel, data: mujoco.MjData) -> tuple[float, float]:
    """(kinetic, potential) energy in J as MuJoCo computes them (``mjENBL_ENERGY``, after mj_forward)."""
    mujoco.mj_energyPos(model, data)
    mujoco.mj_energyVel(model, data)
    return float(data.energy[1]), float(data.energy[0])
