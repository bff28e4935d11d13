"""The PD stability analysis in numbers: V non-increasing along MuJoCo regulation, Eq. 23 not, bounded tracking."""

import numpy as np
import pytest

from gait_mjx.dynamics import stability as st
from gait_mjx.dynamics import two_link as tl
from gait_mjx.envs.anthropometry import body_segments
from gait_mjx.envs.synthetic import synthetic_reference

KP, KD = (300.0, 200.0), (20.0, 10.0)
# V is sampled after every RK4 step of 0.5 ms with the torque held over the step: the largest step-to-step
# increase allowed is round-off (measured: none, every step decreases V by >= 1e-13 J or is at round-off).
V_INCREASE_TOL = 1e-9


@pytest.fixture(scope="module")
def p():
    return tl.leg_params(body_segments(1.68, 67.5), fv1=0.5, fv2=0.5)


@pytest.mark.parametrize("q0,dq0", [((0.8, 1.2), (0.0, 0.0)), ((-0.6, 0.1), (2.0, -3.0)), ((1.5, 0.0), (-4.0, 5.0))])
def test_lyapunov_non_increasing_along_regulation(p, q0, dq0):
    r = st.simulate_regulation(p, q0, (0.2, 0.3), KP, KD, dq0=dq0, t_end=1.5)
    v = r["V"]
    assert st.max_increase(v) <= V_INCREASE_TOL * max(1.0, v[0])
    assert v[-1] < 1e-3 * v[0]  # and it goes to zero: the leg settles at q_d
    np.testing.assert_allclose(r["q"][-1], (0.2, 0.3), atol=1e-2)
    # its rate is the theory's -dq^T (Kd + Fv) dq (finite differences of the sampled V)
    dv = np.diff(v) / np.diff(r["t"])
    mid = 0.5 * (r["dVdt_theory"][1:] + r["dVdt_theory"][:-1])
    assert np.max(np.abs(dv - mid)) < 2e-2 * np.max(np.abs(mid))


def test_paper_eq23_is_not_a_lyapunov_function(p):
    """From rest away from q_d, Eq. 23's V starts at 0 and then grows: it cannot certify stability."""
    r = st.simulate_regulation(p, (0.8, 1.2), (0.2, 0.3), KP, KD, t_end=0.5)
    assert r["V_paper"][0] == pytest.approx(0.0)
    assert r["V_paper"].max() > 10.0
    assert st.max_increase(r["V"]) <= 0  # while the corrected V decreases on the same trajectory


def test_plain_pd_energy_non_increasing_and_offset(p):
    """Without gravity compensation W = T + U + 1/2 e'Kp e decreases and the leg stops at Kp e* = G(q*)."""
    r = st.simulate_regulation(p, (0.8, 1.2), (0.2, 0.3), KP, KD, t_end=3.0, gravity_compensation=False)
    assert st.max_increase(r["W"]) <= V_INCREASE_TOL * abs(r["W"][0])
    q_star = r["q"][-1]
    np.testing.assert_allclose(np.asarray(KP) * ((0.2, 0.3) - q_star), tl.gravity(p, q_star), rtol=1e-3)
    assert np.abs((0.2, 0.3) - q_star).max() > 1e-3  # a real steady-state offset


def test_tracking_synthetic_gait_bounded(p):
    ref = st.leg_reference(synthetic_reference(height_m=1.68, mass_kg=67.5))
    res = {}
    for mode in st.MODES:
        sim = st.simulate_tracking(p, ref, KP, KD, mode=mode, cycles=4, dt=0.002)
        n = int(round(ref.stride_time_s / 0.002))
        e = np.abs(sim["e"])
        # bounded and periodic: the last stride's error is no larger than the second's
        assert e[-n:].max() <= e[n : 2 * n].max() * 1.01 + 1e-6, mode
        res[mode] = st.tracking_summary(sim, ref.stride_time_s)
    assert max(res["pd"]["max_abs_error_rad"]) < 0.5 and max(res["pd_g"]["max_abs_error_rad"]) < 0.5
    # the full inverse-dynamics feedforward leaves only integration/hold error
    assert max(res["pd_id"]["max_abs_error_rad"]) < 0.01
    assert max(res["pd_id"]["rmse_rad"]) < 0.1 * min(res["pd"]["rmse_rad"])


def test_leg_reference_maps_hip_and_knee():
    s = synthetic_reference()
    ref = st.leg_reference(s, "r")
    np.testing.assert_allclose(ref.coeffs, s.joint_coeffs[[0, 1]])
    q, dq, ddq = ref.at_phase(np.array([0.0, 0.25]))
    assert q.shape == dq.shape == ddq.shape == (2, 2)
    np.testing.assert_allclose(q[0, 0], 0.35, atol=0.01)  # synthetic hip 0.35 cos(2 pi p)
    with pytest.raises(ValueError, match="side"):
        st.leg_reference(s, "x")


def test_reference_inverse_dynamics_terms_add_up(p):
    ref = st.leg_reference(synthetic_reference())
    idyn = st.reference_inverse_dynamics(p, ref, n=51)
    total = idyn["inertial"] + idyn["coriolis"] + idyn["gravity"] + idyn["friction"]
    np.testing.assert_allclose(idyn["tau"], total, atol=1e-9)
    rows = st.torque_table(idyn)
    assert [r["joint"] for r in rows] == ["hip", "knee"]
    for j, r in enumerate(rows):
        assert r["min_nm"] == pytest.approx(idyn["tau"][:, j].min()) and r["max_nm"] == pytest.approx(idyn["tau"][:, j].max())
        assert 0.0 <= r["share_of_cycle_in_method_range"] <= 1.0


def test_bad_gains_refused(p):
    with pytest.raises(ValueError, match="gains"):
        st.simulate_regulation(p, (0, 0), (0.1, 0.1), (300.0,), KD)
    with pytest.raises(ValueError, match="kp > 0"):
        st.simulate_regulation(p, (0, 0), (0.1, 0.1), (0.0, 10.0), KD)
    with pytest.raises(ValueError, match="mode"):
        st.simulate_tracking(p, st.leg_reference(synthetic_reference()), KP, KD, mode="lqr")


def test_mass_error_degrades_feedforward_but_stays_small(p):
    """Plant masses +5 %, controller nominal: the inverse-dynamics feedforward no longer cancels exactly."""
    ref = st.leg_reference(synthetic_reference(height_m=1.68, mass_kg=67.5))
    exact = st.simulate_tracking(p, ref, KP, KD, mode="pd_id", cycles=2, dt=0.002)
    off = st.simulate_tracking(p.replace_scaled(1.05), ref, KP, KD, mode="pd_id", cycles=2, dt=0.002, controller_params=p)
    e_exact = st.tracking_summary(exact, ref.stride_time_s)["rmse_rad"]
    e_off = st.tracking_summary(off, ref.stride_time_s)["rmse_rad"]
    assert all(b > 2 * a for a, b in zip(e_exact, e_off))
    assert max(e_off) < 0.02
