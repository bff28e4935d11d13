"""Bad input to gait-mjx export / distill: one line naming the path or flag, nothing written; a graph that fails
its equivalence check is not written."""

from __future__ import annotations

import types

import numpy as np
import pytest

from gait_mjx.cli import main
from gait_mjx.data.reference import save_references
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.export import onnx_export as X


def _run(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


def _fake_run(tmp_path):
    """A run folder with a reference of two subjects and a (non-empty) checkpoint step folder."""
    run = tmp_path / "run"
    (run / "checkpoints" / "3").mkdir(parents=True)
    (run / "checkpoints" / "3" / "meta").write_text("{}")
    save_references(run / "reference.json", [synthetic_reference("a"), synthetic_reference("b")])
    return run


def test_run_folder_without_checkpoint(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    rc, err = _run(["export", "--run-dir", str(tmp_path), "--out", str(tmp_path / "c.onnx")], capsys)
    assert rc == 2 and "no checkpoint" in err and str(tmp_path) in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1
    rc, err = _run(["export", "--run-dir", str(tmp_path / "nope"), "--out", str(tmp_path / "c.onnx")], capsys)
    assert rc == 2 and "no such run folder" in err
    assert not (tmp_path / "c.onnx").exists()


def test_subject_not_in_the_runs_reference(tmp_path, capsys):
    run = _fake_run(tmp_path)
    rc, err = _run(["export", "--run-dir", str(run), "--out", str(tmp_path / "c.onnx"), "--subject", "zz"], capsys)
    assert rc == 2 and "'zz' is not in the run's reference" in err and "['a', 'b']" in err
    assert len(err.strip().splitlines()) == 1 and not (tmp_path / "c.onnx").exists()


def test_output_path_that_is_a_folder(tmp_path, capsys):
    run = _fake_run(tmp_path)
    (tmp_path / "out.onnx").mkdir()
    rc, err = _run(["export", "--run-dir", str(run), "--out", str(tmp_path / "out.onnx")], capsys)
    assert rc == 2 and "is a folder" in err and "nothing was written" in err
    (tmp_path / "side.json").mkdir()
    rc, err = _run(["export", "--run-dir", str(run), "--out", str(tmp_path / "side.onnx")], capsys)
    assert rc == 2 and "sidecar path" in err


def test_per_subject_run_needs_a_subject():
    pol = types.SimpleNamespace(per_subject=True, subjects=[synthetic_reference("a")], run_dir="r", subject_act=None)
    with pytest.raises(X.ExportError, match="one actor per subject.*pass --subject ID"):
        X._subject_act(pol, None)


@pytest.mark.parametrize("which", ["recorded", "closed_loop"])
def test_a_failed_check_writes_nothing(tmp_path, monkeypatch, tiny, which):
    """The checks run on the converted graph before the atomic writes; a failure leaves no file behind (the
    MJX rollout is replaced by an empty recording here: no compile; the checks' own numbers are tested elsewhere)."""
    import gait_mjx.export.closed_loop as CL

    monkeypatch.setattr(CL, "record_mjx", lambda env, act, n: types.SimpleNamespace())
    ok = {"passed": True, "failed": [], "rows": 0, "onnx_vs_jax_max_abs_torque_nm": 0.0, "onnx_vs_jax_max_abs_action": 0.0,
          "onnx_vs_policy_max_abs_action": 0.0, "subjects": {}}
    bad = {**ok, "passed": False, "failed": ["onnx_vs_jax_max_abs_torque_nm"], "onnx_vs_jax_max_abs_torque_nm": 1.0}
    monkeypatch.setattr(X, "check_recorded", lambda p, s, r: bad if which == "recorded" else ok)
    monkeypatch.setattr(X, "check_closed_loop", lambda p, s, r, t: {**bad, "failed": ["s0"]} if which == "closed_loop" else ok)
    out = tmp_path / "c.onnx"
    with pytest.raises(X.EquivalenceError, match="not written"):
        X.export_run(None, out, subject="s0", policy=tiny, log=lambda _t: None)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("argv,text", [
    (["--hidden", "64,x"], "expected comma-separated layer widths"),
    (["--hidden", "0,8"], "expected comma-separated layer widths"),
    (["--walkers", "0"], "walkers = 0"),
    (["--seconds", "-1"], "rollout_seconds = -1.0"),
])
def test_distill_bad_options(tmp_path, capsys, argv, text):
    rc, err = _run(["distill", "--run-dir", str(tmp_path), "--out-dir", str(tmp_path / "d")] + argv, capsys)
    assert rc == 2 and text in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "d").exists()


def test_distill_out_dir_is_a_file_or_not_empty_or_the_teacher(tmp_path, capsys):
    run = _fake_run(tmp_path)
    (tmp_path / "f").write_text("x")
    rc, err = _run(["distill", "--run-dir", str(run), "--out-dir", str(tmp_path / "f")], capsys)
    assert rc == 2 and "is a file" in err
    rc, err = _run(["distill", "--run-dir", str(run), "--out-dir", str(run)], capsys)
    assert rc == 2 and "teacher's run folder" in err
    (tmp_path / "full").mkdir()
    (tmp_path / "full" / "x").write_text("x")
    rc, err = _run(["distill", "--run-dir", str(run), "--out-dir", str(tmp_path / "full")], capsys)
    assert rc == 2 and "not empty" in err


def test_distill_table_from_a_result():
    from gait_mjx.export.distill import markdown

    o = {"hip_rmse_rad": [0.0065, 0.002], "knee_rmse_rad": [0.0078, 0.003], "falls": 0, "torque_rate_rms": 470.0, "effort_nm2": 1840.0}
    res = {"teacher_run": "t", "student_run": "s", "teacher": {"actor_hidden": [256, 128], "actor_parameters": 42372},
           "student": {"actor_hidden": [64, 64], "actor_parameters": 6660},
           "evaluation": {"teacher": {"overall": o}, "student": {"overall": o}, "baseline": {"controller": "pd_ff", "overall": o}},
           "history": [{"iteration": 0, "samples": 10, "train_mse": 1e-3, "val_mse": 2e-3, "student_walkers_fell": None}]}
    md = markdown(res)
    assert "| student | 64-64 | 6660 | 0.00650 ± 0.00200 | 0.00780 ± 0.00300 | 0 |" in md and "pd_ff (no actor)" in md
