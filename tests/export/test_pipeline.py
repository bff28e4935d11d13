"""End to end on a tiny trained run (slow: trains, compiles MJX rollouts): gait-mjx train -> export (baked and
reference-as-input, every check passed, the sidecar and graph written) -> distill -> eval and export of the
distilled run folder."""

from __future__ import annotations

import json

import numpy as np
import pytest

from gait_mjx.cli import main
from gait_mjx.training.config import rehab_env_config


@pytest.mark.slow
def test_train_export_distill_eval_export(tmp_path, capsys):
    run, small = tmp_path / "run", tmp_path / "small"
    argv = ["train", "--config", "cpu", "--subjects", "2014001", "2014007", "--run-dir", str(run), "--no-progress",
            "--set", "ddpg.num_envs=4", "--set", "ddpg.steps_per_epoch=10", "--set", "ddpg.buffer_size=1000",
            "--set", "ddpg.learning_starts=40", "--set", "ddpg.batch_size=16", "--set", "ddpg.actor_hidden=16",
            "--set", "ddpg.critic_hidden=16", "--set", "run.total_env_steps=40"]
    assert main(argv) == 0, capsys.readouterr().err
    out = tmp_path / "g" / "one.onnx"
    # the cpu config adapts its feedforward online, which the graph does not: refused unless held, by name
    assert main(["export", "--run-dir", str(run), "--out", str(out), "--subject", "2014007", "--check-seconds", "3"]) == 2
    assert "--hold-feedforward" in capsys.readouterr().err and not out.exists()
    held = ["--hold-feedforward"]
    assert main(["export", "--run-dir", str(run), "--out", str(out), "--subject", "2014007", "--check-seconds", "3"] + held) == 0, \
        capsys.readouterr().err
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["checks"]["recorded_states"]["passed"] and side["checks"]["closed_loop"]["passed"] and side["feedforward_held"]
    assert side["reference"] == "baked" and list(side["subjects"]) == ["2014007"] and side["actor_parameters"] == 34 * 16 + 16 + 16 * 4 + 4
    both = tmp_path / "g" / "both.onnx"
    assert main(["export", "--run-dir", str(run), "--out", str(both), "--check-seconds", "2"] + held) == 0, capsys.readouterr().err
    side = json.loads(both.with_suffix(".json").read_text())
    assert side["reference"] == "inputs" and sorted(side["subjects"]) == ["2014001", "2014007"]
    h = rehab_env_config().control.feedforward_harmonics  # the cpu config's feedforward
    assert np.asarray(side["subjects"]["2014001"]["ref_ff_coeffs"]).shape == (4, 2 * h + 1)

    assert main(["distill", "--run-dir", str(run), "--out-dir", str(small), "--hidden", "8", "--seconds", "0.5",
                 "--walkers", "4", "--dagger-iterations", "1", "--epochs", "2", "--no-eval"]) == 0, capsys.readouterr().err
    assert json.loads((small / "config.json").read_text())["ddpg"]["actor_hidden"] == [8]
    assert main(["eval", "--run-dir", str(small), "--no-heldout", "--mass-scales", "1.0", "--transient-cycles", "0",
                 "--keep-cycles", "1", "--steps", "20", "--videos", "0", "--no-figures"]) == 0, capsys.readouterr().err
    assert main(["export", "--run-dir", str(small), "--out", str(tmp_path / "s.onnx"), "--subject", "2014001",
                 "--check-seconds", "1"] + held) == 0, capsys.readouterr().err
    assert json.loads((tmp_path / "s.json").read_text())["actor_hidden"] == [8]
