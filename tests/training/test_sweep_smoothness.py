"""experiments/sweep_smoothness.py's per-subject summary on hand-made members, and the experiments' subjects from
another reference file (``config_and_subjects(..., reference)``)."""

import pytest

from experiments import sweep_smoothness
from experiments._common import config_and_subjects
from gait_mjx.data.reference import default_reference_path, load_references, retimed_references, save_references


def test_per_subject_counts_each_member_against_its_own_plain_pd():
    rows = [{"torque_rate_rms": {"a": 400.0, "b@0.65x": 300.0}, "pd_torque_rate_rms": {"a": 410.0, "b@0.65x": 290.0}},
            {"torque_rate_rms": {"a": 420.0, "b@0.65x": 280.0}, "pd_torque_rate_rms": {"a": 415.0, "b@0.65x": 285.0}},
            {"torque_rate_rms": {"a": 405.0, "b@0.65x": 310.0}, "pd_torque_rate_rms": {"a": 412.0, "b@0.65x": 288.0}}]
    out = sweep_smoothness.per_subject(rows)
    assert out["a"] == {"rate_median": 405.0, "rate_range": [400.0, 420.0], "pd_rate_median": 412.0,
                        "members_below_pd": 2}
    assert out["b@0.65x"]["members_below_pd"] == 1 and out["b@0.65x"]["pd_rate_median"] == pytest.approx(288.0)


def test_config_and_subjects_reads_another_reference(tmp_path):
    path = tmp_path / "slow.json"
    save_references(path, retimed_references(load_references(default_reference_path(), ["2014004"]), [1.0, 0.65]))
    _, _, subjects = config_and_subjects("cpu", [], path)
    assert [s.subject_id for s in subjects] == ["2014004", "2014004@0.65x"]
    _, _, default = config_and_subjects("cpu", [])
    assert [s.subject_id for s in default] == [s.subject_id for s in load_references(default_reference_path())]
