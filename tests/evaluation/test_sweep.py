"""Sweep table and argument checks (the vmapped-gain rollout itself: test_rollouts' slow tests)."""

import json

import pytest

from gait_mjx.evaluation import sweep as S


def _row(subject, kp, seed, hip, fell=False):
    return {"subject": subject, "mass_scale": 1.0, "kp_scale": kp, "kd_scale": 1.0, "seed": seed, "controller": "pd",
            "fell": fell, "fall_time_s": None, "cycles_kept": 10, "rmse_rad": {"hip": [hip, 0.001], "knee": [2 * hip, 0.002]},
            "torque_rate_rms": 100.0, "effort_nm2": 500.0, "speed_mps": 1.1}


def test_table_pools_seeds_and_writes_files(tmp_path):
    res = {"format": S.FORMAT, "grid": {"base_gains": {"kp_hip": 300}, "cycles": {"transient": 2, "keep": 10}},
           "rows": [_row("a", 1.0, 0, 0.02), _row("a", 1.0, 1, 0.04), _row("a", 2.0, 0, 0.01, fell=True)]}
    t = S.table(res)
    lines = [l for l in t.splitlines() if l.startswith("| a ")]
    assert len(lines) == 2
    assert "0.0300 ± 0.0141" in lines[0] and "| 2 | 0 |" in lines[0]  # mean ± sd over 2 seeds, no falls
    assert "| 1 | 1 |" in lines[1]  # one seed, one fall
    md, js = S.write(res, tmp_path)
    assert json.loads(js.read_text())["rows"][0]["subject"] == "a" and "kp ×" in md.read_text()


def test_gain_factors_must_be_non_negative():
    with pytest.raises(S.RolloutError, match="kp scale"):
        S.check_factors("kp scale", [1.0, -1.0])
    with pytest.raises(S.RolloutError, match="at least one"):
        S.check_factors("kd scale", [])


def test_table_with_walkers_without_stable_cycles():
    r = _row("a", 1.0, 0, 0.02, fell=True)
    r["rmse_rad"] = {"hip": None, "knee": None}
    r["walked_s"], r["record_rmse_rad"] = 0.8, {"hip": 0.2, "knee": 0.3}
    res = {"format": S.FORMAT, "grid": {}, "rows": [r]}
    line = [l for l in S.table(res).splitlines() if l.startswith("| a ")][0]
    assert "| 0.80 | – | – | 0.200 / 0.300 |" in line
