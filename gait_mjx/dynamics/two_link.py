"""The method's two-link leg (thigh + shank, hip fixed in space): M(q) ddq + C(q, dq) dq + G(q) + Fv dq = tau.

Pure JAX, jit/vmap/grad safe, any float dtype (float32 inside MJX envs, float64 for the checks).

Coordinates (see docs/dynamics.md)
----------------------------------
``q = [q_hip, q_knee]`` (rad):

* ``q_hip``: the thigh's angle from the downward vertical, flexion (thigh swung forward) positive. With the
  trunk upright this is the anatomical hip flexion angle of ``gait_mjx.data.reference.JOINTS``.
* ``q_knee``: knee flexion, 0 straight, positive bent (the shank swings backward relative to the thigh).
  The shank's absolute angle from the downward vertical is ``phi2 = q_hip - q_knee``.

World frame: x forward, z up, hip at the origin, gravity ``-g`` along z. Torques ``tau = [tau_hip, tau_knee]``
(N*m) act in the directions of ``q``: positive hip torque flexes the hip, positive knee torque flexes the knee.

Parameters (``TwoLinkParams``): link masses ``m1, m2`` (kg), lengths ``l1, l2`` (m; only ``l1`` enters the
dynamics, ``l2`` places the ankle), CoM distances ``c1, c2`` from the proximal joint (m), inertias
``i1, i2`` about each link's CoM (kg*m^2, sagittal axis), viscous joint friction ``fv1, fv2``
(N*m*s/rad), gravity ``g`` (m/s^2).

Closed form (derived in docs/dynamics.md; with a = m1 c1^2 + i1 + m2 l1^2, b = m2 c2^2 + i2, d = m2 l1 c2):

    T = 1/2 a dq1^2 + 1/2 b (dq1 - dq2)^2 + d cos(q2) dq1 (dq1 - dq2)
    U = -g [(m1 c1 + m2 l1) cos q1 + m2 c2 cos(q1 - q2)]
    M = [[a + b + 2 d cos q2, -(b + d cos q2)], [-(b + d cos q2), b]]
    C = d sin q2 [[-dq2, dq2 - dq1], [dq1, 0]]          (Christoffel symbols: dM/dt - 2C is skew)
    G = g [(m1 c1 + m2 l1) sin q1 + m2 c2 sin(q1 - q2), -m2 c2 sin(q1 - q2)]

The same terms come from the Lagrangian ``L = T - U`` by automatic differentiation (``*_autodiff``); the
tests check that both agree and that both agree with MuJoCo.

Shapes: ``q``, ``dq``, ``ddq``, ``tau`` are ``[..., 2]`` (leading batch axes broadcast); matrices are
``[..., 2, 2]``. Parameters are scalars (or arrays broadcasting against the batch axes, e.g. for a
vmapped mass study). A wrong trailing size raises ``ValueError`` naming the argument.
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

__all__ = [
    "TwoLinkParams",
    "leg_params",
    "mass_matrix",
    "coriolis_matrix",
    "gravity",
    "friction",
    "bias",
    "inverse_dynamics",
    "forward_dynamics",
    "kinetic_energy",
    "potential_energy",
    "total_energy",
    "lagrangian",
    "mass_matrix_autodiff",
    "coriolis_matrix_autodiff",
    "gravity_autodiff",
    "inverse_dynamics_autodiff",
    "paper_kinetic_energy",
    "paper_potential_energy",
    "knee_position",
    "ankle_position",
]

_FIELDS = ("m1", "m2", "l1", "l2", "c1", "c2", "i1", "i2", "fv1", "fv2", "g")
_POSITIVE = ("m1", "m2", "l1", "l2")
_NONNEGATIVE = ("c1", "c2", "i1", "i2", "fv1", "fv2", "g")


def _concrete(x: Any) -> np.ndarray | None:
    """``x`` as a float array when it is a concrete number, None for tracers and pytree placeholders."""
    if isinstance(x, jax.core.Tracer):
        return None
    if isinstance(x, (bool, np.bool_)):
        return None
    if isinstance(x, (int, float, np.ndarray, np.generic, jax.Array)):
        try:
            return np.asarray(x, dtype=np.float64)
        except (TypeError, ValueError):
            return None
    return None


@struct.dataclass
class TwoLinkParams:
    """Inertial and friction parameters of the two-link leg (SI units; see the module docstring).

    Every field is a scalar (or an array of broadcast-compatible shape, e.g. a leading axis of mass
    scales). Built from Python/NumPy float scalars (the usual way, and what ``leg_params`` does) it is
    validated on construction: masses and lengths must be > 0, CoM distances, inertias, friction and
    gravity >= 0, all finite; a bad value raises ``ValueError`` naming the field. Fields that are JAX or
    NumPy arrays are not checked automatically, because JAX rebuilds the pytree with arbitrary leaves
    (tracers, gradients, ``zeros_like``, ``in_axes``); call ``validate()`` for those.
    """

    m1: Any  # thigh mass, kg
    m2: Any  # shank (+ foot) mass, kg
    l1: Any  # thigh length hip -> knee, m
    l2: Any  # shank length knee -> ankle, m
    c1: Any  # thigh CoM from the hip, m
    c2: Any  # shank CoM from the knee, m
    i1: Any  # thigh inertia about its CoM, kg*m^2
    i2: Any  # shank inertia about its CoM, kg*m^2
    fv1: Any = 0.0  # hip viscous friction, N*m*s/rad
    fv2: Any = 0.0  # knee viscous friction, N*m*s/rad
    g: Any = 9.81  # gravity, m/s^2

    def __post_init__(self):
        # JAX rebuilds this pytree with arbitrary leaves (tracers, cotangents, zeros_like, in_axes ints):
        # validate automatically only a construction from Python/NumPy float scalars, as users write it.
        leaves = [getattr(self, k) for k in _FIELDS]
        scalar = (int, float, np.integer, np.floating)
        if all(isinstance(v, scalar) and not isinstance(v, (bool, np.bool_)) for v in leaves) and any(
            isinstance(v, (float, np.floating)) for v in leaves
        ):
            self.validate()

    def validate(self, where: str = "TwoLinkParams") -> "TwoLinkParams":
        """Check concrete fields (no-op for traced ones); return self."""
        for name in _FIELDS:
            v = _concrete(getattr(self, name))
            if v is None:
                continue
            if not np.all(np.isfinite(v)):
                raise ValueError(f"{where}: field {name!r} must be finite, got {getattr(self, name)!r}")
            if name in _POSITIVE and not np.all(v > 0):
                unit = "kg" if name.startswith("m") else "m"
                raise ValueError(f"{where}: field {name!r} must be > 0 {unit}, got {getattr(self, name)!r}")
            if name in _NONNEGATIVE and not np.all(v >= 0):
                raise ValueError(f"{where}: field {name!r} must be >= 0, got {getattr(self, name)!r}")
        return self

    def astype(self, dtype) -> "TwoLinkParams":
        """The same parameters as JAX arrays of ``dtype``."""
        return jax.tree.map(lambda x: jnp.asarray(x, dtype), self)

    def replace_scaled(self, mass_scale) -> "TwoLinkParams":
        """Both link masses and inertias scaled by ``mass_scale`` (the +-5 % link-mass study)."""
        return self.replace(m1=self.m1 * mass_scale, m2=self.m2 * mass_scale, i1=self.i1 * mass_scale, i2=self.i2 * mass_scale)

    def to_dict(self) -> dict[str, float]:
        return {k: float(np.asarray(getattr(self, k))) for k in _FIELDS}


def leg_params(segments, include_foot: bool = True, fv1: float = 0.0, fv2: float = 0.0, g: float = 9.81) -> TwoLinkParams:
    """Two-link parameters of one leg of ``segments`` (a ``gait_mjx.envs.anthropometry.BodySegments``).

    Link 1 is the thigh. Link 2 is the shank, and with ``include_foot`` the foot is lumped into it as a
    rigid body on the shank's axis (ankle at 90 degrees): the foot's CoM is placed ``ankle_height / 2``
    below the ankle along the shank axis, i.e. ``shank.length + ankle_height / 2`` from the knee. The
    combined CoM is the mass-weighted mean; the combined inertia about it is the sum of each part's own
    inertia plus its parallel-axis term ``m d^2``. The foot's forward offset (its CoM lies ~0.3 foot
    lengths ahead of the ankle) is not represented: the two-link model has its CoM on the link axis.
    ``l2`` stays the knee-ankle length.
    """
    th, sh = segments.thigh, segments.shank
    m2, c2, i2 = float(sh.mass_kg), float(sh.com_from_proximal_m), float(sh.inertia_kgm2)
    if include_foot:
        ft = segments.foot
        mf = float(ft.mass_kg)
        df = float(sh.length_m) + 0.5 * float(segments.ankle_height_m)
        mt = m2 + mf
        ct = (m2 * c2 + mf * df) / mt
        i2 = i2 + m2 * (c2 - ct) ** 2 + float(ft.inertia_kgm2) + mf * (df - ct) ** 2
        m2, c2 = mt, ct
    return TwoLinkParams(
        m1=float(th.mass_kg), m2=m2, l1=float(th.length_m), l2=float(sh.length_m),
        c1=float(th.com_from_proximal_m), c2=c2, i1=float(th.inertia_kgm2), i2=i2,
        fv1=float(fv1), fv2=float(fv2), g=float(g),
    )


def foot_offset_from_knee(segments) -> float:
    """Distance from the knee of the lumped foot's CoM along the shank axis (m), as ``leg_params`` uses."""
    return float(segments.shank.length_m) + 0.5 * float(segments.ankle_height_m)


# ---------------------------------------------------------------------------------------------------
# shape checks


def _vec(x, name: str) -> jax.Array:
    x = jnp.asarray(x)
    if x.ndim < 1 or x.shape[-1] != 2:
        raise ValueError(f"{name} must have shape [..., 2] ([hip, knee]), got {tuple(x.shape)}")
    if not jnp.issubdtype(x.dtype, jnp.floating):
        x = x.astype(jnp.result_type(float))
    return x


def joint_vectors(**arrays) -> list[jax.Array]:
    """The named [..., 2] joint arrays as JAX arrays of one broadcastable batch shape (ValueError names them)."""
    out = [_vec(v, k) for k, v in arrays.items()]
    try:
        np.broadcast_shapes(*(a.shape for a in out))
    except ValueError:
        shapes = ", ".join(f"{k} {tuple(a.shape)}" for k, a in zip(arrays, out))
        raise ValueError(f"inconsistent batch shapes: {shapes}") from None
    return out


def _coefs(p: TwoLinkParams):
    a = p.m1 * p.c1**2 + p.i1 + p.m2 * p.l1**2
    b = p.m2 * p.c2**2 + p.i2
    d = p.m2 * p.l1 * p.c2
    return a, b, d


# ---------------------------------------------------------------------------------------------------
# closed form


def mass_matrix(p: TwoLinkParams, q) -> jax.Array:
    """M(q) [..., 2, 2] (kg*m^2), symmetric positive definite."""
    q = _vec(q, "q")
    a, b, d = _coefs(p)
    cq2 = jnp.cos(q[..., 1])
    m11 = a + b + 2.0 * d * cq2
    m12 = -(b + d * cq2)
    m22 = b + 0.0 * cq2
    return jnp.stack([jnp.stack([m11, m12], -1), jnp.stack([m12, m22], -1)], -2)


def coriolis_matrix(p: TwoLinkParams, q, dq) -> jax.Array:
    """C(q, dq) [..., 2, 2] from the Christoffel symbols of M (so dM/dt - 2C is skew-symmetric)."""
    q, dq = joint_vectors(q=q, dq=dq)
    _, _, d = _coefs(p)
    h = d * jnp.sin(q[..., 1])
    dq1, dq2 = dq[..., 0], dq[..., 1]
    c11 = -h * dq2
    c12 = h * (dq2 - dq1)
    c21 = h * dq1
    c22 = 0.0 * c21
    return jnp.stack([jnp.stack([c11, c12], -1), jnp.stack([c21, c22], -1)], -2)


def gravity(p: TwoLinkParams, q) -> jax.Array:
    """G(q) = dU/dq [..., 2] (N*m): the torque that holds the leg still at ``q``."""
    q = _vec(q, "q")
    s1 = jnp.sin(q[..., 0])
    s12 = jnp.sin(q[..., 0] - q[..., 1])
    g1 = p.g * ((p.m1 * p.c1 + p.m2 * p.l1) * s1 + p.m2 * p.c2 * s12)
    g2 = -p.g * p.m2 * p.c2 * s12
    return jnp.stack([g1, g2], -1)


def friction(p: TwoLinkParams, dq) -> jax.Array:
    """Viscous friction torque Fv dq [..., 2] (N*m) that the motors must overcome (the method's Eq. 20)."""
    dq = _vec(dq, "dq")
    return jnp.stack([p.fv1 * dq[..., 0], p.fv2 * dq[..., 1]], -1)


def bias(p: TwoLinkParams, q, dq, include_friction: bool = False) -> jax.Array:
    """C(q, dq) dq + G(q) [+ Fv dq] [..., 2] (N*m); equals MuJoCo's ``qfrc_bias`` (without friction)."""
    q, dq = joint_vectors(q=q, dq=dq)
    out = jnp.einsum("...ij,...j->...i", coriolis_matrix(p, q, dq), dq) + gravity(p, q)
    if include_friction:
        out = out + friction(p, dq)
    return out


def inverse_dynamics(p: TwoLinkParams, q, dq, ddq, include_friction: bool = True) -> jax.Array:
    """tau = M ddq + C dq + G (+ Fv dq) [..., 2] (N*m): the joint torques that produce ``ddq``."""
    q, dq, ddq = joint_vectors(q=q, dq=dq, ddq=ddq)
    return jnp.einsum("...ij,...j->...i", mass_matrix(p, q), ddq) + bias(p, q, dq, include_friction)


def forward_dynamics(p: TwoLinkParams, q, dq, tau, include_friction: bool = True) -> jax.Array:
    """ddq = M^-1 (tau - C dq - G - Fv dq) [..., 2] (rad/s^2), by the closed-form 2x2 inverse."""
    q, dq, tau = joint_vectors(q=q, dq=dq, tau=tau)
    m = mass_matrix(p, q)
    rhs = tau - bias(p, q, dq, include_friction)
    det = m[..., 0, 0] * m[..., 1, 1] - m[..., 0, 1] * m[..., 1, 0]
    a0 = (m[..., 1, 1] * rhs[..., 0] - m[..., 0, 1] * rhs[..., 1]) / det
    a1 = (-m[..., 1, 0] * rhs[..., 0] + m[..., 0, 0] * rhs[..., 1]) / det
    return jnp.stack([a0, a1], -1)


def kinetic_energy(p: TwoLinkParams, q, dq) -> jax.Array:
    """T = 1/2 dq^T M(q) dq [...] (J), translational and rotational energy of both links."""
    q, dq = joint_vectors(q=q, dq=dq)
    return 0.5 * jnp.einsum("...i,...ij,...j->...", dq, mass_matrix(p, q), dq)


def potential_energy(p: TwoLinkParams, q) -> jax.Array:
    """U(q) [...] (J), zero with both link CoMs at the hip's height (so U < 0 hanging down)."""
    q = _vec(q, "q")
    return -p.g * ((p.m1 * p.c1 + p.m2 * p.l1) * jnp.cos(q[..., 0]) + p.m2 * p.c2 * jnp.cos(q[..., 0] - q[..., 1]))


def total_energy(p: TwoLinkParams, q, dq) -> jax.Array:
    """T + U [...] (J)."""
    return kinetic_energy(p, q, dq) + potential_energy(p, q)


def knee_position(p: TwoLinkParams, q) -> jax.Array:
    """Knee (x forward, z up) relative to the hip [..., 2] (m)."""
    q = _vec(q, "q")
    return p.l1 * jnp.stack([jnp.sin(q[..., 0]), -jnp.cos(q[..., 0])], -1)


def ankle_position(p: TwoLinkParams, q) -> jax.Array:
    """Ankle (x forward, z up) relative to the hip [..., 2] (m)."""
    q = _vec(q, "q")
    phi2 = q[..., 0] - q[..., 1]
    return knee_position(p, q) + p.l2 * jnp.stack([jnp.sin(phi2), -jnp.cos(phi2)], -1)


# ---------------------------------------------------------------------------------------------------
# from the Lagrangian, by automatic differentiation (independent of the closed form above)


def _kinetic_from_kinematics(p: TwoLinkParams, q, dq):
    """T of one state [2], [2] written from the link CoM velocities and angular rates (no M)."""
    w1, w2 = dq[0], dq[0] - dq[1]

    def com_positions(qq):
        a1, a2 = qq[0], qq[0] - qq[1]
        x1 = p.c1 * jnp.stack([jnp.sin(a1), -jnp.cos(a1)])
        x2 = p.l1 * jnp.stack([jnp.sin(a1), -jnp.cos(a1)]) + p.c2 * jnp.stack([jnp.sin(a2), -jnp.cos(a2)])
        return x1, x2

    # CoM velocities as Jacobian-vector products of the CoM positions
    _, (v1, v2) = jax.jvp(com_positions, (q,), (dq,))
    return 0.5 * p.m1 * v1 @ v1 + 0.5 * p.i1 * w1**2 + 0.5 * p.m2 * v2 @ v2 + 0.5 * p.i2 * w2**2


def _potential_from_kinematics(p: TwoLinkParams, q):
    a1, a2 = q[0], q[0] - q[1]
    z1 = -p.c1 * jnp.cos(a1)
    z2 = -p.l1 * jnp.cos(a1) - p.c2 * jnp.cos(a2)
    return p.g * (p.m1 * z1 + p.m2 * z2)


def lagrangian(p: TwoLinkParams, q, dq) -> jax.Array:
    """L = T - U [...] (J), built from the link kinematics (the autodiff path's starting point)."""
    q, dq = joint_vectors(q=q, dq=dq)
    f = jnp.vectorize(lambda a, b: _kinetic_from_kinematics(p, a, b) - _potential_from_kinematics(p, a), signature="(n),(n)->()")
    return f(q, dq)


def _lag1(p, q, dq):
    return _kinetic_from_kinematics(p, q, dq) - _potential_from_kinematics(p, q)


def _m_ad(p, q):
    # M = d^2 L / d dq^2 (L is quadratic in dq; the Hessian is independent of dq)
    return jax.hessian(lambda v: _lag1(p, q, v))(jnp.zeros_like(q))


def _g_ad(p, q):
    # G = -dL/dq at dq = 0 = dU/dq
    return -jax.grad(lambda x: _lag1(p, x, jnp.zeros_like(q)))(q)


def _c_ad(p, q, dq):
    # Christoffel form: C_ij = sum_k 1/2 (dM_ij/dq_k + dM_ik/dq_j - dM_jk/dq_i) dq_k
    dm = jax.jacfwd(lambda x: _m_ad(p, x))(q)  # [i, j, k] = dM_ij / dq_k
    gamma = 0.5 * (dm + jnp.transpose(dm, (0, 2, 1)) - jnp.transpose(dm, (2, 0, 1)))
    return jnp.einsum("ijk,k->ij", gamma, dq)


def _id_ad(p, q, dq, ddq):
    # Euler-Lagrange: tau = d/dt dL/ddq - dL/dq = (d2L/ddq2) ddq + (d2L/ddq dq) dq - dL/dq
    dl_ddq = lambda x, v: jax.grad(_lag1, argnums=2)(p, x, v)
    m = jax.jacfwd(dl_ddq, argnums=1)(q, dq)
    mixed = jax.jacfwd(dl_ddq, argnums=0)(q, dq)
    dl_dq = jax.grad(_lag1, argnums=1)(p, q, dq)
    return m @ ddq + mixed @ dq - dl_dq


def mass_matrix_autodiff(p: TwoLinkParams, q) -> jax.Array:
    """M(q) as the Hessian of L in dq (jax.hessian), [..., 2, 2]."""
    q = _vec(q, "q")
    return jnp.vectorize(lambda x: _m_ad(p, x), signature="(n)->(n,n)")(q)


def gravity_autodiff(p: TwoLinkParams, q) -> jax.Array:
    """G(q) = -dL/dq at dq = 0, [..., 2]."""
    q = _vec(q, "q")
    return jnp.vectorize(lambda x: _g_ad(p, x), signature="(n)->(n)")(q)


def coriolis_matrix_autodiff(p: TwoLinkParams, q, dq) -> jax.Array:
    """C(q, dq) from the Christoffel symbols of the autodiff M (jax.jacfwd), [..., 2, 2]."""
    q, dq = joint_vectors(q=q, dq=dq)
    return jnp.vectorize(lambda x, v: _c_ad(p, x, v), signature="(n),(n)->(n,n)")(q, dq)


def inverse_dynamics_autodiff(p: TwoLinkParams, q, dq, ddq, include_friction: bool = True) -> jax.Array:
    """tau = d/dt dL/d(dq) - dL/dq (+ Fv dq), evaluated by differentiating L directly, [..., 2]."""
    q, dq, ddq = joint_vectors(q=q, dq=dq, ddq=ddq)
    tau = jnp.vectorize(lambda x, v, a: _id_ad(p, x, v, a), signature="(n),(n),(n)->(n)")(q, dq, ddq)
    if include_friction:
        tau = tau + friction(p, dq)
    return tau


# ---------------------------------------------------------------------------------------------------
# the method's printed equations (for the comparison in docs/dynamics.md and the tests)


def paper_kinetic_energy(p: TwoLinkParams, q, dq) -> jax.Array:
    """The method's Eq. 7 as printed (uses only m1, m2, l1, l2; no rotational inertia)."""
    q, dq = joint_vectors(q=q, dq=dq)
    dq1, dq2 = dq[..., 0], dq[..., 1]
    return (
        0.5 * p.m2 * (p.l1 * dq1) ** 2
        + 0.5 * p.m2 * p.l1 * p.l2 * dq1 * (dq1 - dq2) * jnp.cos(q[..., 1])
        + 0.125 * p.m1 * (p.l1 * dq1) ** 2
        + 0.125 * p.m2 * (p.l2 * (dq1 - dq2)) ** 2
    )


def paper_potential_energy(p: TwoLinkParams, q) -> jax.Array:
    """The method's Eq. 9 as printed: + signs, i.e. heights measured as +cos of angles from the vertical."""
    q = _vec(q, "q")
    return (
        p.m2 * p.g * p.l1 * jnp.cos(q[..., 0])
        + 0.5 * p.m1 * p.g * p.l1 * jnp.cos(q[..., 0])
        + 0.5 * p.m2 * p.g * p.l2 * jnp.cos(q[..., 0] - q[..., 1])
    )


def uniform_rod_params(m1: float, m2: float, l1: float, l2: float, g: float = 9.81, with_inertia: bool = True) -> TwoLinkParams:
    """Uniform rods (CoM at mid-length, i = m l^2 / 12, or 0 without inertia): the method's implicit model."""
    k = 1.0 / 12.0 if with_inertia else 0.0
    return TwoLinkParams(m1=m1, m2=m2, l1=l1, l2=l2, c1=0.5 * l1, c2=0.5 * l2, i1=k * m1 * l1**2, i2=k * m2 * l2**2, g=g)

