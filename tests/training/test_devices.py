"""Training over several devices (issue 13) on the CPU: 4 host devices forced by XLA_FLAGS in a process apart.

The session itself sees one CPU device (XLA_FLAGS must be set before JAX starts), so each check runs
``multidevice_worker.py`` in a subprocess with ``--xla_force_host_platform_device_count=4`` and asserts on
the numbers it prints: the sharded epoch against the one-device epoch (same seed, same total walkers), the
checkpoint round trip 2 devices -> 1 -> 2, trainings spread over a (train, data) mesh, the ``--devices``
errors; and (slow) the walker through ``gait-mjx train`` on 2 devices resumed on 1 and back, and a
two-process ``jax.distributed`` run whose checkpoint this one-device session resumes.
"""

import json
import os
import pathlib
import socket
import subprocess
import sys

import jax
import numpy as np
import pytest

WORKER = pathlib.Path(__file__).with_name("multidevice_worker.py")
ROOT = pathlib.Path(__file__).resolve().parents[2]
TOL = 1e-5  # |a - b| / (1 + |a|): the order of float sums over devices differs, nothing else


def _env(devices: int, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if not k.startswith("JAX_") and k != "XLA_FLAGS"}
    # the session's XLA optimization level and fusion emitters (tests/conftest.py) carry over, no other XLA flag
    level = [f for f in os.environ.get("XLA_FLAGS", "").split()
             if f.startswith(("--xla_backend_optimization_level", "--xla_cpu_use_fusion_emitters"))]
    env.update(XLA_FLAGS=" ".join([f"--xla_force_host_platform_device_count={devices}", *level]), JAX_PLATFORMS="cpu",
               PYTHONPATH=str(ROOT) + os.pathsep + env.get("PYTHONPATH", ""), GAIT_MJX_JAX_CACHE="off", **extra)
    return env


def _result(out: str, err: str, rc: int, what: str) -> dict:
    lines = [x for x in out.splitlines() if x.startswith("RESULT ")]
    assert rc == 0 and lines, f"{what} failed (rc {rc}):\n{err[-3000:]}"
    return json.loads(lines[-1][len("RESULT "):])


def worker(check: str, tmp_path, devices: int = 4) -> dict:
    p = subprocess.run([sys.executable, str(WORKER), check, str(tmp_path)], capture_output=True, text=True,
                       env=_env(devices), cwd=str(ROOT), timeout=600)
    return _result(p.stdout, p.stderr, p.returncode, f"multidevice_worker.py {check}")


def _close(d: dict, tol: float = TOL) -> None:
    assert d["int_diffs"] == [], d
    assert d["max_rel"] < tol, d


def test_sharded_epoch_equals_one_device_epoch(tmp_path):
    r = worker("epoch", tmp_path)
    assert r["devices"] == 4
    _close(r["state"])  # every leaf of the TrainingState after 2 epochs, updates included
    _close(r["metrics"])
    assert r["updates"] > 0
    # the layout: walkers and the replay buffer split 4 ways, parameters replicated
    assert r["walkers_per_device"] == 2 and r["buffer_rows_per_device"] == r["buffer_size"] // 4
    assert r["params_replicated"]
    assert r["grads_all_reduced"]  # each device's share of the mini-batch: every gradient is all-reduced
    # what crosses devices is a step's transitions and the mini-batch's indices, never the replay buffer
    assert r["all_gather_shapes"] and all(s and s[0] < r["buffer_size"] for s in r["all_gather_shapes"])


def test_checkpoint_round_trip_two_devices_one_two(tmp_path):
    r = worker("checkpoint", tmp_path)
    assert r["to_one_exact"] and r["to_one_devices"] == 1  # saved on 2 devices, restored bit for bit on 1
    assert r["policy_exact"] and r["policy_devices"] == 1  # the evaluation's read of a 2-device checkpoint
    _close(r["next_epoch"])  # the 1-device continuation = the 2-device one
    assert r["to_two_exact"] and r["to_two_epoch"] == 2 and r["to_two_sharding_as_trainer"]
    assert r["to_two_buffer_rows_per_device"] == 160  # restored into the 2-device layout
    _close(r["after_round_trip"])
    assert r["no_buffer_size"] == 0 and r["no_buffer_rows_per_device"] == 160  # fresh buffer laid out alike


def test_trainings_spread_over_the_train_axis(tmp_path):
    r = worker("batched", tmp_path)
    assert r["mesh"] == {"train": 2, "data": 2}  # 2 trainings on 4 devices: one pair each
    _close(r["state"])
    _close(r["metrics"])
    assert r["buffer_shard"] == [1, 160, 3]  # one training's half buffer per device
    assert r["bytes_mesh"] < r["bytes_one"] / 2


def test_devices_errors_name_the_flag_and_the_fix(tmp_path):
    r = worker("cli", tmp_path)
    for name, res in r.items():
        assert res["rc"] == 2 and not res["written"], (name, res)
        lines = res["stderr"].strip().splitlines()
        assert len(lines) == 1 and "--devices" in lines[0], (name, res)
    assert "only 4 cpu device(s) are visible; pass --devices 4 or fewer" in r["too_many"]["stderr"]
    assert "ddpg.num_envs=6 is not a multiple of 4; pass --devices 3" in r["indivisible"]["stderr"]
    assert "set ddpg.num_envs to a multiple of 4" in r["indivisible"]["stderr"]
    assert "all 4 visible devices (no --devices)" in r["default_indivisible"]["stderr"]
    assert "--devices must be >= 1" in r["zero"]["stderr"]


def test_devices_beyond_the_visible_ones_in_this_session(tmp_path, capsys):
    from gait_mjx.cli import main as cli_main

    assert len(jax.devices()) == 1
    rc = cli_main(["train", "--config", "cpu", "--subjects", "2014001", "--run-dir", str(tmp_path / "r"), "--devices", "2"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--devices 2: only 1 cpu device(s) are visible" in err[0]
    assert not (tmp_path / "r").exists()


@pytest.mark.slow
def test_walker_trains_on_two_devices_resumes_on_one_and_back(tmp_path):
    """gait-mjx train on the walker (MJX): --devices 2 with the quality probe, --resume --devices 1, --devices 2."""
    r = worker("cli_resume", tmp_path)
    assert r["rc"] == [0, 0, 0]
    assert r["num_devices"] == [2, 1, 2] and r["mesh"][0] == {"train": 1, "data": 2}
    assert r["env_steps"][-1] == 320 and sorted(set(r["env_steps"])) == r["env_steps"]  # one record per epoch
    assert r["quality_keys"] == ["quality/hip_rmse_rad"] and r["finite_losses"]


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


@pytest.mark.slow
def test_two_processes_train_together_and_their_checkpoint_resumes_on_one_device(tmp_path):
    """jax.distributed on localhost: 2 processes x 2 CPU devices train one 4-device state (gloo collectives);
    it equals this session's one-device training, and its checkpoint restores here."""
    port = _free_port()
    procs = [subprocess.Popen([sys.executable, str(WORKER), "distributed", str(tmp_path)], stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, cwd=str(ROOT),
                              env=_env(2, JAX_COORDINATOR_ADDRESS=f"127.0.0.1:{port}", JAX_NUM_PROCESSES="2",
                                       JAX_PROCESS_ID=str(i)))
             for i in range(2)]
    res = []
    for i, p in enumerate(procs):
        out, err = p.communicate(timeout=600)
        res.append(_result(out, err, p.returncode, f"process {i}"))
    assert [r["process"] for r in res] == [0, 1]
    assert all(r["processes"] == 2 and r["global_devices"] == 4 and r["local_devices"] == 2 for r in res)

    sys.path.insert(0, str(WORKER.parent))
    try:
        import multidevice_worker as w
    finally:
        sys.path.remove(str(WORKER.parent))
    from gait_mjx.training.checkpoint import Checkpointer

    one = w.trainer(None)
    ref, m_ref = w.epochs(one, one.init(seed=6), 2)
    saved = np.load(tmp_path / "distributed_state.npz")
    flat = [saved[f"arr_{i}"] for i in range(len(saved.files))]
    _close(w.differences(jax.tree.leaves((ref, m_ref)), flat))
    restored, meta = Checkpointer(tmp_path / "run").restore(one.abstract_state())
    assert meta["epoch"] == 2
    assert all(np.array_equal(a, b) for a, b in zip(jax.tree.leaves(jax.device_get(restored)), flat))
