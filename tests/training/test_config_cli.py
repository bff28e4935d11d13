"""Named configs, overrides and the run-folder rules of `gait-mjx train` (no training is compiled here)."""

import dataclasses

import jax
import pytest

from gait_mjx.cli import main as cli_main
from gait_mjx.config import ConfigError, apply_overrides, load_config, save_config
from gait_mjx.configs import available_configs, build_config, default_config_name, load_named_config
from gait_mjx.training.config import TrainConfig, config_fingerprint, incompatible_differences


def test_named_configs_load_and_differ():
    assert {"paper", "gpu", "cpu"} <= set(available_configs())
    paper, gpu, cpu = (load_named_config(n) for n in ("paper", "gpu", "cpu"))
    assert paper.name == "paper" and paper.ddpg.actor_lr == 1e-4 and paper.ddpg.critic_lr == 1e-4
    assert paper.ddpg.discount == 0.99 and paper.ddpg.buffer_size == 1_000_000 and paper.ddpg.batch_size == 128
    assert paper.run.max_episodes == 10_000 and paper.run.stop_return is not None and paper.ddpg.return_window == 100
    assert paper.ddpg.actor_hidden == (256, 128) == paper.ddpg.critic_hidden
    assert gpu.ddpg.num_envs >= 1024 and cpu.ddpg.num_envs <= 128
    assert 0 < cpu.run.minutes <= 14


def test_default_config_follows_the_backend():
    assert default_config_name() == ("gpu" if jax.default_backend() == "gpu" else "cpu")


def test_unknown_name_key_and_wrong_type():
    with pytest.raises(ConfigError, match="unknown config name 'nope'.*cpu"):
        load_named_config("nope")
    with pytest.raises(ConfigError, match="unknown config key 'ddpg.batchsize'"):
        build_config("cpu", ["ddpg.batchsize=3"])
    with pytest.raises(ConfigError, match="ddpg.batch_size.*int"):
        build_config("cpu", ["ddpg.batch_size=lots"])
    with pytest.raises(ConfigError, match="key=value"):
        build_config("cpu", ["ddpg.batch_size"])
    c = build_config("cpu", ["ddpg.batch_size=64", "run.mass_scales=0.95,1.05", "env.support.fraction=0.2"])
    assert c.ddpg.batch_size == 64 and c.run.mass_scales == (0.95, 1.05) and c.env.support.fraction == 0.2


def test_config_json_round_trip_and_compatibility(tmp_path):
    c = build_config("cpu", ["run.total_env_steps=123"])
    save_config(c, tmp_path / "config.json")
    back = load_config(TrainConfig, tmp_path / "config.json")
    assert back == c
    assert incompatible_differences(c, apply_overrides(c, ["run.total_env_steps=999", "run.minutes=3"])) == []
    assert config_fingerprint(c) == config_fingerprint(apply_overrides(c, ["run.total_env_steps=999"]))
    bad = apply_overrides(c, ["ddpg.num_envs=7", "env.control.kp_hip=1"])
    assert incompatible_differences(c, bad) == ["ddpg.num_envs", "env.control.kp_hip"]
    assert config_fingerprint(c) != config_fingerprint(bad)


def _existing_run(tmp_path, cfg_name="cpu"):
    run = tmp_path / "run"
    save_config(load_named_config(cfg_name), run / "config.json")
    (run / "marker.txt").write_text("keep me")
    from gait_mjx.data.reference import default_reference_path, load_references, save_references

    save_references(run / "reference.json", load_references(default_reference_path())[:1])
    return run


def test_cli_refuses_a_folder_holding_another_run(tmp_path, capsys):
    run = _existing_run(tmp_path)
    before = (run / "config.json").read_text()
    assert cli_main(["train", "--run-dir", str(run), "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "already holds a training run" in err and "--resume" in err
    assert (run / "config.json").read_text() == before and (run / "marker.txt").read_text() == "keep me"


def test_cli_resume_with_incompatible_config_is_refused(tmp_path, capsys):
    run = _existing_run(tmp_path)
    before = (run / "config.json").read_text()
    assert cli_main(["train", "--run-dir", str(run), "--resume", "--set", "ddpg.num_envs=3"]) == 2
    err = capsys.readouterr().err
    assert "differs in ddpg.num_envs" in err
    assert cli_main(["train", "--run-dir", str(run), "--resume", "--config", "paper"]) == 2
    assert "was trained with config 'cpu'" in capsys.readouterr().err
    assert (run / "config.json").read_text() == before


def test_cli_bad_input_messages(tmp_path, capsys):
    assert cli_main(["train", "--config", "nope", "--run-dir", str(tmp_path / "a")]) == 2
    assert "unknown config name" in capsys.readouterr().err
    assert cli_main(["train", "--set", "ddpg.nope=1", "--run-dir", str(tmp_path / "b")]) == 2
    assert "unknown config key 'ddpg.nope'" in capsys.readouterr().err
    assert cli_main(["train", "--resume", "--run-dir", str(tmp_path / "c")]) == 2
    assert "no run to resume" in capsys.readouterr().err
    assert cli_main(["train", "--subjects", "no-such-subject", "--run-dir", str(tmp_path / "d")]) == 2
    assert "no-such-subject" in capsys.readouterr().err
    assert not (tmp_path / "a").exists() and not (tmp_path / "b").exists() and not (tmp_path / "d").exists()


def _toy_checkpoint(run, meta):
    from gait_mjx.agents.ddpg.config import DDPGConfig
    from gait_mjx.agents.ddpg.toy_env import PointMassEnv
    from gait_mjx.agents.ddpg.train import DDPGTrainer
    from gait_mjx.training.checkpoint import Checkpointer

    cfg = DDPGConfig(num_envs=2, buffer_size=10, actor_hidden=(4,), critic_hidden=(4,))
    ck = Checkpointer(run, keep=1)
    ck.save(meta["epoch"], DDPGTrainer(PointMassEnv(), cfg, 10).init(), meta)
    ck.close()


def test_cli_finished_run_reports_done_and_changes_nothing(tmp_path, capsys):
    run = _existing_run(tmp_path)
    cfg = load_named_config("cpu")
    _toy_checkpoint(run, {"epoch": 4, "env_steps": cfg.run.total_env_steps, "fingerprint": config_fingerprint(cfg),
                          "episodes": [3], "episode_return": [1.0], "finished": True})
    before = sorted(p.name for p in run.rglob("*"))
    assert cli_main(["train", "--run-dir", str(run), "--resume-if-exists"]) == 0
    assert "training is finished" in capsys.readouterr().out
    assert sorted(p.name for p in run.rglob("*")) == before


def test_cli_checkpoint_of_another_config_is_refused(tmp_path, capsys):
    run = _existing_run(tmp_path)
    _toy_checkpoint(run, {"epoch": 2, "env_steps": 10, "fingerprint": "0123456789abcdef", "episodes": [0],
                          "episode_return": [None]})
    assert cli_main(["train", "--run-dir", str(run), "--resume"]) == 2
    assert "saved under another config" in capsys.readouterr().err


def test_an_older_config_with_run_episode_seconds_loads_with_the_same_fingerprint(tmp_path):
    """run.episode_seconds retired into env.episode_length_s (one episode length): an older config.json still
    loads, its value moves to the env's key, and its fingerprint is the one it had (older checkpoints resume)."""
    import hashlib
    import json

    from gait_mjx.config import to_dict
    from gait_mjx.training.config import RESUMABLE_KEYS, flat_config

    d = to_dict(build_config("cpu"))
    d["run"]["episode_seconds"] = 7.0
    d["env"]["episode_length_s"] = 7.0
    (tmp_path / "config.json").write_text(json.dumps(d))
    back = load_config(TrainConfig, tmp_path / "config.json")
    assert back.env.episode_length_s == 7.0 and not hasattr(back.run, "episode_seconds")
    old_flat = {k: v for k, v in flat_config(back).items() if k not in RESUMABLE_KEYS}
    old_flat["run.episode_seconds"] = 7.0  # what the fingerprint hashed before the key retired
    assert config_fingerprint(back) == hashlib.sha256(json.dumps(old_flat, sort_keys=True).encode()).hexdigest()[:16]
