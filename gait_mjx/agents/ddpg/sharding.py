"""Where a DDPG training lives on several devices: a ``jax.sharding.Mesh`` and the layout of its TrainingState.

    mesh = make_mesh(jax.devices(), num_trainings)          # axes ("train", "data")
    trainer = DDPGTrainer(env, cfg, ..., mesh=mesh)          # the same epoch program, partitioned by XLA (GSPMD)

The mesh has two axes: ``train`` spreads independent trainings (a sweep's members, ``--per-subject``'s
subjects: the TrainingState's leading axis) over groups of devices, ``data`` splits each training's walkers
over the devices of its group. ``make_mesh`` gives the train axis gcd(devices, trainings) devices: trainings
need no communication with each other, so they are spread first, and the rest of the devices split walkers.

Layout (``state_specs``): the leaves with a walker axis (the env state of every walker, the exploration
noise, the per-walker episode sums) and the replay buffer's storage (its capacity axis, in contiguous
blocks) are split over ``data``; parameters, targets, optimiser states, the normaliser, the key, the
counters and the ring of completed episodes are replicated over it. The epoch is the one-device program
jitted with these in and out shardings: XLA's SPMD partitioner inserts the collectives, so every random
stream (the walkers' reset keys, the noise, the replay indices) is drawn as one device draws it
(``jax_threefry_partitionable``) and the sharded epoch computes the one-device epoch up to the order of
floating-point sums (tests/training/test_devices.py). The mini-batch of each gradient update is constrained
to ``data`` (``batch_sharding``): each device evaluates the losses on its share of the batch and XLA
all-reduces the gradients, i.e. the gradients are averaged across devices.

What crosses devices per agent step (visible in the compiled HLO, ``compiled.as_text()``): the new
transitions of all walkers are all-gathered into the buffer (one step's, ``num_envs x (2 obs + action + 2)``
floats: the ring buffer's slots are global, so a walker's transition may belong to another device's block),
the sampled mini-batch is gathered from the blocks (each device gathers the rows it holds, an all-reduce of
``batch x`` that size assembles them, each device keeps its share), the normaliser's and the metrics' sums
and the gradients are all-reduced. The buffer itself never moves (tests/training/test_devices.py reads the
compiled HLO for both claims).
"""

from __future__ import annotations

import math
from typing import Any, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

TRAIN, DATA = "train", "data"


def make_mesh(devices: Sequence, num_trainings: int = 1) -> Mesh:
    """A (train, data) mesh over ``devices``: gcd(len(devices), num_trainings) groups for the trainings, the
    rest of the devices splitting each training's walkers. Devices keep their order (a group is contiguous:
    on one host where the count allows)."""
    devs = list(devices)
    if not devs:
        raise ValueError("make_mesh: no devices")
    t = math.gcd(len(devs), int(num_trainings)) if num_trainings > 1 else 1
    return Mesh(np.asarray(devs, dtype=object).reshape(t, len(devs) // t), (TRAIN, DATA))


def data_size(mesh: Mesh | None) -> int:
    return 1 if mesh is None else int(mesh.shape[DATA])


def layout_problems(mesh: Mesh, num_envs: int, buffer_size: int) -> list[tuple[str, int]]:
    """[(config key, value)] of the sizes that the data axis does not divide (walkers, replay capacity)."""
    d = data_size(mesh)
    return [(k, v) for k, v in (("ddpg.num_envs", num_envs), ("ddpg.buffer_size", buffer_size)) if int(v) % d]


def _specs(tree, spec) -> Any:
    return jax.tree.map(lambda _: spec, tree)


def state_specs(ts, batched: bool):
    """PartitionSpecs of a TrainingState (arrays or ShapeDtypeStructs): walker leaves and the buffer's storage
    over ``data``, the rest replicated; with ``batched``, the leading training axis over ``train``."""
    lead = (TRAIN,) if batched else ()
    rep, split = P(*lead), P(*lead, DATA)
    s = _specs(ts, rep)
    return s.replace(
        env_state=_specs(ts.env_state, split),
        noise=_specs(ts.noise, split),
        episodes=s.episodes.replace(ret=split, length=split, track=split),
        buffer=None if ts.buffer is None else s.buffer.replace(data=_specs(ts.buffer.data, split)),
    )


def sys_specs(sys_v, in_axes, batched: bool):
    """PartitionSpecs of the walkers' systems: the leaves batched over walkers (``in_axes`` 0: brax's
    randomization_fn convention) over ``data``, the shared ones replicated."""
    lead = (TRAIN,) if batched else ()
    if in_axes is None:
        return _specs(sys_v, P(*lead))

    def one(ax, sub):
        if ax not in (None, 0):
            raise ValueError(f"sharding: walker systems batched on axis {ax}; only 0 (or None) is supported")
        return _specs(sub, P(*lead) if ax is None else P(*lead, DATA))

    return jax.tree.map(one, in_axes, sys_v, is_leaf=lambda x: x is None)


def named(mesh: Mesh, specs):
    """NamedShardings of a tree of PartitionSpecs."""
    return jax.tree.map(lambda s: NamedSharding(mesh, s), specs, is_leaf=lambda x: isinstance(x, P))


def batch_sharding(mesh: Mesh, batch_size: int) -> NamedSharding | None:
    """The sharding a sampled mini-batch is constrained to (split over ``data`` when it divides the batch;
    else None: every device evaluates the whole batch, the same numbers)."""
    d = data_size(mesh)
    return NamedSharding(mesh, P(DATA)) if d > 1 and batch_size % d == 0 else None


def per_device_bytes(abstract) -> int:
    """Bytes one device holds of a tree of ShapeDtypeStructs / arrays (their shardings' shard shapes)."""
    total = 0
    for x in jax.tree.leaves(abstract):
        shape = tuple(x.shape)
        sh = getattr(x, "sharding", None)
        if sh is not None:
            shape = sh.shard_shape(shape)
        total += int(np.prod(shape)) * np.dtype(x.dtype).itemsize
    return total


def to_host(x) -> np.ndarray:
    """A numpy copy of the global value of ``x``: also for an array spread over several processes
    (``multihost_utils.process_allgather``, a collective: every process must call it, in the same order)."""
    if isinstance(x, jax.Array) and not x.is_fully_addressable:
        if x.is_fully_replicated:
            return np.asarray(x.addressable_data(0))
        from jax.experimental import multihost_utils

        return np.asarray(multihost_utils.process_allgather(x, tiled=True))
    return np.asarray(jax.device_get(x))


def tree_to_host(tree):
    """``to_host`` of every leaf; the leaves this process holds whole come over in one ``jax.device_get``."""
    leaves, treedef = jax.tree.flatten(tree)
    spread = [isinstance(x, jax.Array) and not x.is_fully_addressable for x in leaves]
    local = iter(jax.device_get([x for x, s in zip(leaves, spread) if not s]))
    return jax.tree.unflatten(treedef, [to_host(x) if s else np.asarray(next(local)) for x, s in zip(leaves, spread)])
