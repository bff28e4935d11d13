"""The subject-scaled planar walker, built in code with ``mujoco.MjSpec``.

One model per subject (and link-mass scale): segment lengths, masses, centres of mass and inertias come
from :func:`gait_mjx.envs.anthropometry.body_segments` (Winter 2009, Table 4.1 / Fig. 4.1).

Topology (all joints rotate about the world y axis; x forward, z up)::

    world
     +- pelvis  (root: slide ``root_x``, slide ``root_z``, hinge ``root_pitch``)  = HAT (head-arms-trunk)
         +- thigh_r (hinge ``hip_r``)  +- shank_r (hinge ``knee_r``)  +- foot_r (hinge ``ankle_r``)
         +- thigh_l (hinge ``hip_l``)  +- shank_l (hinge ``knee_l``)  +- foot_l (hinge ``ankle_l``)

* The pelvis body's origin is the hip joint centre; ``root_z`` is the absolute hip height (m), ``root_x``
  the forward position (m), ``root_pitch`` the trunk pitch (rad, forward lean positive).
* Signs follow the team's angle conventions (flexion positive): hip and ankle axes are ``-y``
  (hip flexion swings the thigh forward, dorsiflexion lifts the toes), knee and trunk-pitch axes ``+y``
  (knee flexion swings the shank backward, positive pitch leans the trunk forward).
* ``qpos = [root_x, root_z, root_pitch, hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l]``; so the team's
  ``JOINTS`` order (hip_r, knee_r, ankle_r, hip_l, knee_l, ankle_l, trunk) is ``qpos[[3..8, 2]]``.
* Contacts: only four spheres (heel and toe of each foot) collide, and only with the floor plane
  (sphere-plane: one contact each, the cheapest MJX collision). Every other geom is visual
  (contype = conaffinity = 0). Falls of other bodies are detected from site heights, not contacts.
* Actuators: ``motor`` on hip_r, knee_r, hip_l, knee_l (gear 1, ctrl = torque in N*m, ctrlrange =
  +-torque limit); with ``ankle_driven`` also ankle_r, ankle_l. Ankles are passive spring-dampers by
  default (stiffness/damping about the neutral angle 0), with joint limits.
* Inertia is explicit per body (Winter's mass, CoM, radius of gyration); the planar joints use only
  the sagittal (y) moment, the other two diagonal entries are set equal to it (they never act).
* Sites: ``hip`` (pelvis origin), ``head`` (top of HAT), ``knee_r/l``, ``ankle_r/l``, ``heel_r/l``,
  ``toe_r/l`` (sphere centres).

Torque limits: the method's robot stayed within hip 0..50 N*m and knee -10..60 N*m. Our default limit is a
symmetric +-80 N*m on hip and knee, which admits both ranges with margin (the PD must be able to brake as
well as drive; the limits are configurable per joint).
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import mujoco
import numpy as np

from gait_mjx.config import NON_NEGATIVE, POSITIVE, check_numbers
from gait_mjx.data.reference import JOINTS
from gait_mjx.envs.anthropometry import BodySegments, Segment

ACTUATED = ("hip_r", "knee_r", "hip_l", "knee_l")
ACTUATED_WITH_ANKLES = ACTUATED + ("ankle_r", "ankle_l")
SITES = ("hip", "head", "knee_r", "knee_l", "ankle_r", "ankle_l", "heel_r", "heel_l", "toe_r", "toe_l")
TRACKED = ("hip_r", "knee_r", "hip_l", "knee_l")  # the joints whose tracking the reward and the metrics score
CONTACT_SITES = ("heel_r", "toe_r", "heel_l", "toe_l")  # sphere centres
NONFOOT_SITES = ("knee_r", "knee_l", "head")  # a fall: one of these at the ground


class WalkerModelError(ValueError):
    """A walker model option that cannot be built (names the option and the expected range)."""


@dataclasses.dataclass(frozen=True)
class WalkerModelConfig:
    """Options of the walker model (units in names)."""

    ankle_driven: bool = False
    ankle_stiffness_nm_per_rad_per_kg: float = 3.0  # passive ankle spring, scaled by body mass
    ankle_damping_nms_per_rad_per_kg: float = 0.05
    ankle_range_rad: tuple[float, float] = (-0.5, 0.5)
    hip_range_rad: tuple[float, float] = (-0.8, 1.8)
    knee_range_rad: tuple[float, float] = (-0.05, 2.3)
    joint_armature_kgm2: float = 0.01  # reflected motor inertia; also steadies the integrator
    joint_damping_nms_per_rad: float = 0.5  # hip/knee viscous friction (the method's Fv)
    contact_radius_m: float = 0.02  # heel/toe spheres
    friction: float = 1.0
    # heel/toe contact time constant (MuJoCo solref[0]); 0.02 s is MuJoCo's default. Stiffer (e.g. 0.005 s,
    # >= 2 physics steps) sinks less at heel strike (measured: ~2-4 cm at 0.02 s), see docs/envs.md.
    contact_timeconst_s: float = 0.02
    leg_offset_y_m: float = 0.09  # lateral offset of the legs (visual only: the model is planar)

    RANGES = {"ankle_stiffness_nm_per_rad_per_kg": NON_NEGATIVE, "ankle_damping_nms_per_rad_per_kg": NON_NEGATIVE,
              "joint_armature_kgm2": NON_NEGATIVE, "joint_damping_nms_per_rad": NON_NEGATIVE, "friction": POSITIVE}

    def validate(self) -> None:
        check_numbers(self, "env.model", self.RANGES, WalkerModelError)
        if not (0.001 <= self.contact_timeconst_s <= 0.1):
            raise WalkerModelError(f"walker model: contact_timeconst_s = {self.contact_timeconst_s!r}, expected 0.001..0.1 s")
        if not (0.001 <= self.contact_radius_m <= 0.1):
            raise WalkerModelError(f"walker model: contact_radius_m = {self.contact_radius_m!r}, expected 0.001..0.1 m")
        for name in ("ankle_range_rad", "hip_range_rad", "knee_range_rad"):
            lo, hi = getattr(self, name)
            if not lo < hi:
                raise WalkerModelError(f"walker model: {name} = {(lo, hi)!r} must have lo < hi")


@dataclasses.dataclass(frozen=True)
class SimOptions:
    """Physics options written into the model (see experiments/solver_choice.py for the measurement).

    ``control_dt_s`` (the env's control period) must be a whole multiple of ``timestep_s``.
    """

    timestep_s: float = 0.002
    control_dt_s: float = 0.01
    solver: str = "newton"  # newton | cg
    iterations: int = 2
    ls_iterations: int = 4
    integrator: str = "euler"  # euler | implicitfast | rk4

    RANGES = {"timestep_s": POSITIVE, "control_dt_s": POSITIVE}

    @property
    def substeps(self) -> int:
        return int(round(self.control_dt_s / self.timestep_s))

    def validate(self) -> None:
        check_numbers(self, "env.sim", self.RANGES, WalkerModelError)
        if not (1e-4 <= self.timestep_s <= 0.02):
            raise WalkerModelError(f"sim: timestep_s = {self.timestep_s!r}, expected 0.0001..0.02 s")
        n = self.control_dt_s / self.timestep_s
        if self.control_dt_s <= 0 or abs(n - round(n)) > 1e-6 or round(n) < 1:
            raise WalkerModelError(
                f"sim: control_dt_s = {self.control_dt_s!r} is not a whole multiple of timestep_s = {self.timestep_s!r}"
            )
        if self.solver not in ("newton", "cg"):
            raise WalkerModelError(f"sim: solver = {self.solver!r}, expected 'newton' or 'cg'")
        if self.integrator not in ("euler", "implicitfast", "rk4"):
            raise WalkerModelError(f"sim: integrator = {self.integrator!r}, expected euler, implicitfast or rk4")
        if self.iterations < 1 or self.ls_iterations < 1:
            raise WalkerModelError(f"sim: iterations = {self.iterations}, ls_iterations = {self.ls_iterations}; both must be >= 1")


def _inertial(body, seg_mass: float, com: Sequence[float], inertia: float) -> None:
    body.explicitinertial = True
    body.mass = float(seg_mass)
    body.ipos = [float(c) for c in com]
    body.inertia = [float(inertia)] * 3


def _segment_scaled(seg: Segment, scale: float) -> Segment:
    return dataclasses.replace(seg, mass_kg=seg.mass_kg * scale, inertia_kgm2=seg.inertia_kgm2 * scale)


def build_spec(
    segments: BodySegments,
    config: WalkerModelConfig = WalkerModelConfig(),
    sim: SimOptions = SimOptions(),
    mass_scale: float = 1.0,
    name: str = "walker",
    torque_limits_nm: tuple[float, float, float] = (80.0, 80.0, 60.0),
) -> mujoco.MjSpec:
    """The walker of one subject as an ``MjSpec``.

    ``mass_scale`` multiplies every link's mass and inertia (the +-5 % link-mass study);
    ``torque_limits_nm`` = (hip, knee, ankle) actuator limits (ankle used only when driven).
    """
    config.validate()
    sim.validate()
    for jname, v in zip(("hip", "knee", "ankle"), torque_limits_nm):
        if not (np.isfinite(float(v)) and float(v) > 0):
            raise WalkerModelError(f"walker model: {jname} torque limit = {v!r} N*m; torque limits must be > 0")
    if not (0.5 <= float(mass_scale) <= 1.5):
        raise WalkerModelError(f"walker model: mass_scale = {mass_scale!r}, expected 0.5..1.5")
    hat = _segment_scaled(segments.hat, mass_scale)
    thigh = _segment_scaled(segments.thigh, mass_scale)
    shank = _segment_scaled(segments.shank, mass_scale)
    foot = _segment_scaled(segments.foot, mass_scale)
    r = float(config.contact_radius_m)
    ah = float(segments.ankle_height_m)

    spec = mujoco.MjSpec()
    spec.modelname = name
    spec.compiler.degree = False  # joint ranges in rad
    opt = spec.option
    opt.timestep = float(sim.timestep_s)
    opt.iterations = int(sim.iterations)
    opt.ls_iterations = int(sim.ls_iterations)
    opt.solver = {"newton": mujoco.mjtSolver.mjSOL_NEWTON, "cg": mujoco.mjtSolver.mjSOL_CG}[sim.solver]
    opt.integrator = {
        "euler": mujoco.mjtIntegrator.mjINT_EULER,
        "implicitfast": mujoco.mjtIntegrator.mjINT_IMPLICITFAST,
        "rk4": mujoco.mjtIntegrator.mjINT_RK4,
    }[sim.integrator]
    opt.gravity = [0.0, 0.0, -9.81]
    opt.cone = mujoco.mjtCone.mjCONE_PYRAMIDAL
    # Contact geoms only: disable nothing else; planar model needs no 3D friction (condim 3 is enough).

    world = spec.worldbody
    world.add_geom(
        name="floor", type=mujoco.mjtGeom.mjGEOM_PLANE, size=[0, 0, 0.05], contype=1, conaffinity=0,
        friction=[config.friction, 0.005, 0.0001], rgba=[0.8, 0.8, 0.8, 1],
    )
    world.add_light(name="light", pos=[0, 0, 3], dir=[0, 0, -1])

    leg_length = segments.leg_length_m
    pelvis = world.add_body(name="pelvis", pos=[0, 0, leg_length])
    pelvis.add_joint(name="root_x", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[1, 0, 0], armature=0.0)
    pelvis.add_joint(name="root_z", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=[0, 0, 1], ref=leg_length)
    pelvis.add_joint(name="root_pitch", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0])
    _inertial(pelvis, hat.mass_kg, [0, 0, hat.com_from_proximal_m], hat.inertia_kgm2)
    hat_r = 0.12 * segments.height_m / 1.7
    pelvis.add_geom(
        name="hat", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0.05, 0, 0, hat.length_m],
        size=[hat_r, 0, 0], contype=0, conaffinity=0, rgba=[0.3, 0.5, 0.8, 1],
    )
    head_r = 0.065 * segments.height_m / 1.7
    pelvis.add_geom(
        name="head", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=[0, 0, hat.length_m + head_r * 1.3],
        size=[head_r, 0, 0], contype=0, conaffinity=0, rgba=[0.9, 0.75, 0.6, 1],
    )
    pelvis.add_site(name="hip", pos=[0, 0, 0], size=[0.01, 0, 0])
    pelvis.add_site(name="head", pos=[0, 0, hat.length_m + head_r * 2.3], size=[0.01, 0, 0])

    k_ankle = config.ankle_stiffness_nm_per_rad_per_kg * segments.mass_kg
    d_ankle = config.ankle_damping_nms_per_rad_per_kg * segments.mass_kg
    for side, y, rgba in (("r", -config.leg_offset_y_m, [0.8, 0.3, 0.3, 1]), ("l", config.leg_offset_y_m, [0.3, 0.7, 0.3, 1])):
        th = pelvis.add_body(name=f"thigh_{side}", pos=[0, y, 0])
        th.add_joint(
            name=f"hip_{side}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, -1, 0], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            range=list(config.hip_range_rad), armature=config.joint_armature_kgm2, damping=config.joint_damping_nms_per_rad,
        )
        _inertial(th, thigh.mass_kg, [0, 0, -thigh.com_from_proximal_m], thigh.inertia_kgm2)
        th.add_geom(
            name=f"thigh_{side}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -thigh.length_m],
            size=[0.06 * segments.height_m / 1.7, 0, 0], contype=0, conaffinity=0, rgba=rgba,
        )
        sh = th.add_body(name=f"shank_{side}", pos=[0, 0, -thigh.length_m])
        sh.add_joint(
            name=f"knee_{side}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, 1, 0], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            range=list(config.knee_range_rad), armature=config.joint_armature_kgm2, damping=config.joint_damping_nms_per_rad,
        )
        _inertial(sh, shank.mass_kg, [0, 0, -shank.com_from_proximal_m], shank.inertia_kgm2)
        sh.add_geom(
            name=f"shank_{side}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -shank.length_m],
            size=[0.045 * segments.height_m / 1.7, 0, 0], contype=0, conaffinity=0, rgba=rgba,
        )
        sh.add_site(name=f"knee_{side}", pos=[0, 0, 0], size=[0.01, 0, 0])
        ft = sh.add_body(name=f"foot_{side}", pos=[0, 0, -shank.length_m])
        ft.add_joint(
            name=f"ankle_{side}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=[0, -1, 0], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
            range=list(config.ankle_range_rad), armature=config.joint_armature_kgm2 * 0.2,
            stiffness=0.0 if config.ankle_driven else k_ankle, springref=0.0,
            damping=config.joint_damping_nms_per_rad if config.ankle_driven else d_ankle,
        )
        heel_x, toe_x = -segments.heel_back_m + r, segments.toe_front_m - r
        _inertial(ft, foot.mass_kg, [0.5 * (heel_x + toe_x), 0, -0.5 * ah], foot.inertia_kgm2)
        ft.add_geom(
            name=f"sole_{side}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[heel_x, 0, -ah + r, toe_x, 0, -ah + r],
            size=[r, 0, 0], contype=0, conaffinity=0, rgba=rgba,
        )
        for part, x in (("heel", heel_x), ("toe", toe_x)):
            ft.add_geom(
                name=f"{part}_{side}", type=mujoco.mjtGeom.mjGEOM_SPHERE, pos=[x, 0, -ah + r], size=[r, 0, 0],
                contype=0, conaffinity=1, condim=3, friction=[config.friction, 0.005, 0.0001], rgba=[0.2, 0.2, 0.2, 1],
                solref=[config.contact_timeconst_s, 1.0],
            )
            ft.add_site(name=f"{part}_{side}", pos=[x, 0, -ah + r], size=[0.005, 0, 0])
        ft.add_site(name=f"ankle_{side}", pos=[0, 0, 0], size=[0.01, 0, 0])

    limits = dict(zip(("hip", "knee", "ankle"), torque_limits_nm))
    for joint in ACTUATED_WITH_ANKLES if config.ankle_driven else ACTUATED:
        lim = float(limits[joint.split("_")[0]])
        act = spec.add_actuator(name=joint, target=joint, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        act.set_to_motor()
        act.gear = [1, 0, 0, 0, 0, 0]
        act.ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
        act.ctrlrange = [-lim, lim]
    world.add_camera(name="side", pos=[0, -3.5, 0.9], xyaxes=[1, 0, 0, 0, 0, 1], mode=mujoco.mjtCamLight.mjCAMLIGHT_TRACKCOM)
    return spec


def build_model(
    segments: BodySegments,
    config: WalkerModelConfig = WalkerModelConfig(),
    sim: SimOptions = SimOptions(),
    mass_scale: float = 1.0,
    name: str = "walker",
    torque_limits_nm: tuple[float, float, float] = (80.0, 80.0, 60.0),
) -> mujoco.MjModel:
    """Compile :func:`build_spec` into an ``MjModel``."""
    return build_spec(segments, config, sim, mass_scale, name, torque_limits_nm).compile()


def actuated_names(config: WalkerModelConfig) -> tuple[str, ...]:
    return ACTUATED_WITH_ANKLES if config.ankle_driven else ACTUATED


def qpos_index(model: mujoco.MjModel, joint: str) -> int:
    return int(model.jnt_qposadr[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_JOINT, joint)])


def site_ids(model: mujoco.MjModel) -> dict[str, int]:
    return {s: int(mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, s)) for s in SITES}


def _index(values) -> np.ndarray:
    a = np.array([int(v) for v in values])
    a.setflags(write=False)
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class WalkerLayout:
    """Where things are in every walker model (the same for all subjects and mass scales), from names.

    Index arrays are read-only NumPy int arrays (they index MJX and MuJoCo C arrays alike). Every joint of
    the walker has one degree of freedom, so a joint's qpos index is also its qvel index.
    """

    actuated: tuple[str, ...]  # actuator order (hip_r, knee_r, hip_l, knee_l[, ankle_r, ankle_l])
    act_qpos: np.ndarray  # [n_act] qpos (= qvel) index of each actuated joint
    act_joint: np.ndarray  # [n_act] joint id
    act_body: np.ndarray  # [n_act] body id of the joint's (distal) body
    act_ref: np.ndarray  # [n_act] index in the reference's JOINTS order
    tracked_qpos: np.ndarray  # [4] qpos index of TRACKED
    tracked_ref: np.ndarray  # [4] their JOINTS index
    ankle_qpos: np.ndarray  # [2] qpos index of ankle_r, ankle_l
    joints_qpos: np.ndarray  # [7] qpos index of each JOINTS entry (hip_r .. ankle_l, trunk = root_pitch)
    contact_sites: np.ndarray  # [4] site ids of CONTACT_SITES
    ankle_sites: np.ndarray  # [2] site ids of ankle_r, ankle_l
    nonfoot_sites: np.ndarray  # [3] site ids of NONFOOT_SITES
    hip_site: int
    pelvis_body: int


def walker_layout(model: mujoco.MjModel, actuated: Sequence[str] = ACTUATED) -> WalkerLayout:
    """The :class:`WalkerLayout` of a walker ``model`` (one built by :func:`build_model`)."""
    obj = mujoco.mjtObj
    jid = lambda n: int(mujoco.mj_name2id(model, obj.mjOBJ_JOINT, n))  # noqa: E731
    sid = lambda n: int(mujoco.mj_name2id(model, obj.mjOBJ_SITE, n))  # noqa: E731
    if not np.array_equal(model.jnt_qposadr, model.jnt_dofadr):
        raise WalkerModelError("walker layout: a joint with more than one degree of freedom (qpos and qvel indices differ)")
    qpos = lambda n: int(model.jnt_qposadr[jid(n)])  # noqa: E731
    joint_names = tuple("root_pitch" if j == "trunk" else j for j in JOINTS)
    return WalkerLayout(
        actuated=tuple(actuated),
        act_qpos=_index(qpos(j) for j in actuated),
        act_joint=_index(jid(j) for j in actuated),
        act_body=_index(model.jnt_bodyid[jid(j)] for j in actuated),
        act_ref=_index(JOINTS.index(j) for j in actuated),
        tracked_qpos=_index(qpos(j) for j in TRACKED),
        tracked_ref=_index(JOINTS.index(j) for j in TRACKED),
        ankle_qpos=_index(qpos(j) for j in ("ankle_r", "ankle_l")),
        joints_qpos=_index(qpos(j) for j in joint_names),
        contact_sites=_index(sid(n) for n in CONTACT_SITES),
        ankle_sites=_index(sid(n) for n in ("ankle_r", "ankle_l")),
        nonfoot_sites=_index(sid(n) for n in NONFOOT_SITES),
        hip_site=sid("hip"),
        pelvis_body=int(mujoco.mj_name2id(model, obj.mjOBJ_BODY, "pelvis")),
    )
