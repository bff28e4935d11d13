"""``gait-mjx dynamics``: bad input refused in one line; the full report (slow) writes its files."""

import json

import pytest

from gait_mjx.cli import main
from gait_mjx.data.reference import save_references
from gait_mjx.envs.synthetic import synthetic_reference


@pytest.fixture()
def ref_file(tmp_path):
    path = tmp_path / "ref.json"
    save_references(path, [synthetic_reference("syn0", height_m=1.68, mass_kg=67.5)])
    return path


def test_unknown_subject_is_a_clear_error(ref_file, tmp_path, capsys):
    rc = main(["dynamics", "--reference", str(ref_file), "--subject", "nobody", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "nobody" in capsys.readouterr().err


def test_bad_gains_are_a_clear_error(ref_file, tmp_path, capsys):
    rc = main(["dynamics", "--reference", str(ref_file), "--kp", "0,100", "--out", str(tmp_path / "o")])
    assert rc == 2
    assert "--kp" in capsys.readouterr().err


@pytest.mark.slow
def test_report_writes_figures_table_and_json(ref_file, tmp_path):
    out = tmp_path / "dyn"
    assert main(["dynamics", "--reference", str(ref_file), "--cycles", "3", "--out", str(out)]) == 0
    for name in ("lyapunov.png", "tracking.png", "id_torques.png", "dynamics.md", "dynamics.json"):
        assert (out / name).stat().st_size > 0
    res = json.loads((out / "dynamics.json").read_text())
    assert res["mujoco_checks"]["mass_matrix_max_abs_err_lumped_foot"] < 1e-8
    assert res["mujoco_checks"]["bias_max_abs_err_welded_foot"] < 1e-8
    # the default gains are make train's (the default named config's), where V's sampled rise stays ~1e-6 of its start
    from gait_mjx.configs import build_config

    c = build_config(None).env.control
    assert res["gains"] == {"kp": [c.kp_hip, c.kp_knee], "kd": [c.kd_hip, c.kd_knee]}
    ly = res["lyapunov_regulation"]
    assert ly["V_max_step_increase_rel"] <= 1e-5  # measured ~2e-6 at the named configs' gains (a wrong M or sign: order 1)
    assert max(ly["V_final_J"]) <= 1e-9 * min(ly["V_initial_J"])
    assert res["lyapunov_regulation"]["paper_eq23_max_step_increase_J"] > 0
    assert [r["joint"] for r in res["inverse_dynamics_table"]] == ["hip", "knee"]
    assert "| hip |" in (out / "dynamics.md").read_text()
