"""Issue 15: the `gait-mjx` dispatcher prints no optional-backend noise on stdout, and OS errors as one line
naming the path."""

from __future__ import annotations

import io
import os
import subprocess
import sys

import pytest

from gait_mjx.cli import _DropNoise, describe


def test_no_warp_noise_on_stdout_and_one_line_on_stderr(tmp_path):
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    env.pop("GAIT_MJX_DEBUG", None)
    r = subprocess.run([sys.executable, "-m", "gait_mjx.cli", "train", "--set", "ddpg.num_envs=0", "--run-dir",
                        str(tmp_path / "r")], capture_output=True, text=True, env=env, timeout=300)
    assert r.returncode == 2
    assert "Failed to import" not in r.stdout
    assert r.stderr.strip().splitlines()[-1].startswith("gait-mjx train: error: ddpg.num_envs = 0")
    assert "Failed to import" not in r.stderr.strip().splitlines()[-1]


def test_drop_noise_passes_everything_else_through_chunked_writes():
    s = io.StringIO()
    d = _DropNoise(s)
    for chunk in ("Fail", "ed to import warp: No module named 'warp'\nkeep ", "this\nFailed", " to import", " mujoco_warp: x\n",
                  "Failed to parse: y\n", "partial"):
        d.write(chunk)
    d.close_out()
    assert s.getvalue() == "keep this\nFailed to parse: y\npartial"


def test_os_errors_name_their_path(tmp_path):
    from tests.data.test_bad_input import file_size_limit  # noqa: F401 (same helper as the data tests)

    from gait_mjx.io_atomic import write_text

    assert describe(OSError(28, "No space left on device", "/runs/a/config.json")) == "/runs/a/config.json: No space left on device"
    target = tmp_path / "big.txt"
    with pytest.raises(OSError) as e, file_size_limit(1000):
        write_text(target, "x" * 5000)
    assert str(target) in describe(e.value) and not target.exists()
