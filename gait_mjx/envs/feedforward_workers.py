"""The per-subject ILC (``gait_mjx.envs.feedforward.learn_feedforward``) in worker processes.

One subject's ILC is seconds of Python-bound MuJoCo C (GIL-bound: threads do not help), and the subjects are
independent, so ``learn_feedforward_jobs(twin, jobs, ...)`` runs them in up to ``workers`` subprocesses
``python -m gait_mjx.envs.feedforward_workers JOB_FILE RESULT_FILE`` (subprocess, not multiprocessing: no
``__main__`` guard needed in users' scripts, and no fork of a process whose JAX has started threads).

A job is ``(combination, start_state)``: a combination of the twin env (a WalkerEnv with the feedforward off
and a deterministic reset: ``WalkerEnv.feedforward_twin()``) and its unbatched env start state.
A worker gets the twin's very config object, the combination's subject and link-mass scale (its job file),
builds ``WalkerEnv(config, [subject], (mass_scale,))`` (its combination 0 is the same walker: the same MjModel,
gains and limits), then reads the start state from its stdin (NumPy, ``jax.device_get``, pickled) and runs
``learn_feedforward(env, 0, start, ...)`` on the CPU (``JAX_PLATFORMS=cpu``, one thread), so the results equal
the in-process ones bit for bit. ``learn_feedforward_started`` launches the workers before the start states
exist (the twin's reset compiles meanwhile) and hands each its start when it is ready.

With one worker (or one job) everything runs in this process, as ``learn_feedforward(twin, combination, ...)``
calls. The worker count is a host resource setting, not part of the saved config: ``default_workers`` (one
per job up to the usable cores - 1; in-process on <= 2 cores), or the environment variable
``GAIT_MJX_ILC_WORKERS`` (an integer >= 1).
"""

from __future__ import annotations

import os
import pickle
import subprocess
import sys
import tempfile
import time
from typing import Any, Callable, Sequence

from gait_mjx.envs.feedforward import FeedforwardResult, learn_feedforward

WORKERS_ENV = "GAIT_MJX_ILC_WORKERS"

# what a worker runs on: the CPU, one thread (the ILC is MuJoCo C; JAX only builds the env there)
_WORKER_ENV = {
    "JAX_PLATFORMS": "cpu",
    "CUDA_VISIBLE_DEVICES": "",
    "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false",
    "OMP_NUM_THREADS": "1",
    "OPENBLAS_NUM_THREADS": "1",
    "MKL_NUM_THREADS": "1",
}


class FeedforwardWorkerError(RuntimeError):
    """A worker process of the ILC failed; the message names the subject and the worker's last stderr line."""


def usable_cores() -> int:
    """CPU cores this process may run on (its affinity where the OS tells it, else ``os.cpu_count()``)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


def workers_from_env(environ: dict | None = None) -> int | None:
    """The worker count set by ``GAIT_MJX_ILC_WORKERS`` (an integer >= 1), None if unset or empty."""
    raw = (os.environ if environ is None else environ).get(WORKERS_ENV, "").strip()
    if not raw:
        return None
    try:
        n = int(raw)
    except ValueError:
        n = 0
    if n < 1:
        raise ValueError(f"{WORKERS_ENV}={raw!r}: expected an integer >= 1 (1 = learn in this process)")
    return n


def default_workers(n_jobs: int) -> int:
    """Worker processes for ``n_jobs`` ILC jobs: ``GAIT_MJX_ILC_WORKERS`` if set, else one per job up to the
    usable cores - 1 (one is left to this process); 1 (in this process) on <= 2 cores. Never more than the jobs."""
    n = workers_from_env()
    if n is None:
        cores = usable_cores()
        n = 1 if cores <= 2 else cores - 1
    return max(1, min(n, n_jobs))


def learn_feedforward_jobs(twin, jobs: Sequence[tuple[int, Any]], iterations: int, harmonics: int, gain: float,
                           seconds: float, transient_s: float, workers: int | None = None) -> list[FeedforwardResult]:
    """``learn_feedforward`` of every job ``(combination, start_state)`` of ``twin`` (a WalkerEnv), in job order.

    ``workers``: processes at a time (None: ``default_workers(len(jobs))``); <= 1 or one job runs in this
    process. ``seconds`` / ``transient_s``: the learning window and the part of it not scored (s)."""
    starts = [start for _, start in jobs]
    return learn_feedforward_started(twin, [c for c, _ in jobs], lambda: starts, iterations, harmonics, gain, seconds,
                                     transient_s, workers)[0]


def learn_feedforward_started(twin, combinations: Sequence[int], start_states: Callable[[], list], iterations: int,
                              harmonics: int, gain: float, seconds: float, transient_s: float,
                              workers: int | None = None) -> tuple[list[FeedforwardResult], list]:
    """``learn_feedforward_jobs`` with the start states still to compute: ``start_states()`` (their list, in the
    order of ``combinations``) is called once the worker processes are launched, which import JAX and MuJoCo and
    build their walkers meanwhile (~4 s of a GPU host's cold setup), and is handed to them through their stdin.
    In this process (one worker or one job) it is called first. Returns (the results, the start states)."""
    workers = default_workers(len(combinations)) if workers is None else int(workers)
    args = (iterations, harmonics, gain, seconds, transient_s)
    if workers <= 1 or len(combinations) <= 1:
        starts = list(start_states())
        return [_learn(twin, c, start, args) for c, start in zip(combinations, starts)], starts
    payloads = [_payload(twin, c, args) for c in combinations]
    with tempfile.TemporaryDirectory(prefix="gait_mjx_ilc_") as tmp:
        return _run_workers(payloads, start_states, workers, tmp)


def _learn(env, combination: int, start, args: tuple) -> FeedforwardResult:
    iterations, harmonics, gain, seconds, transient_s = args
    return learn_feedforward(env, combination, start, iterations, harmonics, gain, seconds=seconds, transient_s=transient_s)


def _payload(twin, combination: int, args: tuple) -> dict:
    """What one worker needs before its start state, picklable: the twin's config, the combination's subject and scale."""
    import gait_mjx

    i, k = twin.combinations[combination]
    return {"config": twin.config, "subject": twin.subjects[i], "mass_scale": float(k), "args": args,
            "gait_mjx_file": os.path.abspath(gait_mjx.__file__)}


def worker_environ() -> dict[str, str]:
    """The environment of a worker: this one's, on the CPU with one thread, and this process's ``sys.path``
    as PYTHONPATH (so that the worker imports the same gait_mjx)."""
    env = dict(os.environ)
    env.update(_WORKER_ENV)
    paths = [os.path.abspath(p) if p else os.getcwd() for p in sys.path]
    env["PYTHONPATH"] = os.pathsep.join(dict.fromkeys(paths))
    return env


def worker_command(job_file: str, result_file: str) -> list[str]:
    return [sys.executable, "-m", "gait_mjx.envs.feedforward_workers", job_file, result_file]


def _hand_start(proc: subprocess.Popen, start_bytes: bytes) -> None:
    """Write a worker's pickled start state to its stdin and close it; a worker that has already exited is left
    to ``_read_result`` (its exit code and stderr say why)."""
    try:
        proc.stdin.write(start_bytes)
        proc.stdin.close()
    except (BrokenPipeError, OSError):
        pass


def _run_workers(payloads: list[dict], start_states: Callable[[], list], workers: int,
                 tmp: str) -> tuple[list[FeedforwardResult], list]:
    """Run the payloads in at most ``workers`` subprocesses at a time (the rest queued), the first ones launched
    before ``start_states()`` is called; results in order, and the start states."""
    files = []
    for n, p in enumerate(payloads):
        job, res, err = (os.path.join(tmp, f"job{n}.{ext}") for ext in ("pkl", "result.pkl", "stderr"))
        with open(job, "wb") as f:
            pickle.dump(p, f, protocol=pickle.HIGHEST_PROTOCOL)
        files.append((job, res, err))
    env = worker_environ()
    queue, running, results = list(range(len(payloads))), {}, {}
    starts, start_bytes = None, None

    def launch(n: int) -> None:
        job, res, err = files[n]
        with open(err, "wb") as ferr:
            running[n] = subprocess.Popen(worker_command(job, res), env=env, stdin=subprocess.PIPE,
                                          stdout=subprocess.DEVNULL, stderr=ferr)
        if start_bytes is not None:
            _hand_start(running[n], start_bytes[n])

    try:
        while queue and len(running) < workers:
            launch(queue.pop(0))
        starts = list(start_states())  # the workers import and build their walkers meanwhile
        if len(starts) != len(payloads):
            raise ValueError(f"start_states() gave {len(starts)} start states for {len(payloads)} jobs")
        import jax

        start_bytes = [pickle.dumps(jax.device_get(s), protocol=pickle.HIGHEST_PROTOCOL) for s in starts]
        for n, proc in running.items():
            _hand_start(proc, start_bytes[n])
        while queue or running:
            while queue and len(running) < workers:
                launch(queue.pop(0))
            done = [n for n, proc in running.items() if proc.poll() is not None]
            for n in done:
                proc = running.pop(n)
                results[n] = _read_result(payloads[n]["subject"].subject_id, proc.returncode, *files[n][1:])
            if not done:
                time.sleep(0.02)
    finally:
        for proc in running.values():  # only after a failure: stop the workers this call started
            proc.kill()
            proc.wait()
    return [results[n] for n in range(len(payloads))], starts


def _read_result(subject_id: str, returncode: int, result_file: str, stderr_file: str) -> FeedforwardResult:
    """The worker's FeedforwardResult, or a one-line FeedforwardWorkerError naming the subject."""
    if returncode == 0 and os.path.exists(result_file):
        with open(result_file, "rb") as f:
            return pickle.load(f)
    with open(stderr_file, "rb") as f:
        lines = [ln.strip() for ln in f.read().decode("utf-8", "replace").splitlines() if ln.strip()]
    why = f"exit {returncode}" if returncode != 0 else "exit 0 but no result file"
    raise FeedforwardWorkerError(
        f"ILC worker of subject {subject_id!r} failed ({why}): {lines[-1] if lines else '(no stderr)'}; "
        f"{WORKERS_ENV}=1 learns it in this process")


def main(argv: Sequence[str]) -> int:
    """``python -m gait_mjx.envs.feedforward_workers JOB_FILE RESULT_FILE``: one job, result written atomically."""
    if len(argv) != 2:
        raise SystemExit("usage: python -m gait_mjx.envs.feedforward_workers JOB_FILE RESULT_FILE")
    job_file, result_file = argv
    with open(job_file, "rb") as f:
        p = pickle.load(f)
    import gait_mjx
    from gait_mjx.envs.walker_env import WalkerEnv

    mine = os.path.abspath(gait_mjx.__file__)
    if mine != p["gait_mjx_file"]:
        raise SystemExit(f"worker imported gait_mjx from {mine}, the parent from {p['gait_mjx_file']}; set PYTHONPATH")
    env = WalkerEnv(p["config"], [p["subject"]], (p["mass_scale"],))
    start = pickle.load(sys.stdin.buffer)  # the parent writes it once computed (learn_feedforward_started)
    res = _learn(env, 0, start, p["args"])
    tmp = result_file + ".tmp"
    with open(tmp, "wb") as f:
        pickle.dump(res, f, protocol=pickle.HIGHEST_PROTOCOL)
    os.replace(tmp, result_file)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
