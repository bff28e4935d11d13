"""The analytic two-link model: closed form vs Lagrangian autodiff, properties, the paper's Eqs. 7/9, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.dynamics import two_link as tl
from gait_mjx.envs.anthropometry import body_segments

TOL = 1e-10


@pytest.fixture()
def p():
    return tl.leg_params(body_segments(1.68, 67.5), fv1=0.4, fv2=0.3)


def _states(n=64, seed=0):
    rng = np.random.default_rng(seed)
    return rng.uniform(-np.pi, np.pi, (n, 2)), rng.normal(0, 4, (n, 2)), rng.normal(0, 30, (n, 2))


def test_float64_is_on_here():
    assert jnp.zeros(1).dtype == jnp.float64


def test_closed_form_equals_autodiff(p):
    q, dq, ddq = _states()
    ad = jax.jit(lambda pp, x, v, a: (
        tl.mass_matrix_autodiff(pp, x), tl.coriolis_matrix_autodiff(pp, x, v), tl.gravity_autodiff(pp, x),
        tl.inverse_dynamics_autodiff(pp, x, v, a),
    ))
    m_ad, c_ad, g_ad, id_ad = ad(p, q, dq, ddq)
    np.testing.assert_allclose(tl.mass_matrix(p, q), m_ad, atol=TOL)
    np.testing.assert_allclose(tl.coriolis_matrix(p, q, dq), c_ad, atol=TOL)
    np.testing.assert_allclose(tl.gravity(p, q), g_ad, atol=TOL)
    np.testing.assert_allclose(tl.inverse_dynamics(p, q, dq, ddq), id_ad, atol=1e-9)
    # the Lagrangian built from CoM kinematics equals T - U of the closed form
    np.testing.assert_allclose(tl.lagrangian(p, q, dq), tl.kinetic_energy(p, q, dq) - tl.potential_energy(p, q), atol=TOL)


def test_forward_inverts_inverse(p):
    q, dq, ddq = _states(seed=1)
    tau = tl.inverse_dynamics(p, q, dq, ddq)
    np.testing.assert_allclose(tl.forward_dynamics(p, q, dq, tau), ddq, atol=1e-9)


def test_mass_matrix_spd(p):
    q, _, _ = _states(256, seed=2)
    m = np.asarray(tl.mass_matrix(p, q))
    np.testing.assert_allclose(m, np.swapaxes(m, -1, -2), atol=0)
    assert np.linalg.eigvalsh(m).min() > 0


def test_mdot_minus_2c_is_skew(p):
    q, dq, _ = _states(seed=3)
    mdot = jax.vmap(lambda x, v: jax.jvp(lambda y: tl.mass_matrix(p, y), (x,), (v,))[1])(q, dq)
    s = np.asarray(mdot - 2 * tl.coriolis_matrix(p, q, dq))
    np.testing.assert_allclose(s, -np.swapaxes(s, -1, -2), atol=TOL)
    # hence dq^T (Mdot - 2C) dq = 0: the power identity used by the Lyapunov argument
    np.testing.assert_allclose(np.einsum("ni,nij,nj->n", dq, s, dq), 0, atol=1e-9)


def test_gravity_is_gradient_of_potential(p):
    q, _, _ = _states(seed=4)
    g = jax.vmap(jax.grad(lambda x: tl.potential_energy(p, x)))(q)
    np.testing.assert_allclose(tl.gravity(p, q), g, atol=TOL)
    # hanging straight down: no gravity torque; thigh forward 90 deg, knee straight: full lever arm
    np.testing.assert_allclose(tl.gravity(p, jnp.zeros(2)), 0, atol=TOL)
    g90 = tl.gravity(p, jnp.array([np.pi / 2, 0.0]))
    np.testing.assert_allclose(g90[0], p.g * (p.m1 * p.c1 + p.m2 * (p.l1 + p.c2)), rtol=1e-12)


def test_paper_eq7_is_midpoint_masses_without_rotational_inertia():
    """Eq. 7 equals the correct T for c = l/2 and i = 0, and misses exactly the 1/2 i w^2 terms of rods."""
    m1, m2, l1, l2 = 7.0, 3.2, 0.42, 0.41
    rods0 = tl.uniform_rod_params(m1, m2, l1, l2, with_inertia=False)
    rods = tl.uniform_rod_params(m1, m2, l1, l2, with_inertia=True)
    q, dq, _ = _states(seed=5)
    t7 = tl.paper_kinetic_energy(rods, q, dq)
    np.testing.assert_allclose(t7, tl.kinetic_energy(rods0, q, dq), atol=TOL)
    missing = 0.5 * (m1 * l1**2 / 12) * dq[:, 0] ** 2 + 0.5 * (m2 * l2**2 / 12) * (dq[:, 0] - dq[:, 1]) ** 2
    np.testing.assert_allclose(tl.kinetic_energy(rods, q, dq) - t7, missing, atol=TOL)


def test_paper_eq9_has_the_opposite_sign():
    """Eq. 9 is +height for angles from the downward vertical: U_printed = -U for c = l/2."""
    rods = tl.uniform_rod_params(7.0, 3.2, 0.42, 0.41)
    q, _, _ = _states(seed=6)
    np.testing.assert_allclose(tl.paper_potential_energy(rods, q), -tl.potential_energy(rods, q), atol=TOL)


def test_leg_params_lumps_the_foot():
    seg = body_segments(1.75, 80.0)
    p0 = tl.leg_params(seg, include_foot=False)
    p1 = tl.leg_params(seg, include_foot=True)
    assert p0.m2 == pytest.approx(seg.shank.mass_kg) and p0.c2 == pytest.approx(seg.shank.com_from_proximal_m)
    assert p1.m2 == pytest.approx(seg.shank.mass_kg + seg.foot.mass_kg)
    d = tl.foot_offset_from_knee(seg)
    # same first and second moments about the knee as the two parts
    assert p1.m2 * p1.c2 == pytest.approx(seg.shank.mass_kg * seg.shank.com_from_proximal_m + seg.foot.mass_kg * d)
    about_knee = seg.shank.inertia_kgm2 + seg.shank.mass_kg * seg.shank.com_from_proximal_m**2 + seg.foot.inertia_kgm2 + seg.foot.mass_kg * d**2
    assert p1.i2 + p1.m2 * p1.c2**2 == pytest.approx(about_knee)
    assert p1.m1 == pytest.approx(seg.thigh.mass_kg) and p1.l1 == pytest.approx(seg.thigh.length_m)


@pytest.mark.parametrize("field,value", [("m1", -1.0), ("m2", 0.0), ("l1", -0.4), ("l2", 0.0), ("i1", -0.1), ("c2", float("nan")), ("fv1", -1.0)])
def test_bad_params_refused(p, field, value):
    with pytest.raises(ValueError, match=field):
        p.replace(**{field: value})


def test_bad_shapes_refused(p):
    with pytest.raises(ValueError, match=r"q must have shape \[\.\.\., 2\]"):
        tl.mass_matrix(p, jnp.zeros(3))
    with pytest.raises(ValueError, match="dq must have shape"):
        tl.coriolis_matrix(p, jnp.zeros(2), jnp.zeros((2, 3)))
    with pytest.raises(ValueError, match="inconsistent batch shapes"):
        tl.inverse_dynamics(p, jnp.zeros((4, 2)), jnp.zeros((3, 2)), jnp.zeros(2))
    with pytest.raises(ValueError, match="tau must have shape"):
        tl.forward_dynamics(p, jnp.zeros(2), jnp.zeros(2), jnp.zeros(1))


def test_jit_vmap_and_float32(p):
    """As the env uses it: jitted, params traced (mass scales vmapped), float32 inputs."""
    q = jnp.asarray([0.3, 0.6], jnp.float32)
    p32 = p.astype(jnp.float32)
    scales = jnp.asarray([0.95, 1.0, 1.05], jnp.float32)
    g = jax.jit(jax.vmap(lambda s: tl.gravity(p32.replace_scaled(s), q)))(scales)
    assert g.dtype == jnp.float32 and g.shape == (3, 2)
    np.testing.assert_allclose(g[1], tl.gravity(p, np.asarray(q, np.float64)), rtol=1e-5)
    np.testing.assert_allclose(g[2] / g[1], 1.05, rtol=1e-5)
    batch = tl.inverse_dynamics(p, jnp.zeros((5, 3, 2)), jnp.ones((5, 3, 2)), jnp.zeros(2))
    assert batch.shape == (5, 3, 2)


def test_pytree_rebuilds_are_not_validated(p):
    """JAX rebuilds params with zeros, ints or negative cotangents: no spurious ValueError there."""
    axes = jax.tree.map(lambda _: 0, p)  # an in_axes spec
    zeros = jax.tree.map(jnp.zeros_like, p)
    assert float(zeros.m1) == 0.0 and axes.m1 == 0
    grad = jax.grad(lambda pp: tl.gravity(pp, jnp.array([1.0, 0.3]))[1])(p.astype(jnp.float64))
    assert float(grad.m2) < 0  # d G_knee / d m2 is negative here
    batched = jax.vmap(lambda pp: tl.gravity(pp, jnp.zeros(2) + 0.2), in_axes=(axes.replace(g=None),))(
        jax.tree.map(lambda x: jnp.stack([x, x]), p.replace(g=9.81)).replace(g=9.81)
    )
    assert batched.shape == (2, 2)
    with pytest.raises(ValueError, match="m1"):
        zeros.validate()
