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


def _pd(subject, kp, kd, mass, hip, rate, fell=False):
    r = _row(subject, kp, 0, hip, fell=fell)
    r.update(kd_scale=kd, mass_scale=mass, torque_rate_by_sampling={"control_last": rate / 2, "control_mean": rate / 3, "physics": rate})
    return r


def _rule_result(rows):
    return {"format": S.FORMAT, "grid": {"base_gains": {"kp_hip": 100.0, "kd_hip": 10.0, "kp_knee": 50.0, "kd_knee": 5.0},
                                          "cycles": {"transient": 2, "keep": 10}}, "rows": rows}


def test_gain_rule_picks_the_closest_set_that_never_chatters_at_any_mass(tmp_path):
    rows = []
    for s in ("a", "b"):
        rows += [_pd(s, 1.0, 1.0, m, 0.010, 900.0) for m in (0.95, 1.0, 1.05)]  # qualifies
        rows += [_pd(s, 2.0, 1.0, m, 0.006, 1500.0) for m in (0.95, 1.0, 1.05)]  # qualifies, closer: the best
        # the closest at x1, but b buzzes at the lighter mass: out
        rows += [_pd(s, 3.0, 1.0, m, 0.004, 5000.0 if (s == "b" and m == 0.95) else 1500.0) for m in (0.95, 1.0, 1.05)]
        rows += [_pd(s, 4.0, 1.0, m, 0.003, 800.0, fell=(s == "a" and m == 1.05)) for m in (0.95, 1.0, 1.05)]  # a fall
    rows.append(_pd("a", 1.0, 1.0, 1.0, 0.001, 100.0) | {"controller": "pd_ff"})  # another controller: not judged
    rule = S.gain_rule(_rule_result(rows), chatter_bound_nmps=2100.0)
    by = {(g["kp_scale"], g["kd_scale"]): g for g in rule["sets"]}
    assert [k for k, g in by.items() if g["qualifies"]] == [(1.0, 1.0), (2.0, 1.0)]
    assert rule["best"]["kp_scale"] == 2.0 and rule["best"]["gains"] == {"kp_hip": 200.0, "kd_hip": 10.0, "kp_knee": 100.0, "kd_knee": 5.0}
    assert rule["best"]["hip_rmse_rad"] == pytest.approx(0.006) and rule["best"]["knee_rmse_rad"] == pytest.approx(0.012)
    assert by[(3.0, 1.0)]["max_at"] == {"subject": "b", "mass_scale": 0.95} and "chatter: 5000" in by[(3.0, 1.0)]["why_not"]
    assert "1 of 6 walkers fell" in by[(4.0, 1.0)]["why_not"]
    assert rule["mass_scales"] == [0.95, 1.0, 1.05]
    # a tighter bound moves the best; none left: None, said so in the table
    assert S.gain_rule(_rule_result(rows), chatter_bound_nmps=1100.0)["best"]["kp_scale"] == 1.0  # limit 990
    # the margin: 1500 is under 1600 but not 10 % under it (1440); without a margin it qualifies again
    assert S.gain_rule(_rule_result(rows), chatter_bound_nmps=1600.0)["best"]["kp_scale"] == 1.0
    bare = S.gain_rule(_rule_result(rows), chatter_bound_nmps=1600.0, chatter_margin_frac=0.0)
    assert bare["best"]["kp_scale"] == 2.0 and bare["chatter_limit_nmps"] == 1600.0
    assert "limit 1440" in S.gain_rule(_rule_result(rows), chatter_bound_nmps=1600.0)["sets"][1]["why_not"]
    none = S.gain_rule(_rule_result(rows), chatter_bound_nmps=500.0)
    assert none["best"] is None and "none of the swept gain sets qualifies" in S.gain_rule_table(none)
    res = _rule_result(rows) | {"gain_rule": rule}
    md, _ = S.write(res, tmp_path)
    assert "| **2** | **1** |" in md.read_text()


def test_gain_rule_refuses_walkers_it_cannot_judge():
    no_rate = _pd("a", 1.0, 1.0, 1.0, 0.01, 100.0)
    no_rate["torque_rate_by_sampling"] = None
    no_cycles = _pd("a", 2.0, 1.0, 1.0, 0.01, 100.0)
    no_cycles["rmse_rad"] = {"hip": None, "knee": None}
    rule = S.gain_rule(_rule_result([no_rate, no_cycles]))
    assert rule["best"] is None
    assert "without a physics-rate torque rate" in rule["sets"][0]["why_not"]
    assert "without a stable cycle" in rule["sets"][1]["why_not"]


def test_chatter_bound_must_be_positive_and_the_margin_a_fraction():
    import argparse

    from gait_mjx.evaluation.cli import ArgumentError, check_numbers

    base = dict(steps=None, transient_cycles=2, keep_cycles=10, kp_scales=[1.0], kd_scales=[1.0])
    check_numbers(argparse.Namespace(**base, chatter_bound=2100.0, chatter_margin=0.0))
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        with pytest.raises(ArgumentError, match="--chatter-bound"):
            check_numbers(argparse.Namespace(**base, chatter_bound=bad))
    for bad in (-0.1, 1.0, float("nan")):
        with pytest.raises(ArgumentError, match="--chatter-margin"):
            check_numbers(argparse.Namespace(**base, chatter_bound=None, chatter_margin=bad))


def test_one_check_names_the_bad_chatter_option_for_the_cli_and_the_script():
    from gait_mjx.evaluation.sweep import chatter_rule_error

    assert chatter_rule_error(None, None) is None and chatter_rule_error(2100.0, 0.0) is None
    assert chatter_rule_error(1.0, 0.999) is None
    for bad in (0.0, -1.0, float("nan"), float("inf")):
        assert chatter_rule_error(bad, 0.1).startswith(f"--chatter-bound {bad}:")
    for bad in (-0.1, 1.0, float("nan"), float("inf")):
        assert chatter_rule_error(2100.0, bad).startswith(f"--chatter-margin {bad}:")


def test_the_rule_on_sweeps_already_run_pools_files_of_one_base(tmp_path):
    from experiments import gain_rule as GR

    a, b = _rule_result([_pd("a", 1.0, 1.0, 1.0, 0.010, 900.0)]), _rule_result([_pd("a", 2.0, 1.0, 1.0, 0.006, 1500.0)])
    fa, fb = tmp_path / "a.json", tmp_path / "b.json"
    fa.write_text(json.dumps(a)), fb.write_text(json.dumps(b))
    out = tmp_path / "rule.json"
    assert GR.main([str(fa), str(fb), "--out", str(out)]) == 0
    rule = json.loads(out.read_text())
    assert rule["best"]["kp_scale"] == 2.0 and rule["sweeps"] == [str(fa), str(fb)] and rule["chatter_limit_nmps"] == 1890.0
    other = _rule_result([_pd("a", 1.0, 1.0, 1.0, 0.01, 900.0)])
    other["grid"]["base_gains"] = {"kp_hip": 1.0}
    fo = tmp_path / "o.json"
    fo.write_text(json.dumps(other))
    with pytest.raises(SystemExit, match="base gains"):
        GR.main([str(fa), str(fo)])
    with pytest.raises(SystemExit, match="--chatter-margin"):
        GR.main([str(fa), "--chatter-margin", "1"])
    with pytest.raises(SystemExit, match="--chatter-bound"):
        GR.main([str(fa), "--chatter-bound", "nan"])
