"""The per-subject ILC in worker processes (gait_mjx.envs.feedforward_workers): the same results as in this process."""

import dataclasses
import os
import sys

import jax
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.data.reference import default_reference_path, load_references
from gait_mjx.envs import feedforward_workers as fw
from gait_mjx.envs.walker_env import WalkerEnv
from gait_mjx.training.config import rehab_env_config

SUBJECTS = ["2014015", "2014004"]
SCALES = (0.95, 1.0)  # combinations (s0, 0.95), (s0, 1.0), (s1, 0.95), (s1, 1.0)
ILC = dict(iterations=2, harmonics=4, gain=0.25, seconds=1.0, transient_s=0.5)  # a small ILC: 3 rollouts of 1 s


def _config():
    return apply_overrides(rehab_env_config(), ["control.feedforward_iterations=2", "control.feedforward_window_s=1",
                                               "control.feedforward_transient_s=0.5", "control.feedforward_check_s=0",
                                               f"control.feedforward_harmonics={ILC['harmonics']}"])  # the ILC dict's


@pytest.fixture(scope="module")
def twin_jobs():
    """The twin env as WalkerEnv._learn_feedforward builds it, and jobs on two subjects at scales 1.0 and 0.95."""
    cfg = _config()
    plain = dataclasses.replace(
        cfg, control=dataclasses.replace(cfg.control, feedforward_iterations=0),
        reset=dataclasses.replace(cfg.reset, random_phase=False, noise_q_rad=0.0, noise_dq_radps=0.0))
    twin = WalkerEnv(plain, load_references(default_reference_path(), SUBJECTS), SCALES)
    reset = jax.jit(twin.reset_with_sys)
    jobs = [(c, reset(twin.combination_sys(c), jax.random.PRNGKey(0))) for c in (1, 2)]  # (s0, 1.0), (s1, 0.95)
    return twin, jobs


@pytest.fixture(scope="module")
def in_process(twin_jobs):
    twin, jobs = twin_jobs
    return fw.learn_feedforward_jobs(twin, jobs, workers=1, **ILC)


def _assert_equal(a, b):
    assert a.best_iteration == b.best_iteration and a.rmse_rad == b.rmse_rad
    assert np.array_equal(a.coeffs, b.coeffs) and np.array_equal(a.candidates, b.candidates)


def test_workers_learn_the_same_feedforward_bit_for_bit(twin_jobs, in_process):
    twin, jobs = twin_jobs
    out = fw.learn_feedforward_jobs(twin, jobs, workers=2, **ILC)
    assert len(out) == 2
    for a, b in zip(out, in_process):
        _assert_equal(a, b)
    assert np.abs(in_process[0].candidates[1]).max() > 1.0  # a real ILC step, not two zero feedforwards


def _recording_popen(monkeypatch):
    """Every worker process launched from here on, in launch order."""
    procs, real = [], fw.subprocess.Popen

    def popen(*a, **k):
        procs.append(real(*a, **k))
        return procs[-1]

    monkeypatch.setattr(fw.subprocess, "Popen", popen)
    return procs


def test_workers_start_before_the_start_states_exist(twin_jobs, in_process, monkeypatch):
    """learn_feedforward_started launches the workers, then asks for the starts (the twin's reset compiles while
    the workers import and build their walkers), and learns what the in-process ILC learns from them."""
    twin, jobs = twin_jobs
    procs = _recording_popen(monkeypatch)
    launched_when_asked = []

    def starts():
        launched_when_asked.append(len(procs))
        return [s for _, s in jobs]

    out, got = fw.learn_feedforward_started(twin, [c for c, _ in jobs], starts, workers=2, **ILC)
    assert launched_when_asked == [2]
    assert got[0] is jobs[0][1] and got[1] is jobs[1][1]
    for a, b in zip(out, in_process):
        _assert_equal(a, b)


def test_a_failing_start_stops_the_workers(twin_jobs, monkeypatch):
    twin, jobs = twin_jobs
    procs = _recording_popen(monkeypatch)

    def starts():
        raise RuntimeError("the reset failed")

    with pytest.raises(RuntimeError, match="the reset failed"):
        fw.learn_feedforward_started(twin, [c for c, _ in jobs], starts, workers=2, **ILC)
    assert len(procs) == 2 and all(p.poll() is not None for p in procs)  # none left waiting for its start


def test_the_env_learns_in_workers_when_told(monkeypatch, in_process):
    monkeypatch.setenv(fw.WORKERS_ENV, "2")
    env = WalkerEnv(_config(), load_references(default_reference_path(), SUBJECTS), SCALES)
    _assert_equal(env.feedforward_results[SUBJECTS[0]], in_process[0])  # the nominal walker (1.0) of subject 0
    assert set(env.feedforward_timing_s) == {"start_s", "ilc_s"}


def test_a_failing_worker_names_its_subject(twin_jobs):
    twin, jobs = twin_jobs
    c, start = jobs[1]
    bad = start.replace(pipeline_state=start.pipeline_state.replace(qpos=start.pipeline_state.qpos[:-1]))
    with pytest.raises(fw.FeedforwardWorkerError, match=r"subject '2014004' failed \(exit 1\): ValueError") as e:
        fw.learn_feedforward_jobs(twin, [jobs[0], (c, bad)], workers=2, **ILC)
    assert "\n" not in str(e.value) and fw.WORKERS_ENV in str(e.value)


def test_a_worker_that_writes_no_result_is_an_error(twin_jobs, monkeypatch):
    twin, jobs = twin_jobs
    monkeypatch.setattr(fw, "worker_command", lambda job, res: [sys.executable, "-c", "print('nothing')"])
    # both run at once: whichever worker is found first is named
    with pytest.raises(fw.FeedforwardWorkerError, match=r"subject '(2014015|2014004)' failed \(exit 0 but no result file\)"):
        fw.learn_feedforward_jobs(twin, jobs, workers=2, **ILC)


def test_workers_run_on_the_cpu_with_this_sys_path():
    env = fw.worker_environ()
    assert env["JAX_PLATFORMS"] == "cpu" and env["OMP_NUM_THREADS"] == "1"
    paths = env["PYTHONPATH"].split(os.pathsep)
    assert all((os.path.abspath(p) if p else os.getcwd()) in paths for p in sys.path)


@pytest.mark.parametrize("raw, want", [("3", 3), (" 1 ", 1), ("", None)])
def test_the_worker_count_variable(monkeypatch, raw, want):
    monkeypatch.setenv(fw.WORKERS_ENV, raw)
    assert fw.workers_from_env() == want


@pytest.mark.parametrize("raw", ["0", "-2", "two", "1.5"])
def test_a_bad_worker_count_names_the_variable(monkeypatch, raw):
    monkeypatch.setenv(fw.WORKERS_ENV, raw)
    with pytest.raises(ValueError, match=f"{fw.WORKERS_ENV}=.*integer >= 1"):
        fw.default_workers(5)


@pytest.mark.parametrize("cores, jobs, want", [(1, 5, 1), (2, 5, 1), (3, 5, 2), (16, 5, 5), (16, 1, 1)])
def test_default_workers_stay_in_process_on_two_cores(monkeypatch, cores, jobs, want):
    monkeypatch.delenv(fw.WORKERS_ENV, raising=False)
    monkeypatch.setattr(fw, "usable_cores", lambda: cores)
    assert fw.default_workers(jobs) == want


def test_the_variable_overrides_the_cores_but_not_the_jobs(monkeypatch):
    monkeypatch.setattr(fw, "usable_cores", lambda: 2)
    monkeypatch.setenv(fw.WORKERS_ENV, "4")
    assert fw.default_workers(5) == 4 and fw.default_workers(2) == 2
