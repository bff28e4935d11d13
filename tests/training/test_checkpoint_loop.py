"""Checkpoint round trip (bit-exact continuation on CPU), the outer loop's stopping rules and logs."""

import dataclasses
import json

import jax
import numpy as np
import pytest

from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.agents.ddpg.toy_env import PointMassEnv, gain_randomization
from gait_mjx.agents.ddpg.train import DDPGTrainer
from gait_mjx.training.checkpoint import CheckpointError, Checkpointer, restore_policy
from gait_mjx.training.logging import RunLogger
from gait_mjx.training.loop import Budget, stop_reason, train_loop

CFG = DDPGConfig(num_envs=4, steps_per_epoch=10, batch_size=16, buffer_size=300, learning_starts=16,
                 actor_hidden=(16,), critic_hidden=(16,), return_window=8, noise=dataclasses.replace(DDPGConfig().noise, kind="ou"))


@pytest.fixture(scope="module")
def trainer():
    return DDPGTrainer(PointMassEnv(), CFG, episode_length=15, randomization_fns=gain_randomization(4))


def _leaves_equal(a, b):
    la, lb = jax.tree.leaves(a), jax.tree.leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("include_buffer", [True, False])
def test_restore_then_next_epoch_equals_uninterrupted(tmp_path, trainer, include_buffer):
    ts = trainer.init(seed=5)
    for _ in range(3):
        ts, _ = trainer.epoch(ts)
    ck = Checkpointer(tmp_path, keep=2, include_buffer=include_buffer)
    ck.save(3, ts, {"epoch": 3, "includes_buffer": include_buffer})
    saved = jax.device_get(ts)
    ts_next, m_next = trainer.epoch(ts)  # uninterrupted
    ts_next, m_next = jax.device_get((ts_next, m_next))
    abstract = trainer.abstract_state()
    fresh = jax.tree.map(lambda x: jax.numpy.zeros(x.shape, x.dtype), abstract.buffer)
    restored, meta = Checkpointer(tmp_path, keep=2, include_buffer=include_buffer).restore(abstract, fresh_buffer=fresh)
    assert meta["epoch"] == 3
    if include_buffer:
        _leaves_equal(restored, saved)
        ts_b, m_b = trainer.epoch(restored)
        _leaves_equal(ts_b, ts_next)
        _leaves_equal(m_b, m_next)
    else:
        _leaves_equal(restored.replace(buffer=None), saved.replace(buffer=None))
        assert int(restored.buffer.size) == 0
    ck.close()


def test_keep_last_k_and_policy_item(tmp_path, trainer):
    ts = trainer.init()
    ck = Checkpointer(tmp_path, keep=2)
    for e in (1, 2, 3):
        ck.save(e, ts, {"epoch": e})
    assert sorted(ck.manager.all_steps()) == [2, 3]
    params, stats, meta = restore_policy(tmp_path)
    _leaves_equal(params, ts.actor_params)
    np.testing.assert_array_equal(stats.mean, ts.normalizer.mean)
    assert meta["epoch"] == 3
    ck.close()


def _as_if_saved_on_a_gpu(run_dir):
    """Rewrite the device Orbax recorded for every array of every checkpoint item to ``cuda:0``."""
    n = 0
    for f in (run_dir / "checkpoints").rglob("_sharding"):
        d = json.loads(f.read_text())
        d = {k: json.dumps({**json.loads(v), "device_str": "cuda:0"}) for k, v in d.items()}
        f.write_text(json.dumps(d))
        n += 1
    assert n >= 2  # state and policy


def test_checkpoint_saved_on_another_device_restores_here(tmp_path, trainer):
    """A run trained on a GPU is evaluated (policy) and resumed (state) on a CPU machine."""
    ts = trainer.init(seed=2)
    ts, _ = trainer.epoch(ts)
    ck = Checkpointer(tmp_path, keep=2)
    ck.save(1, ts, {"epoch": 1, "includes_buffer": True})
    ck.close()
    _as_if_saved_on_a_gpu(tmp_path)
    params, stats, _ = restore_policy(tmp_path)
    _leaves_equal(params, ts.actor_params)
    np.testing.assert_array_equal(stats.mean, ts.normalizer.mean)
    restored, meta = Checkpointer(tmp_path).restore(trainer.abstract_state())
    _leaves_equal(restored, ts)
    assert meta["epoch"] == 1


def test_incompatible_checkpoint_is_refused_with_names(tmp_path, trainer):
    ts = trainer.init()
    ck = Checkpointer(tmp_path, keep=2)
    ck.save(1, ts, {"epoch": 1})
    other = DDPGTrainer(PointMassEnv(), dataclasses.replace(CFG, actor_hidden=(8,)), 15, gain_randomization(4))
    with pytest.raises(CheckpointError, match=r"leaves differ.*Dense_0"):
        Checkpointer(tmp_path).restore(other.abstract_state())


def test_stop_reason_rules():
    b = Budget(total_env_steps=1000, max_episodes=50, stop_return=10.0, window=5)
    assert stop_reason(b, 10, [3], [20.0]) is None  # too few episodes for the return rule
    assert "mean return" in stop_reason(b, 10, [6], [20.0])
    assert "episodes" in stop_reason(b, 10, [60], [1.0])
    assert "env steps" in stop_reason(b, 1000, [1], [1.0])
    # several trainings: all must pass
    assert stop_reason(b, 10, [6, 6], [20.0, 5.0]) is None
    assert stop_reason(Budget(), 10**9, [10**6], [1e9]) is None


def test_loop_logs_checkpoints_and_stops(tmp_path, trainer):
    ts = trainer.init()
    ck = Checkpointer(tmp_path, keep=3)
    logger = RunLogger(tmp_path, progress=False)
    res = train_loop(trainer, ts, ck, logger, Budget(total_env_steps=4 * 10 * 5), start_epoch=0,
                     log_every=2, checkpoint_every=2, meta={"fingerprint": "x"})
    logger.close()
    assert res.finished and res.epoch == 5 and res.env_steps == 200
    assert sorted(ck.manager.all_steps()) == [2, 4, 5]
    lines = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert [r["epoch"] for r in lines] == [2, 4, 5]
    r = lines[-1]
    for k in ("episode_return", "episode_length", "env_steps_per_s", "updates_per_s", "critic_loss", "env/distance"):
        assert k in r
    assert any(p.name.startswith("events.out.tfevents") for p in (tmp_path / "tb").iterdir())
    _, meta = Checkpointer(tmp_path).restore(trainer.abstract_state())
    assert meta["finished"] and meta["fingerprint"] == "x" and meta["env_steps"] == 200
    ck.close()


def test_loop_time_cap_leaves_checkpoint(tmp_path, trainer):
    ck = Checkpointer(tmp_path, keep=3)
    logger = RunLogger(tmp_path, progress=False)
    res = train_loop(trainer, trainer.init(), ck, logger, Budget(minutes=1e-6), start_epoch=7)
    logger.close()
    assert not res.finished and "time cap" in res.reason and res.epoch == 8
    assert ck.manager.latest_step() == 8
    ck.close()
