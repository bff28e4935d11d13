"""Issue 15: a short CPU training killed with SIGKILL mid-training and during a checkpoint write, then
``--resume``d, ends with the same metrics as an uninterrupted run, one record per epoch (slow: subprocesses)."""

from __future__ import annotations

import json
import os
import pathlib
import signal
import subprocess
import sys
import time

import pytest

EPOCHS = 6
OVERRIDES = ["ddpg.num_envs=8", "ddpg.steps_per_epoch=20", "ddpg.buffer_size=200000", "ddpg.learning_starts=200",
             "ddpg.batch_size=64", "ddpg.actor_hidden=32,32", "ddpg.critic_hidden=32,32", "ddpg.updates_per_step=1",
             f"run.total_env_steps={8 * 20 * EPOCHS}", "run.checkpoint_every_epochs=1", "run.keep_checkpoints=3",
             "run.minutes=0"]
TIMING = ("wall_s", "env_steps_per_s", "updates_per_s", "setup_s")


def _cmd(run: pathlib.Path, resume: bool) -> list[str]:
    cmd = [sys.executable, "-m", "gait_mjx.cli", "train", "--run-dir", str(run), "--no-progress"]
    if resume:  # the run's own config.json (as `make train` resumes)
        return cmd + ["--resume"]
    cmd += ["--config", "cpu", "--subjects", "2014001"]
    for o in OVERRIDES:
        cmd += ["--set", o]
    return cmd


def _env():
    return {**os.environ, "JAX_PLATFORMS": "cpu", "PYTHONUNBUFFERED": "1"}


def _records(run: pathlib.Path) -> list[dict]:
    return [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]


def _epochs_logged(run: pathlib.Path) -> int:
    p = run / "metrics.jsonl"
    return len(p.read_text().splitlines()) if p.is_file() else 0


def _kill_when(run: pathlib.Path, resume: bool, ready, timeout_s: float = 400.0) -> bool:
    """Start a training, SIGKILL it as soon as ``ready()``; False if it finished before that."""
    proc = subprocess.Popen(_cmd(run, resume), env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE)
    t0 = time.monotonic()
    try:
        while proc.poll() is None and time.monotonic() - t0 < timeout_s:
            if ready():
                proc.send_signal(signal.SIGKILL)
                proc.wait(30)
                return True
            time.sleep(0.002)
        return False
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(30)


def _writing_a_checkpoint(run: pathlib.Path) -> bool:
    d = run / "checkpoints"
    try:
        return _epochs_logged(run) >= 3 and any("tmp" in p.name for p in d.iterdir())
    except OSError:
        return False


def _without_timing(recs: list[dict]) -> list[dict]:
    return [{k: v for k, v in r.items() if k not in TIMING and not k.endswith("/wall_s")} for r in recs]


@pytest.mark.slow
def test_sigkill_mid_training_and_mid_checkpoint_then_resume_equals_uninterrupted(tmp_path):
    ref = tmp_path / "uninterrupted"
    r = subprocess.run(_cmd(ref, False), env=_env(), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]

    run = tmp_path / "killed"
    assert _kill_when(run, False, lambda: _epochs_logged(run) >= 2), "the run finished before the kill"
    killed_mid_write = _kill_when(run, True, lambda: _writing_a_checkpoint(run))
    assert killed_mid_write, "no checkpoint write was caught in flight"
    r = subprocess.run(_cmd(run, True), env=_env(), capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]

    got, want = _records(run), _records(ref)
    assert [x["epoch"] for x in got] == list(range(1, EPOCHS + 1))  # one record per epoch
    assert [x["env_steps"] for x in got] == sorted(x["env_steps"] for x in got)
    assert _without_timing(got) == _without_timing(want)  # the same numbers as the uninterrupted run
    assert not any("tmp" in p.name for p in (run / "checkpoints").iterdir())
