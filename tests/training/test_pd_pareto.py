"""experiments/pd_pareto.py: plain PD's gain points, its front, and where a controller stands against it."""

import json

import pytest

from experiments import pd_pareto as P


def _row(subject, kp, kd, hip, knee, rate, fell=False, mass=1.0, controller="pd"):
    return {"subject": subject, "mass_scale": mass, "kp_scale": kp, "kd_scale": kd, "controller": controller,
            "fell": fell, "rmse_rad": {"hip": [hip, 0.0], "knee": [knee, 0.0]}, "torque_rate_rms": rate}


def _sweep(rows):
    return {"grid": {"base_gains": {"kp_hip": 300.0, "kd_hip": 20.0, "kp_knee": 200.0, "kd_knee": 10.0}}, "rows": rows}


SWEEP = _sweep([
    _row("a", 1, 1, 0.04, 0.02, 300), _row("b", 1, 1, 0.02, 0.01, 200),          # soft: smooth, loose
    _row("a", 4, 1, 0.02, 0.01, 500), _row("b", 4, 1, 0.01, 0.006, 300),         # stiff: closer, rougher
    _row("a", 4, 2, 0.03, 0.02, 600), _row("b", 4, 2, 0.02, 0.01, 400),          # dominated by (4, 1)
    _row("a", 8, 1, 0.001, 0.001, 100, fell=True), _row("b", 8, 1, 0.001, 0.001, 100),  # a fall: never on the front
    _row("a", 1, 1, 0.5, 0.5, 1, mass=1.05), _row("a", 1, 1, 0.5, 0.5, 1, controller="pd_ff"),  # not plain PD at mass 1
    _row("a", 2, 1, 0.03, 0.015, 350),                                             # subject b missing: left out
])


def test_gain_points_average_the_subjects_in_newtons_and_leave_out_incomplete_pairs():
    pts = P.gain_points([SWEEP], ["a", "b"])
    assert [(p["kp_hip"], p["kd_hip"]) for p in pts] == [(300.0, 20.0), (1200.0, 20.0), (1200.0, 40.0), (2400.0, 20.0)]
    soft = pts[0]
    assert soft["kp_knee"] == 200.0 and soft["hip_rmse_rad"] == pytest.approx(0.03)
    assert soft["knee_rmse_rad"] == pytest.approx(0.015) and soft["torque_rate_rms"] == pytest.approx(250)
    assert pts[3]["falls"] == 1 and soft["falls"] == 0


def test_the_front_holds_the_undominated_pairs_without_a_fall_by_rate():
    fr = P.front(P.gain_points([SWEEP], ["a", "b"]))
    assert [(p["kp_hip"], p["kd_hip"]) for p in fr] == [(300.0, 20.0), (1200.0, 20.0)]


def test_a_controller_below_the_front_is_dominated_by_none_and_one_above_it_by_some():
    pts = P.gain_points([SWEEP], ["a", "b"])
    good = P.against(pts, {"hip_rmse_rad": 0.01, "knee_rmse_rad": 0.005, "torque_rate_rms": 260})
    assert good["dominated_by"] == []
    assert good["closest_pd_as_smooth"]["kp_hip"] == 300.0  # the only PD as smooth
    assert good["smoothest_pd_tracking_the_hip_as_closely"] is None  # no PD without a fall tracks the hip at 0.01
    bad = P.against(pts, {"hip_rmse_rad": 0.03, "knee_rmse_rad": 0.02, "torque_rate_rms": 600})
    assert {(p["kp_hip"], p["kd_hip"]) for p in bad["dominated_by"]} == {(300.0, 20.0), (1200.0, 20.0), (1200.0, 40.0)}
    assert bad["smoothest_pd_tracking_the_hip_as_closely"]["kp_hip"] == 300.0


def test_the_script_refuses_a_file_that_is_not_a_sweep(tmp_path):
    bad = tmp_path / "x.json"
    bad.write_text(json.dumps({"rows": []}))
    with pytest.raises(SystemExit, match="x.json: expected a gait-mjx sweep JSON"):
        P.main(["--sweeps", str(bad), "--eval", str(bad)])
