"""Results assembly, metrics.json schema, report.md and figures on synthetic records (no simulation)."""

import json
import math

import numpy as np
import pytest

from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.evaluation import evaluate as E
from gait_mjx.evaluation import metrics as M
from gait_mjx.evaluation import plots
from gait_mjx.evaluation.report import check_schema, write_report
from tests.evaluation.walks import DT, synthetic_walk


@pytest.fixture(scope="module")
def results():
    a = synthetic_reference("a")
    b = synthetic_reference("b", height_m=1.6, mass_kg=60.0, stride_time_s=1.0, speed_mps=1.1)
    recs = {}
    for s in (a, b):
        for k, bump in ((0.95, 1.04), (1.0, 1.0), (1.05, 1.06)):
            recs[(s.subject_id, k, "policy")] = E.Record(synthetic_walk(s, 0.02 * bump, 0.0), DT)
            recs[(s.subject_id, k, "pd")] = E.Record(synthetic_walk(s, 0.05 * bump, 0.02, torque_amp=40.0), DT)
    return E.assemble(recs, [a, b], ["a"], (0.95, 1.0, 1.05))


def test_constant_offset_gives_known_rmse_and_reduction(results):
    s = results["subjects"]["a"]
    # hip_r has an offset of 0.02 rad and no lag: per-cycle RMSE 0.02 exactly
    assert s["policy"]["rmse_rad"]["hip_r"][0] == pytest.approx(0.02, rel=1e-9)
    assert s["policy"]["rmse_rad"]["hip_r"][1] == pytest.approx(0.0, abs=1e-12)
    assert s["policy"]["cycles"]["kept"] == 10 and s["policy"]["cycles"]["enough"]
    assert s["comparison"]["rmse_reduction_pct"]["hip"] > 50  # lag + bigger offset for PD
    assert s["policy"]["falls"] == 0
    assert s["trained_on"] and not results["subjects"]["b"]["trained_on"]
    assert results["generalisation"]["heldout_subjects"] == ["b"]
    # overall = the trained subjects (here "a"); paired reduction, and in how many subjects the policy is better
    assert results["overall"]["subjects"] == ["a"]
    assert results["overall"]["policy_better"]["hip"] == {"subjects": 1, "of": 1}
    red = results["overall"]["reduction_pct"]["hip"]
    assert red == pytest.approx(s["comparison"]["rmse_reduction_pct"]["hip"])


def test_robustness_change_pct(results):
    r = results["robustness"]["subjects"]["a"]["policy"]
    assert r["1.05"]["change_pct"]["hip"] == pytest.approx(6.0, rel=1e-6)
    assert r["0.95"]["change_pct"]["hip"] == pytest.approx(4.0, rel=1e-6)
    assert results["robustness"]["worst_change_pct_within_5pct"]["policy"]["hip"] == pytest.approx(6.0, rel=1e-6)
    assert results["robustness"]["policy_within_method_bounds"]["hip"] is True
    # the same worst increase in rad: 6 % of the nominal hip RMSE, and the report prints it beside the method's allowance
    nominal = results["subjects"]["a"]["policy"]["rmse_rad"]["hip"][0]
    assert r["1.05"]["change_rad"]["hip"] == pytest.approx(0.06 * nominal, rel=1e-6)
    assert results["robustness"]["worst_change_rad_within_5pct"]["policy"]["hip"] == pytest.approx(0.06 * nominal, rel=1e-6)


def test_metrics_json_schema_and_report(results, tmp_path):
    md, js = write_report(results, tmp_path)
    doc = json.loads(js.read_text())
    assert check_schema(doc) == []
    for ctrl in ("policy", "pd"):
        for j in ("hip", "knee", "hip_r", "hip_l", "knee_r", "knee_l"):
            m, sd = doc["subjects"]["a"][ctrl]["rmse_rad"][j]
            assert math.isfinite(m) and sd >= 0
        lo, hi = doc["subjects"]["a"][ctrl]["torque_range_nm"]["hip_r"]
        assert lo < hi
        assert doc["subjects"]["a"][ctrl]["torque_rate_rms"]["all"] > 0
    text = md.read_text()
    assert "0.028 ± 0.003" in text and "0.035 ± 0.004" in text  # the method's numbers beside ours
    worst_rad = results["robustness"]["worst_change_rad_within_5pct"]["policy"]["hip"]
    assert "| the same increase in rad (worst subject), hip / knee | < 0.0022 / < 0.0035" in text
    assert f"{worst_rad:+.4f} / " in text
    assert "| a | yes | policy |" in text and "| b | **no** | policy |" in text


def test_schema_check_finds_missing_fields(results):
    doc = json.loads(json.dumps({"format": "gait_mjx.eval/1", **{k: v for k, v in results.items() if k == "subjects"}}))
    del doc["subjects"]["a"]["pd"]["rmse_rad"]["knee_l"]
    del doc["subjects"]["b"]["policy"]["falls"]
    problems = check_schema(doc)
    assert any("a.pd.rmse_rad.knee_l" in p for p in problems) and any("b.policy.falls" in p for p in problems)


def test_figures_are_written(results, tmp_path):
    a = synthetic_reference("a")
    recs = {"policy": synthetic_walk(a, 0.02, 0.0), "pd": synthetic_walk(a, 0.05, 0.02, fall_at=900)}
    kept = results["subjects"]["a"]["policy"]["cycles"]["kept_ranges_s"]
    paths = [
        plots.joint_tracking(recs, DT, tmp_path / "j.png", "a", kept),
        plots.limit_cycles(recs, DT, tmp_path / "lc.png", kept, "a"),
        plots.rmse_comparison(results["subjects"], tmp_path / "cmp.png"),
    ]
    for p in paths:
        assert p.is_file() and p.stat().st_size > 10_000 and p.read_bytes()[:4] == b"\x89PNG"


def test_training_curve_from_metrics_jsonl(tmp_path):
    rows = [{"epoch": i, "env_steps": 1000 * i, "episode_return": 10.0 * i, "per_training": {"episode_return": [1, 2]}} for i in range(1, 6)]
    (tmp_path / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\nnot json\n")
    assert plots.training_curve(tmp_path / "metrics.jsonl", tmp_path / "ret.png").is_file()
    (tmp_path / "empty.jsonl").write_text(json.dumps({"epoch": 1}) + "\n")
    assert plots.training_curve(tmp_path / "empty.jsonl", tmp_path / "none.png") is None
    assert plots.training_curve(tmp_path / "missing.jsonl", tmp_path / "none.png") is None


def test_a_walker_going_the_wrong_way_gets_a_note():
    a = synthetic_reference("a")
    back = synthetic_walk(a, 0.02, 0.0)
    back["forward_velocity_mps"] = -back["forward_velocity_mps"]
    recs = {("a", 1.0, "policy"): E.Record(back, DT), ("a", 1.0, "pd"): E.Record(synthetic_walk(a, 0.05, 0.02), DT)}
    res = E.assemble(recs, [a], ["a"], (1.0,))
    assert any("a / policy: walks at -1.20 m/s" in n for n in res["notes"])
    assert not any("a / pd: walks" in n for n in res["notes"])


def test_the_rig_sentence_states_the_support_damper(results, tmp_path):
    """Every departure from the method is stated: the report names the support's damper where the rig has one."""
    from gait_mjx.training.config import rehab_env_config

    rig = E.rig_summary(rehab_env_config())
    assert rig["support_vertical_damping_ns_per_m_per_kg"] > 0
    md, _ = write_report({**results, "rig": rig}, tmp_path / "damped")
    assert f"with a damper in its vertical guide, {rig['support_vertical_damping_ns_per_m_per_kg']:g} N·s/m per kg" in md.read_text()
    md, _ = write_report({**results, "rig": {**rig, "support_vertical_damping_ns_per_m_per_kg": 0.0}}, tmp_path / "free")
    assert "damper" not in md.read_text()


def test_the_report_states_the_motors_beside_the_methods_torque_ranges(results, tmp_path):
    """The motors' limits are a departure where the torques go beyond the method's ranges: the report states both."""
    md, _ = write_report({**results, "control": {"kp_hip": 4800.0, "hip_torque_limit_nm": 120.0, "knee_torque_limit_nm": 80.0}},
                         tmp_path / "motors")
    text = md.read_text()
    assert "Motors: hip ±120 N·m, knee ±80 N·m. The method reports torques within hip 0 .. 50 and knee -10 .. 60 N·m" in text
    md, _ = write_report({**results, "control": {"kp_hip": 4800.0}}, tmp_path / "no_limits")
    assert "Motors:" not in md.read_text()


def test_sampling_section_rows_and_counts():
    from gait_mjx.evaluation.report import sampling_section

    def m(last, mean, phys):
        return {"torque_rate_by_sampling": {"control_last": last, "control_mean": mean, "physics": phys}}

    subj = {
        "a": {"trained_on": True, "policy": m(820.0, 508.0, 1873.0), "pd": m(780.0, 567.0, 1793.0), "pd_ff": m(760.0, 511.0, 1893.0)},
        "b": {"trained_on": False, "policy": m(600.0, 590.0, 650.0), "pd": m(560.0, 600.0, 640.0)},
        "old": {"trained_on": True, "policy": {"torque_rate_rms": {"all": 1.0}}, "pd": {}},  # an older file: no row
    }
    L = sampling_section(subj)
    assert L[0] == "## Torque rate by sampling (N·m/s, nominal mass: policy / PD / PD + ff)"
    rows = [l for l in L if l.startswith("| a |") or l.startswith("| b |") or l.startswith("| old |")]
    assert rows == ["| a | yes | 820 / 780 / 760 | 508 / 567 / 511 | 1873 / 1793 / 1893 |",
                    "| b | **no** | 600 / 560 / – | 590 / 600 / – | 650 / 640 / – |"]
    assert L[-2] == ("Policy below PD: 100 Hz, last physics step 0 of 2; 100 Hz, control-step mean 2 of 2; "
                     "500 Hz, every physics step 0 of 2.")
    assert sampling_section({"old": subj["old"]}) == []


def test_markdown_is_its_sections_in_order(results, tmp_path):
    """markdown() is the section functions concatenated; the optional sections are empty without their inputs."""
    from gait_mjx.evaluation import report as R

    assert R.generalisation_section({}) == [] and R.robustness_section({}) == [] and R.notes_section(None) == []
    assert R.figures_section({}, tmp_path) == [] and R.video_section({}, tmp_path) == []
    assert R.video_section({"message": "no ffmpeg"}, tmp_path) == ["## Video", "", "no ffmpeg", ""]
    assert R.protocol_section({"dt": 0.01}) == ["## Protocol", "", "- `dt`: 0.01", ""]
    subj = results["subjects"]
    L = (R.intro_section(results) + R.headline_section(results) + R.notes_section(results.get("notes"))
         + R.table2_section(subj) + R.sampling_section(subj) + R.record_section(subj) + R.per_leg_section(subj)
         + R.generalisation_section(results["generalisation"]) + R.robustness_section(results["robustness"])
         + R.protocol_section(results["protocol"]))
    assert R.markdown(results, tmp_path) == "\n".join(L)


def test_sampling_section_names_the_protocol_rates():
    from gait_mjx.evaluation.report import sampling_names, sampling_section

    assert sampling_names(0.01, 0.001)["physics"] == "1000 Hz, every physics step"
    assert sampling_names()["physics"] == "500 Hz, every physics step"  # an older metrics file: the 2 ms step of then
    subj = {"a": {"trained_on": True, **{c: {"torque_rate_by_sampling": {"control_last": 1.0, "control_mean": 2.0, "physics": 3.0}}
                                         for c in ("policy", "pd")}}}
    L = sampling_section(subj, {"dt": 0.01, "physics_dt_s": 0.001})
    assert any("1000 Hz, every physics step" in line for line in L)
    assert not any("500 Hz" in line for line in L)
