"""Which devices a training runs on: ``--devices N``, the (train, data) mesh, and the multi-host start.

    initialize_distributed(args.distributed)          # jax.distributed.initialize, before JAX touches a device
    mesh = plan_mesh(args.devices, num_trainings, cfg.ddpg.num_envs, cfg.ddpg.buffer_size)   # None: one device

``gait-mjx train`` uses every visible device (of every process) unless ``--devices N`` limits it; the layout of
the TrainingState on the mesh is ``gait_mjx.agents.ddpg.sharding``'s. Every refusal is a one-line ConfigError
naming ``--devices`` and saying what to change, raised before anything is built.

Multi-host (docs/training.md, "Several devices"): ``--distributed`` or ``GAIT_MJX_DISTRIBUTED=1`` calls
``jax.distributed.initialize`` with ``JAX_COORDINATOR_ADDRESS`` (host:port of process 0), ``JAX_NUM_PROCESSES``
and ``JAX_PROCESS_ID`` from the environment when they are set, else JAX's cluster auto-detection (SLURM,
Open MPI, ...). Every process then sees the global device list, runs the same program, and holds its own
devices' shards.
"""

from __future__ import annotations

import os

from gait_mjx.config import ConfigError

ENV_FLAG = "GAIT_MJX_DISTRIBUTED"


def distributed_requested(flag: bool = False) -> bool:
    return bool(flag) or os.environ.get(ENV_FLAG, "").strip().lower() in ("1", "true", "yes", "on")


def initialize_distributed(flag: bool = False) -> bool:
    """``jax.distributed.initialize`` when asked (``flag`` or GAIT_MJX_DISTRIBUTED=1); returns whether it ran.
    JAX_COORDINATOR_ADDRESS / JAX_NUM_PROCESSES / JAX_PROCESS_ID are passed when set; what is missing JAX
    auto-detects from the cluster (or it raises a one-line error naming them)."""
    if not distributed_requested(flag):
        return False
    import jax

    def env_int(name):
        v = os.environ.get(name)
        if v is None or not v.strip():
            return None
        try:
            return int(v)
        except ValueError:
            raise ConfigError(f"--distributed: {name}={v!r} is not an integer") from None

    kwargs = {"coordinator_address": os.environ.get("JAX_COORDINATOR_ADDRESS") or None,
              "num_processes": env_int("JAX_NUM_PROCESSES"), "process_id": env_int("JAX_PROCESS_ID")}
    try:
        jax.distributed.initialize(**kwargs)
    except (ValueError, TypeError) as e:
        raise ConfigError(f"--distributed: jax.distributed.initialize failed ({' '.join(str(e).split())}); set "
                          "JAX_COORDINATOR_ADDRESS=host:port, JAX_NUM_PROCESSES and JAX_PROCESS_ID on every host, "
                          "or run under a cluster manager JAX detects (SLURM, Open MPI)") from None
    return True


def is_primary() -> bool:
    """Process 0 (the only one of a one-host run): the one that writes logs and run inputs."""
    import jax

    return jax.process_index() == 0


def check_run_dir(run_dir: str | None) -> None:
    """A multi-process run needs ``--run-dir``: every process must name the same (shared) folder."""
    import jax

    if jax.process_count() > 1 and not run_dir:
        raise ConfigError(f"--distributed with {jax.process_count()} processes needs --run-dir DIR (the same shared "
                          "folder on every host; a default name carries each host's clock)")


def sync(name: str) -> None:
    """A barrier of all processes of a multi-host run (nothing with one process)."""
    import jax

    if jax.process_count() > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices(name)


def select_devices(n: int | None) -> list:
    """The first ``n`` devices (None: all); in a multi-process run, n / processes of each process's own."""
    import jax

    devices = jax.devices()
    if n is None:
        return list(devices)
    n = int(n)
    kind = getattr(devices[0], "platform", "?")
    if n < 1:
        raise ConfigError(f"--devices must be >= 1, got {n} (leave it out to use all {len(devices)} visible devices)")
    if n > len(devices):
        raise ConfigError(f"--devices {n}: only {len(devices)} {kind} device(s) are visible; pass --devices "
                          f"{len(devices)} or fewer, or leave it out to use all")
    procs = jax.process_count()
    if procs == 1:
        return list(devices[:n])
    if n % procs:
        raise ConfigError(f"--devices {n}: not a multiple of the {procs} processes of this multi-host run; pass a "
                          f"multiple of {procs} (every process contributes as many of its devices)")
    per = n // procs
    mine = [[d for d in devices if d.process_index == p] for p in range(procs)]
    fewest = min(len(m) for m in mine)
    if per > fewest:
        raise ConfigError(f"--devices {n}: {per} device(s) of each of the {procs} processes, but one has only {fewest}; "
                          f"pass --devices {procs * fewest} or fewer")
    return [d for m in mine for d in m[:per]]


def plan_mesh(n: int | None, num_trainings: int, num_envs: int, buffer_size: int):
    """The mesh of a training of ``num_trainings`` x ``num_envs`` walkers on ``--devices n`` (None: all),
    or None for one device. ConfigError (one line, naming --devices and what to change) when the data axis
    does not divide the walkers or the replay capacity."""
    from gait_mjx.agents.ddpg import sharding

    devices = select_devices(n)
    if len(devices) == 1:
        return None
    mesh = sharding.make_mesh(devices, num_trainings)
    bad = sharding.layout_problems(mesh, num_envs, buffer_size)
    if bad:
        d = sharding.data_size(mesh)
        given = f"--devices {n}" if n is not None else f"all {len(devices)} visible devices (no --devices)"
        split = (f"{num_trainings} trainings over {mesh.shape[sharding.TRAIN]} device group(s), " if num_trainings > 1 else "")
        what = "; ".join(f"{k}={v} is not a multiple of {d}" for k, v in bad)
        fits = [k for k in range(len(devices), 0, -1) if _fits(k, num_trainings, num_envs, buffer_size)]
        raise ConfigError(f"{given}: {split}each training's walkers and replay buffer split over {d} devices, but {what}; "
                          f"pass --devices {fits[0]} (a count that divides them) or set "
                          f"{' and '.join(k for k, _ in bad)} to a multiple of {d}")
    return mesh


def _fits(k: int, num_trainings: int, num_envs: int, buffer_size: int) -> bool:
    import math

    t = math.gcd(k, num_trainings) if num_trainings > 1 else 1
    d = k // t
    return num_envs % d == 0 and buffer_size % d == 0


def describe(mesh) -> str:
    """'1 device' or 'N devices (train T x data D)'."""
    if mesh is None:
        return "1 device"
    from gait_mjx.agents.ddpg import sharding

    n = int(mesh.devices.size)
    return f"{n} devices (train {mesh.shape[sharding.TRAIN]} x data {mesh.shape[sharding.DATA]})"


def mesh_record(mesh) -> dict:
    """What a checkpoint's meta and a sweep's JSON keep of the layout (informational; not in the fingerprint)."""
    if mesh is None:
        return {"num_devices": 1, "mesh": {"train": 1, "data": 1}}
    from gait_mjx.agents.ddpg import sharding

    return {"num_devices": int(mesh.devices.size),
            "mesh": {"train": int(mesh.shape[sharding.TRAIN]), "data": int(mesh.shape[sharding.DATA])}}
