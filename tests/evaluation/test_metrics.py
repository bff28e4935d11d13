"""Metric functions on signals with known answers."""

import math

import numpy as np
import pytest

from gait_mjx.evaluation import metrics as M


def test_sine_vs_shifted_sine_rmse_is_analytic():
    # over whole periods, RMS of A sin(wt) - A sin(wt + phi) = A * sqrt(2) * |sin(phi / 2)|
    t = np.linspace(0.0, 3.0, 3000, endpoint=False)
    A, phi = 0.4, 0.3
    err = A * np.sin(2 * np.pi * t) - A * np.sin(2 * np.pi * t + phi)
    assert M.rmse(err) == pytest.approx(A * math.sqrt(2) * abs(math.sin(phi / 2)), rel=1e-9)


def test_constant_torque_has_zero_rate_and_ramp_has_its_slope():
    tau = np.full((200, 4), 12.5)
    np.testing.assert_array_equal(M.derivative_rms(tau, 0.01), 0.0)
    ramp = np.arange(100)[:, None] * np.array([0.5, -2.0])  # N*m per sample
    np.testing.assert_allclose(M.derivative_rms(ramp, 0.01), [50.0, 200.0])


def test_effort_is_mean_sum_of_squares():
    tau = np.array([[3.0, 4.0], [0.0, 0.0]])
    assert M.effort(tau) == pytest.approx(12.5)


def test_mean_sd_is_sample_sd():
    m, s = M.mean_sd(np.array([1.0, 2.0, 3.0, 4.0]))
    assert m == 2.5 and s == pytest.approx(np.std([1, 2, 3, 4], ddof=1))
    m, s = M.mean_sd(np.array([[5.0, 1.0]]))
    np.testing.assert_array_equal(s, 0.0)


def _contact(n_strikes, dt=0.01, stride_s=1.0, stance=0.6, chatter=True, lead_s=0.3):
    T = int(round((lead_s + n_strikes * stride_s + 0.2) / dt))
    t = np.arange(T) * dt
    ph = (t - lead_s) / stride_s
    c = (t >= lead_s) & ((ph % 1.0) < stance) & (ph < n_strikes)
    if chatter:  # a one-sample bounce right after each strike and a gap mid-stance
        for k in range(n_strikes):
            i = int(round((lead_s + k * stride_s) / dt))
            c[i + 1] = False
            c[i + 20] = False
    return c


@pytest.mark.parametrize("n", [1, 5, 13])
def test_known_number_of_contacts_gives_that_many_strikes_and_cycles(n):
    dt = 0.01
    c = _contact(n, dt)
    strikes = M.find_strikes(c, dt)
    assert len(strikes) == n
    np.testing.assert_allclose(strikes * dt, 0.3 + np.arange(n) * 1.0, atol=dt)
    seg = M.segment_cycles(strikes, cfg=M.CycleConfig(transient_cycles=0, keep_cycles=50))
    assert len(seg["all"]) == n - 1  # n strikes bound n - 1 full cycles


def test_contact_on_at_start_is_not_a_strike_and_brief_touch_is_ignored():
    dt = 0.01
    c = np.zeros(300, bool)
    c[:40] = True  # standing at t=0
    c[100] = True  # 10 ms touch: not a strike (min_on_s = 30 ms)
    c[200:260] = True
    np.testing.assert_array_equal(M.find_strikes(c, dt), [200])


def test_segment_drops_transient_and_keeps_ten():
    strikes = np.arange(0, 1500, 100)  # 15 strikes, 14 cycles
    seg = M.segment_cycles(strikes, cfg=M.CycleConfig(transient_cycles=2, keep_cycles=10))
    assert seg["kept"][0] == (200, 300) and len(seg["kept"]) == 10 and seg["enough"]
    seg = M.segment_cycles(strikes, end=750, cfg=M.CycleConfig(transient_cycles=2, keep_cycles=10))
    assert len(seg["kept"]) == 5 and not seg["enough"]  # cycles after a fall at 750 are dropped


def test_cycles_that_are_not_strides_are_flagged_and_not_kept():
    # strides of 100 samples, then a dragging foot's extra strike splits one stride into 40 + 60 samples
    strikes = [0, 100, 200, 300, 340, 400, 500, 600, 700, 800, 900]
    cfg = M.CycleConfig(transient_cycles=2, keep_cycles=6)
    seg = M.segment_cycles(strikes, cfg=cfg, stride_steps=100)
    assert seg["not_strides"] == [(300, 340), (340, 400)]
    assert seg["kept"] == [(200, 300), (400, 500), (500, 600), (600, 700), (700, 800), (800, 900)] and seg["enough"]
    assert M.segment_cycles(strikes, cfg=cfg)["kept"][1] == (300, 340)  # without the subject's stride: counted
    # within the tolerance (15 %) a cycle is a stride; beyond it, not
    assert M.segment_cycles([0, 100, 214], cfg=M.CycleConfig(transient_cycles=0, keep_cycles=2), stride_steps=100)["not_strides"] == []
    assert M.segment_cycles([0, 100, 216], cfg=M.CycleConfig(transient_cycles=0, keep_cycles=2), stride_steps=100)["not_strides"] == [(100, 216)]


def test_walker_metrics_reports_and_skips_non_strides():
    dt, T = 0.01, 1500
    on = np.zeros(T, bool)
    for t0 in list(range(30, T - 60, 100)) + [590]:  # one extra strike at 5.9 s (the one at 6.3 s is then chatter)
        on[t0:t0 + 25] = True
    q = np.zeros((T, 7))
    sig = {"q": q, "q_ref": q, "torque_nm": np.zeros((T, 4)), "foot_contact": np.stack([on, on], 1).astype(float)}
    m = M.walker_metrics(sig, dt, M.CycleConfig(transient_cycles=1, keep_cycles=10), subject_stride_s=1.0)
    assert m["cycles"]["not_strides"] == 2 and m["cycles"]["kept"] == 10
    assert all(abs((b - a) - 1.0) < 0.02 for a, b in m["cycles"]["kept_ranges_s"])


def test_time_to_threshold_on_decaying_error():
    dt = 0.001
    t = np.arange(0, 5, dt)
    err = 0.5 * np.exp(-t / 0.4) * np.cos(2 * np.pi * 3 * t)  # oscillating decay: envelope hits 0.1 at 0.4 ln 5
    ts = M.time_below(err, dt, 0.1)
    envelope_time = 0.4 * math.log(5.0)
    assert ts <= envelope_time + dt
    assert ts > envelope_time - 1.0 / 3  # within one oscillation period of the envelope crossing
    assert M.time_below(np.full(10, 0.01), dt, 0.1) == 0.0
    assert M.time_below(np.r_[np.zeros(5), 1.0], dt, 0.1) == math.inf
    # monotone decay: exact
    err = 0.5 * np.exp(-t / 0.4)
    assert M.time_below(err, dt, 0.1) == pytest.approx(envelope_time, abs=dt)


def _walker(T=1400, dt=0.01, offset=0.03, shift_joint=0.0, fall_at=None):
    t = np.arange(T) * dt
    ph = 2 * np.pi * t / 1.0
    q_ref = np.zeros((T, 7))
    q_ref[:, 0] = 0.3 * np.sin(ph)
    q_ref[:, 1] = 0.4 * np.sin(ph + 1)
    q_ref[:, 3] = 0.3 * np.sin(ph + np.pi)
    q_ref[:, 4] = 0.4 * np.sin(ph + 1 + np.pi)
    q = q_ref.copy()
    q[:, [0, 3]] += offset  # constant hip error: every cycle RMSE = offset
    q[:, [1, 4]] += 2 * offset * np.sin(ph)[:, None]  # sinusoidal knee error: RMSE = 2 offset / sqrt 2
    contact = np.zeros((T, 2))
    contact[:, 0] = ((t - 0.05) % 1.0) < 0.6
    contact[:5, 0] = 0
    tau = np.stack([20 + 5 * np.sin(ph), 10 * np.cos(ph), 20 - 5 * np.sin(ph), -10 * np.cos(ph)], axis=1)
    done = np.zeros(T)
    if fall_at is not None:
        done[fall_at:] = 1
    return {"q": q, "q_ref": q_ref, "torque_nm": tau, "foot_contact": contact, "done": done,
            "forward_velocity_mps": np.full(T, 1.2)}


def test_walker_metrics_known_answers():
    dt = 0.01
    m = M.walker_metrics(_walker(), dt, subject_speed_mps=1.0)
    assert m["cycles"]["kept"] == 10 and m["cycles"]["enough"] and not m["fell"]
    assert m["rmse_rad"]["hip"][0] == pytest.approx(0.03) and m["rmse_rad"]["hip"][1] == pytest.approx(0.0, abs=1e-12)
    assert m["rmse_rad"]["knee_l"][0] == pytest.approx(0.06 / math.sqrt(2), rel=1e-3)
    assert m["rmse_deg"]["hip_r"][0] == pytest.approx(math.degrees(0.03))
    assert m["max_error_rad"]["knee"] == pytest.approx(0.06, rel=1e-3)
    assert m["torque_range_nm"]["hip_r"] == pytest.approx([15, 25], abs=0.01)
    # d/dt (5 sin(2 pi t)) has RMS 5 * 2 pi / sqrt 2 (finite differences: within 0.1 %)
    assert m["torque_rate_rms"]["hip_r"] == pytest.approx(5 * 2 * math.pi / math.sqrt(2), rel=2e-3)
    assert m["speed_ratio"] == pytest.approx(1.2)
    assert m["stride_time_s"][0] == pytest.approx(1.0, abs=0.011)
    assert m["time_to_below_threshold_s"]["hip"] == 0.0


def test_walker_metrics_fall_truncates_cycles():
    m = M.walker_metrics(_walker(fall_at=650), 0.01)
    assert m["fell"] and m["fall_time_s"] == pytest.approx(6.5)
    assert m["cycles"]["kept"] == 4 and not m["cycles"]["enough"]


def test_walker_metrics_rejects_bad_shapes():
    w = _walker()
    w["q"] = w["q"][:, :4]
    with pytest.raises(M.MetricsError, match=r"\[T, 7\]"):
        M.walker_metrics(w, 0.01)


def test_reduction_and_change():
    assert M.reduction_pct(0.04, 0.1) == pytest.approx(60.0)
    assert M.change_pct(0.105, 0.1) == pytest.approx(5.0)
    assert M.reduction_pct(0.1, 0.0) is None


def test_strikes_sooner_than_half_the_subjects_stride_are_not_new_cycles():
    w = _walker(T=1400)
    # a second touch-down 0.45 s after every strike (a shuffle), after a 0.35 s lift-off
    c = w["foot_contact"][:, 0].copy()
    t = np.arange(len(c)) * 0.01
    c[((t - 0.05) % 1.0 >= 0.10) & ((t - 0.05) % 1.0 < 0.45)] = 0
    w["foot_contact"][:, 0] = c
    plain = M.walker_metrics(w, 0.01)
    paced = M.walker_metrics(w, 0.01, subject_stride_s=1.0)
    assert plain["cycles"]["found"] > 20  # 0.45 s apart: both touch-downs pass the fixed 0.4 s rule
    assert paced["cycles"]["found"] == 13 and paced["stride_time_s"][0] == pytest.approx(1.0, abs=0.011)


def test_torque_rate_by_sampling_sees_what_the_last_physics_step_aliases():
    """A 100 Hz buzz on smooth torques, simulated at 500 Hz and sampled at 100 Hz on the same phase of every control
    step: the last physics step's torque does not see it, nor the control step's mean (one whole period per step);
    the physics rate does, at its known finite-difference RMS."""
    dt, sub = 0.01, 5
    h = dt / sub
    w = _walker()
    T = w["torque_nm"].shape[0]
    t = (np.arange(T * sub) - (sub - 1)) * h  # the last physics step of control step k at k * dt, as _walker samples
    ph = 2 * np.pi * t
    slow = np.stack([20 + 5 * np.sin(ph), 10 * np.cos(ph), 20 - 5 * np.sin(ph), -10 * np.cos(ph)], axis=1)
    buzz = 2.0 * np.sin(2 * np.pi * 100.0 * t + 0.3)[:, None]  # N*m
    taus = (slow + buzz).reshape(T, sub, 4)
    np.testing.assert_allclose(taus[:, -1] - buzz.reshape(T, sub)[:, -1:], w["torque_nm"], atol=1e-9)
    w = dict(w, torque_nm=w["torque_nm"], torque_mean_nm=taus.mean(axis=1))
    prev = np.concatenate([taus[:1, :1], taus[:-1, -1:]], axis=0)  # the previous step's last torque (the first: its own first)
    w["torque_rate_sq_physics"] = np.mean((np.diff(np.concatenate([prev, taus], axis=1), axis=1) / h) ** 2, axis=1)
    m = M.walker_metrics(w, dt, subject_speed_mps=1.0)
    by = m["torque_rate_by_sampling"]
    base = M.walker_metrics(_walker(), dt, subject_speed_mps=1.0)["torque_rate_rms"]["all"]
    assert by["control_last"] == m["torque_rate_rms"]["all"] == pytest.approx(base, rel=1e-9)  # the buzz is invisible there
    assert by["control_mean"] == pytest.approx(base, rel=0.01)  # a whole period per step: its mean is 0 (the slow part's mean lags)
    fast = 2.0 * 2 * math.sin(math.pi * 100.0 * h) / h / math.sqrt(2)  # finite differences of a sine at step h, RMS
    assert by["physics"] == pytest.approx(math.sqrt(base ** 2 + fast ** 2), rel=0.02) and by["physics"] > 10 * base
    # without the extra signals: only the tables' sampling
    assert M.walker_metrics(_walker(), dt, subject_speed_mps=1.0)["torque_rate_by_sampling"] == {
        "control_last": base, "control_mean": None, "physics": None}
