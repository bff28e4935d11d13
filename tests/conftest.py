"""Suite-wide: one fresh JAX persistent compilation cache per pytest session, shared by its xdist workers.

Many tests compile the same program (the same env step under another ``jax.jit`` wrapper, the same check program
built in another file); with the cache the second compile of an identical XLA program is a disk read. The cache is
new for every session (nothing carries over from an earlier run or from ``~/.cache``) and removed at its end, and it
is also what the CLI's in-process runs use (``GAIT_MJX_JAX_CACHE``) instead of the user's ``~/.cache/gait_mjx``.
Set ``GAIT_MJX_TEST_JAX_CACHE=off`` to compile everything every time.

And XLA's CPU backend compiles without LLVM's optimization passes (``--xla_backend_optimization_level=0``,
appended to XLA_FLAGS unless they name a level): most of the suite's time is XLA compiling MJX steps and rollouts,
and a step compiles in ~60 % of the time with the same results (a 200-step walk's state to the printed bits)
and no slower run at these sizes. It also emits fusions with XLA:CPU's elemental emitters instead of its newer
fusion emitters (``--xla_cpu_use_fusion_emitters=false``, unless XLA_FLAGS name it or this jaxlib does not know it):
an MJX step or rollout then compiles in ~45 % of the time (a 300-step rollout of 8 walkers: 7.6 s instead of
13.5 s) and runs about as fast; the numbers agree to float32 rounding, not to the bit, with the default emitters, and every
comparison the suite makes to the bit is between programs compiled alike. ``GAIT_MJX_TEST_XLA_OPT=default``
keeps XLA's default level and emitters."""

from __future__ import annotations

import os
import shutil
import tempfile

_VAR = "GAIT_MJX_TEST_JAX_CACHE"
_created: list[str] = []


OPT_FLAG = "--xla_backend_optimization_level"
EMITTER_FLAG = "--xla_cpu_use_fusion_emitters"  # tests/training/test_devices.py hands both on to its processes


def _xla_knows(flag: str) -> bool:
    """Whether this jaxlib's XLA takes the flag: XLA aborts a process whose XLA_FLAGS name an unknown one, so a
    process apart starts a CPU client with it (~1.5 s, once a session: the workers inherit XLA_FLAGS)."""
    import subprocess
    import sys

    env = dict(os.environ, XLA_FLAGS=f"{flag}=false", JAX_PLATFORMS="cpu")
    probe = "import jax; jax.devices('cpu')"
    try:
        return subprocess.run([sys.executable, "-c", probe], env=env, capture_output=True, timeout=120).returncode == 0
    except (OSError, subprocess.SubprocessError):
        return False


def pytest_configure(config):
    if os.environ.get("GAIT_MJX_TEST_XLA_OPT", "").lower() != "default":
        flags = os.environ.get("XLA_FLAGS", "")
        if OPT_FLAG not in flags:
            flags += f" {OPT_FLAG}=0"
        if EMITTER_FLAG not in flags and "PYTEST_XDIST_WORKER" not in os.environ and _xla_knows(EMITTER_FLAG):
            flags += f" {EMITTER_FLAG}=false"
        os.environ["XLA_FLAGS"] = flags.strip()  # before JAX starts its backend (workers inherit it)
    d = os.environ.get(_VAR)
    if d is None:  # the controller (or a run without xdist): its workers inherit the variable, so share the dir
        d = tempfile.mkdtemp(prefix="gait_mjx_test_jax_cache_")
        os.environ[_VAR] = d
        _created.append(d)
    if d.lower() == "off":
        return
    import jax

    os.environ["GAIT_MJX_JAX_CACHE"] = d
    jax.config.update("jax_compilation_cache_dir", d)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", 0.5)


def pytest_unconfigure(config):
    for d in _created:
        shutil.rmtree(d, ignore_errors=True)
