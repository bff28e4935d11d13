"""experiments/summarize_run.py on a synthetic run folder: throughput, milestones, the stopping rule."""

import json

import pytest

from experiments import summarize_run


def _run(tmp_path, returns, num_envs=8, stop=250.0):
    (tmp_path / "config.json").write_text(json.dumps(
        {"name": "x", "ddpg": {"num_envs": num_envs, "batch_size": 4, "updates_per_step": 2, "return_window": 100},
         "run": {"stop_return": stop}}))
    rows = [{"epoch": i + 1, "env_steps": 1000 * (i + 1), "updates": 20 * (i + 1), "wall_s": 10.0 + 2.0 * i,
             "episodes": 50 * (i + 1), "episode_return": r} for i, r in enumerate(returns)]
    (tmp_path / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return summarize_run.summarize_run(tmp_path)


def test_throughput_excludes_the_first_epoch_and_milestones_are_first_crossings(tmp_path):
    s = _run(tmp_path, [float("nan"), -20.0, 120.0, 90.0, 260.0])
    assert s["first_epoch_s"] == 10.0 and s["wall_s"] == 18.0
    assert s["env_steps_per_s"] == pytest.approx(4000 / 8.0) and s["updates_per_s"] == pytest.approx(80 / 8.0)
    assert s["milestones"]["100"]["env_steps"] == 3000 and s["milestones"]["250"]["wall_s"] == 18.0
    assert s["milestones"]["300"] is None
    assert s["stopped_by_rule"] and s["time_to_stop_rule_s"] == 18.0
    assert s["best_episode_return"]["value"] == 260.0


def test_rule_needs_the_episode_window_of_episodes(tmp_path):
    # 250 episodes logged at the end, but 4096 walkers: the window is 4096 episodes, not yet complete
    s = _run(tmp_path, [0.0, 300.0, 300.0, 300.0, 300.0], num_envs=4096)
    assert s["episode_window"] == 4096 and not s["stopped_by_rule"] and s["time_to_stop_rule_s"] is None


def test_bad_records_name_the_file_and_line(tmp_path):
    (tmp_path / "metrics.jsonl").write_text('{"epoch": 1, "env_steps": 1, "wall_s": 1}\nnot json\n')
    with pytest.raises(ValueError, match=r"metrics.jsonl:2"):
        summarize_run.load_records(tmp_path)
    with pytest.raises(FileNotFoundError, match="no metrics.jsonl"):
        summarize_run.load_records(tmp_path / "missing")
