"""Issue 15, training side: checked checkpoints (checksums, finiteness, fallback), validated configs,
a non-finite loss stops the run, metrics.jsonl trimmed on resume."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import shutil

import jax
import numpy as np
import pytest

from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.agents.ddpg.toy_env import PointMassEnv, gain_randomization
from gait_mjx.agents.ddpg.train import DDPGTrainer
from gait_mjx.training.checkpoint import CheckpointError, Checkpointer, restore_policy

CFG = DDPGConfig(num_envs=4, steps_per_epoch=10, batch_size=16, buffer_size=300, learning_starts=16,
                 actor_hidden=(16,), critic_hidden=(16,), return_window=8)


@pytest.fixture(scope="module")
def trainer():
    return DDPGTrainer(PointMassEnv(), CFG, episode_length=15, randomization_fns=gain_randomization(4))


def _save_two(run, trainer):
    """Checkpoints at epochs 1 and 2 of one run; returns the two states."""
    ts1, _ = trainer.epoch(trainer.init(seed=1))
    ts1 = jax.device_get(ts1)
    ts2, _ = trainer.epoch(ts1)
    ts2 = jax.device_get(ts2)
    ck = Checkpointer(run, keep=3)
    ck.save(1, ts1, {"epoch": 1, "env_steps": 40})
    ck.save(2, ts2, {"epoch": 2, "env_steps": 80})
    ck.close()
    return ts1, ts2


def _decodable_garbage(run, trainer, tmp_path, item="policy"):
    """Epoch 2's ``item`` replaced by one that decodes fine but holds NaN and 3.4e38 (bit rot that the file
    format does not notice), its meta left as saved."""
    ts = trainer.init(seed=9)
    rot = lambda x: np.where(np.arange(x.size).reshape(x.shape) % 2 == 0, np.nan, 3.4e38).astype(x.dtype)
    bad = ts.replace(actor_params=jax.tree.map(rot, ts.actor_params),
                     critic_params=jax.tree.map(lambda x: x + 1.0, ts.critic_params))
    other = tmp_path / "other"
    ck = Checkpointer(other, keep=1)
    ck.save(2, bad, {"epoch": 2})
    ck.close()
    dst = run / "checkpoints" / "2" / item
    shutil.rmtree(dst)
    shutil.copytree(other / "checkpoints" / "2" / item, dst)


def _unreadable(run, item="policy"):
    """Every data file of epoch 2's ``item`` overwritten with bytes no decoder accepts."""
    for f in (run / "checkpoints" / "2" / item).rglob("*"):
        if f.is_file() and f.parent.name == "d":
            f.write_bytes(b"\x00\xff" * (f.stat().st_size // 2 + 1))


def _leaves_equal(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("damage", ["decodable", "unreadable"])
def test_damaged_latest_policy_names_itself_and_falls_back(tmp_path, trainer, damage, capsys):
    run = tmp_path / "run"
    ts1, _ = _save_two(run, trainer)
    _decodable_garbage(run, trainer, tmp_path) if damage == "decodable" else _unreadable(run)
    capsys.readouterr()
    params, _, meta = restore_policy(run)
    assert meta["epoch"] == 1
    _leaves_equal(params, ts1.actor_params)
    warnings = capsys.readouterr().err.strip().splitlines()
    assert len(warnings) == 1 and "checkpoints/2: damaged" in warnings[0] and "epoch 1" in warnings[0]
    with pytest.raises(CheckpointError, match=r"checkpoints/2: damaged") as e:
        restore_policy(run, epoch=2)
    assert "\n" not in str(e.value) and len(str(e.value)) < 400


def test_no_intact_checkpoint_is_one_line(tmp_path, trainer):
    run = tmp_path / "run"
    _save_two(run, trainer)
    _unreadable(run)
    shutil.rmtree(run / "checkpoints" / "1")
    with pytest.raises(CheckpointError, match="no intact checkpoint") as e:
        restore_policy(run)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize("item", ["state", "policy"])
def test_resume_restore_falls_back_and_moves_the_damaged_one_aside(tmp_path, trainer, item, capsys):
    run = tmp_path / "run"
    ts1, ts2 = _save_two(run, trainer)
    _decodable_garbage(run, trainer, tmp_path, item=item)
    abstract = trainer.abstract_state()
    ck = Checkpointer(run, keep=3)
    capsys.readouterr()
    restored, meta = ck.restore(abstract)
    assert meta["epoch"] == 1
    _leaves_equal(restored, ts1)
    assert "checkpoints/2: damaged" in capsys.readouterr().err
    assert (run / "checkpoints_damaged" / "2").is_dir() and ck.latest_epoch() == 1
    ck.save(2, ts2, {"epoch": 2})  # the epoch can be saved again (Orbax skips epochs below its latest)
    assert ck.latest_epoch() == 2
    ck.close()
    _leaves_equal(restore_policy(run)[0], ts2.actor_params)


def test_checksums_are_saved_and_an_intact_restore_warns_nothing(tmp_path, trainer, capsys):
    run = tmp_path / "run"
    _, ts2 = _save_two(run, trainer)
    capsys.readouterr()
    params, _, meta = restore_policy(run)
    assert capsys.readouterr().err == "" and meta["epoch"] == 2 and set(meta["checksums"]) == {"state", "policy"}
    _leaves_equal(params, ts2.actor_params)


# ------------------------------------------------------------------------------------------ config ranges
@pytest.mark.parametrize("override,key", [
    ("ddpg.actor_lr=nan", "ddpg.actor_lr"),
    ("ddpg.critic_lr=inf", "ddpg.critic_lr"),
    ("ddpg.actor_lr=-1e-4", "ddpg.actor_lr"),
    ("ddpg.noise.sigma=-0.1", "ddpg.noise.sigma"),
    ("run.total_env_steps=-5", "run.total_env_steps"),
    ("ddpg.num_envs=0", "ddpg.num_envs"),
    ("ddpg.discount=1.5", "ddpg.discount"),
    ("run.mass_scales=1.0,-0.5", "run.mass_scales"),
    ("run.stop_return=nan", "run.stop_return"),
    ("env.control.kp_hip=nan", "env.control.kp_hip"),
    ("env.termination.max_trunk_pitch_rad=-1", "env.termination.max_trunk_pitch_rad"),
    ("env.reset.noise_q_rad=-0.1", "env.reset.noise_q_rad"),
    ("env.model.friction=0", "env.model.friction"),
    ("env.reward.p_pd=nan", "env.reward.p_pd"),  # no range table for the reward: finiteness is generic
])
def test_every_numeric_config_field_is_range_checked(override, key):
    from gait_mjx.config import ConfigError
    from gait_mjx.configs import build_config

    with pytest.raises(ValueError, match=rf"^{key.replace('.', r'[.]')} = ") as e:
        build_config("cpu", [override])
    assert "\n" not in str(e.value)


def test_shipped_configs_pass_validation():
    from gait_mjx.configs import available_configs, build_config

    for name in available_configs():
        build_config(name).validate()


def test_cli_refuses_a_bad_number_before_building_anything(tmp_path, capsys):
    from gait_mjx.cli import main

    run = tmp_path / "run"
    assert main(["train", "--run-dir", str(run), "--set", "ddpg.num_envs=0", "--no-progress"]) == 2
    err = capsys.readouterr().err
    assert "ddpg.num_envs = 0" in err and "randomization_fn" not in err and err.count("\n") == 1
    assert not run.exists()


def test_config_with_nan_is_never_written(tmp_path):
    from gait_mjx.config import ConfigError, save_config
    from gait_mjx.configs import load_named_config

    cfg = load_named_config("cpu")
    bad = dataclasses.replace(cfg, ddpg=dataclasses.replace(cfg.ddpg, actor_lr=float("nan")))
    with pytest.raises(ConfigError, match="non-finite"):
        save_config(bad, tmp_path / "config.json")
    assert not (tmp_path / "config.json").exists()


# ------------------------------------------------------------------------------- non-finite loss, resume
class _PoisonAt:
    """The toy trainer, with the critic's parameters set to NaN before epoch ``at`` (1-based): its loss
    becomes NaN as a diverging run's does."""

    def __init__(self, trainer, at: int):
        self.t, self.at, self.calls = trainer, at, 0

    def __getattr__(self, name):
        return getattr(self.t, name)

    def epoch(self, ts):
        self.calls += 1
        if self.calls == self.at:
            ts = ts.replace(critic_params=jax.tree.map(lambda x: x * np.nan, ts.critic_params))
        return self.t.epoch(ts)


def test_non_finite_loss_stops_the_run_naming_the_epoch_and_keeps_the_last_good_checkpoint(tmp_path, trainer):
    from gait_mjx.training.logging import RunLogger
    from gait_mjx.training.loop import Budget, train_loop

    ck = Checkpointer(tmp_path, keep=5)
    logger = RunLogger(tmp_path, progress=False)
    with pytest.raises(ValueError, match=r"epoch 3: .*non-finite.*critic_loss.*checkpoint.*epoch 2") as e:
        train_loop(_PoisonAt(trainer, 3), trainer.init(seed=2), ck, logger, Budget(total_env_steps=10_000),
                   start_epoch=0, checkpoint_every=1)
    assert "\n" not in str(e.value)
    logger.close()
    assert ck.latest_epoch() == 2
    ck.close()
    params, _, meta = restore_policy(tmp_path)
    assert meta["epoch"] == 2 and all(np.all(np.isfinite(np.asarray(x))) for x in jax.tree.leaves(params))


def test_resumed_logger_keeps_one_record_per_epoch(tmp_path):
    from gait_mjx.training.logging import RunLogger

    (tmp_path / "metrics.jsonl").write_text("".join(json.dumps({"epoch": e, "env_steps": 10 * e}) + "\n" for e in (1, 2, 3, 4)))
    logger = RunLogger(tmp_path, progress=False, resume_epoch=2)
    logger.log({"epoch": 3, "env_steps": 30})
    logger.close()
    recs = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in recs] == [1, 2, 3]
    assert [r["env_steps"] for r in recs] == sorted(r["env_steps"] for r in recs)
