"""experiments/time_to_quality.py on a synthetic metrics.jsonl."""

import json

from experiments.time_to_quality import main, time_to_quality


def _write(run, rows, cfg=True):
    run.mkdir(parents=True, exist_ok=True)
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    if cfg:
        (run / "config.json").write_text(json.dumps({"name": "gpu", "run": {"eval_every_epochs": 10}}))


def _q(epoch, wall, hip, knee, falls, **extra):
    return {"epoch": epoch, "env_steps": 1000 * epoch, "wall_s": wall - 0.5, "quality/wall_s": wall, "setup_s": 4.0,
            "quality/hip_rmse_rad": hip, "quality/knee_rmse_rad": knee, "quality/falls": falls, **extra}


def test_first_time_with_both_joints_and_no_fall(tmp_path):
    rows = [_q(10, 10.0, 0.09, 0.09, 0, **{"quality_pd/hip_rmse_rad": 0.12, "device": "NVIDIA H100 80GB HBM3"}),
            {"epoch": 15, "env_steps": 15000, "wall_s": 14.0},  # an epoch without evaluation
            _q(20, 20.0, 0.02, 0.03, 1),  # good numbers but a fall
            _q(30, 30.0, 0.027, 0.036, 0),  # knee just above
            _q(40, 40.0, 0.027, 0.034, 0),
            _q(50, 50.0, 0.020, 0.030, 0)]
    _write(tmp_path / "run", rows)
    doc = time_to_quality(tmp_path / "run")
    assert doc["time_to_quality_s"] == 44.0 and doc["reached"]  # 40 s of loop + 4 s of setup
    assert doc["device"] == "NVIDIA H100 80GB HBM3" and doc["config_name"] == "gpu" and doc["pd"]["hip_rmse_rad"] == 0.12
    assert [c["epoch"] for c in doc["curve"]] == [10, 20, 30, 40, 50] and doc["best"]["epoch"] == 50
    out = tmp_path / "ttq.json"
    assert main([str(tmp_path / "run"), "--out", str(out)]) == 0
    assert json.loads(out.read_text())["time_to_quality_s"] == 44.0


def test_never_reached_is_null_and_members_of_a_sweep(tmp_path):
    per = {"quality/hip_rmse_rad": [0.05, 0.02], "quality/knee_rmse_rad": [0.05, 0.03], "quality/falls": [0, 0]}
    rows = [_q(10, 10.0, 0.035, 0.04, 0, per_training=per), _q(20, 20.0, 0.035, 0.04, 0, per_training=per)]
    _write(tmp_path / "run", rows, cfg=False)
    doc = time_to_quality(tmp_path / "run", device="cpu")
    assert doc["time_to_quality_s"] is None and not doc["reached"] and doc["device"] == "cpu"
    assert [m["time_to_quality_s"] for m in doc["members"]] == [None, 14.0]


def test_a_log_without_quality_is_a_one_line_error(tmp_path, capsys):
    _write(tmp_path / "run", [{"epoch": 1, "env_steps": 10, "wall_s": 1.0}])
    assert main([str(tmp_path / "run"), "--out", str(tmp_path / "x.json")]) == 2
    err = capsys.readouterr().err
    assert "run.eval_every_epochs" in err and len(err.strip().splitlines()) == 1
    assert not (tmp_path / "x.json").exists()
