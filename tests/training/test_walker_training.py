"""The walker trainer end to end (slow: MJX compiles for minutes on CPU)."""

import json

import jax
import numpy as np
import pytest

from gait_mjx.cli import main as cli_main

SMALL = ["--set", "ddpg.num_envs=4", "--set", "ddpg.steps_per_epoch=10", "--set", "ddpg.learning_starts=40",
         "--set", "ddpg.batch_size=32", "--set", "ddpg.buffer_size=2000", "--set", "run.checkpoint_every_epochs=2",
         "--set", "ddpg.actor_hidden=32", "--set", "ddpg.critic_hidden=32"]


@pytest.mark.slow
def test_train_resume_and_load_policy(tmp_path):
    from gait_mjx.training.run import load_trained_policy

    run = tmp_path / "run"
    args = ["train", "--config", "cpu", "--subjects", "2014001", "--run-dir", str(run), "--no-progress", *SMALL]
    assert cli_main(args + ["--set", "run.total_env_steps=120"]) == 0
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert lines[-1]["env_steps"] == 120 and "env/reward/p_pd" in lines[-1] and "episode_tracking" in lines[-1]
    # a larger budget continues the same run
    assert cli_main(["train", "--run-dir", str(run), "--resume", "--no-progress", "--set", "run.total_env_steps=200"]) == 0
    lines = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    assert lines[-1]["env_steps"] == 200
    pol = load_trained_policy(run)
    assert pol.observation_size == 34 and [s.subject_id for s in pol.subjects] == ["2014001"]
    a = jax.jit(pol.act)(np.zeros((3, pol.observation_size), np.float32))
    assert a.shape == (3, 4) and np.all(np.abs(np.asarray(a)) <= 1)


@pytest.mark.slow
def test_per_subject_trainings(tmp_path):
    from gait_mjx.training.run import load_trained_policy

    run = tmp_path / "ps"
    assert cli_main(["train", "--config", "cpu", "--subjects", "2014001", "2014004", "--per-subject",
                     "--run-dir", str(run), "--no-progress", *SMALL, "--set", "run.total_env_steps=40"]) == 0
    rec = json.loads((run / "metrics.jsonl").read_text().splitlines()[-1])
    assert len(rec["per_training"]["reward"]) == 2
    pol = load_trained_policy(run)
    assert pol.per_subject
    a = pol.act(np.zeros((2, 5, pol.observation_size), np.float32))
    assert a.shape == (2, 5, 4)
    np.testing.assert_allclose(pol.subject_act(1)(np.zeros((5, pol.observation_size), np.float32)), a[1], rtol=1e-6)
