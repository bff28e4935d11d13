"""Orbax checkpoints of the whole TrainingState, in ``<run_dir>/checkpoints/<epoch>/``.

Each checkpoint holds three items:

* ``state``  - the TrainingState (networks, targets, optimiser states, replay buffer unless
  ``run.checkpoint_buffer`` is off, noise, env state, key, counters, episode ring);
* ``policy`` - the actor parameters and observation statistics alone (what ``load_trained_policy`` reads);
* ``meta``   - JSON: epoch, env steps, wall time, the config fingerprint, whether the run finished and why.

Saves are synchronous (the next epoch donates the state's buffers); the last ``keep`` are kept.

The state is stored as a flat dict ``{"00042": leaf}`` of its non-empty leaves (Orbax cannot store zero-size
arrays, which MJX's Data has), with each leaf's tree path, shape and dtype in ``meta["leaves"]``; restoring
checks those against the current config's state and names the leaves that differ.
"""

from __future__ import annotations

import pathlib
from typing import Any

import jax
import numpy as np
import orbax.checkpoint as ocp

from gait_mjx.agents.ddpg.networks import RunningStats


class CheckpointError(ValueError):
    """A checkpoint that cannot be used here (missing, or from an incompatible config)."""


def checkpoint_dir(run_dir: str | pathlib.Path) -> pathlib.Path:
    return pathlib.Path(run_dir).resolve() / "checkpoints"


def _quiet_absl() -> None:
    try:
        from absl import logging as absl_logging

        absl_logging.set_verbosity(absl_logging.ERROR)
    except ImportError:
        pass


def _manager(run_dir, keep: int = 3, read_only: bool = False) -> ocp.CheckpointManager:
    _quiet_absl()
    opts = ocp.CheckpointManagerOptions(
        max_to_keep=max(1, int(keep)), create=not read_only, enable_async_checkpointing=False, read_only=read_only
    )
    handlers = {"state": ocp.StandardCheckpointHandler(), "policy": ocp.StandardCheckpointHandler(),
                "meta": ocp.JsonCheckpointHandler()}
    return ocp.CheckpointManager(checkpoint_dir(run_dir), options=opts, item_handlers=handlers)


def on_this_device(tree):
    """ShapeDtypeStructs of ``tree``'s leaves placed on this process's first device: a restore target.

    Orbax records each array's device ("cuda:0") and, without a target naming a device, refuses to restore
    on another one ("topology mismatch"): a run trained on a GPU could not be evaluated or resumed on a
    CPU. With this target it can, and a CPU run on a GPU as well."""
    sharding = jax.sharding.SingleDeviceSharding(jax.devices()[0])
    return jax.tree.map(lambda x: jax.ShapeDtypeStruct(tuple(x.shape), x.dtype, sharding=sharding), tree)


def latest_epoch(run_dir) -> int | None:
    d = checkpoint_dir(run_dir)
    if not d.is_dir():
        return None
    with _manager(run_dir, read_only=True) as m:
        return m.latest_step()


def policy_tree(ts) -> dict:
    n = ts.normalizer
    return {"actor_params": ts.actor_params, "normalizer": {"count": n.count, "mean": n.mean, "m2": n.m2}}


def flatten_state(ts) -> tuple[dict, list]:
    """({"00000": leaf, ...} of the non-empty leaves, [[path, shape, dtype], ...] of all leaves)."""
    flat, _ = jax.tree_util.tree_flatten_with_path(ts)
    item, leaves = {}, []
    for i, (path, x) in enumerate(flat):
        shape = [int(d) for d in np.shape(x)]
        leaves.append([jax.tree_util.keystr(path), shape, str(np.dtype(x.dtype))])
        if int(np.prod(shape)) > 0:
            item[f"{i:05d}"] = x
    return item, leaves


def unflatten_state(target, item: dict):
    """Inverse of flatten_state, with ``target`` (arrays or ShapeDtypeStructs) giving the structure."""
    flat, treedef = jax.tree_util.tree_flatten(target)
    out = []
    for i, x in enumerate(flat):
        k = f"{i:05d}"
        out.append(jax.numpy.asarray(item[k]) if k in item else jax.numpy.zeros(x.shape, x.dtype))
    return jax.tree_util.tree_unflatten(treedef, out)


class Checkpointer:
    """Save / restore TrainingStates of one run folder."""

    def __init__(self, run_dir, keep: int = 3, include_buffer: bool = True):
        self.run_dir = pathlib.Path(run_dir)
        self.include_buffer = include_buffer
        self.manager = _manager(run_dir, keep)

    def _state_item(self, ts):
        if not self.include_buffer:
            ts = ts.replace(buffer=None)
        return flatten_state(ts)

    def save(self, epoch: int, ts, meta: dict[str, Any]) -> None:
        item, leaves = self._state_item(ts)
        if self.manager.latest_step() == epoch:  # already saved at this epoch (e.g. final == periodic)
            self.manager.delete(epoch)
        self.manager.save(
            int(epoch),
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(item),
                policy=ocp.args.StandardSave(policy_tree(ts)),
                meta=ocp.args.JsonSave({**meta, "leaves": leaves}),
            ),
            force=True,
        )
        self.manager.wait_until_finished()

    def latest_epoch(self) -> int | None:
        return self.manager.latest_step()

    def restore(self, abstract_ts, fresh_buffer=None, epoch: int | None = None):
        """Restore (state, meta) at ``epoch`` (default latest) into the shapes of ``abstract_ts``.

        Without a saved buffer, the state gets ``fresh_buffer`` (an empty one)."""
        epoch = self.manager.latest_step() if epoch is None else epoch
        if epoch is None:
            raise CheckpointError(f"{checkpoint_dir(self.run_dir)}: no checkpoint to resume from")
        meta = self.manager.restore(epoch, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
        saved_buffer = bool(meta.get("includes_buffer", True))
        target = abstract_ts if saved_buffer else abstract_ts.replace(buffer=None)
        abstract_item, leaves = flatten_state(target)
        saved = meta.get("leaves", [])
        if [tuple(x) for x in saved] != [tuple(x) for x in leaves]:
            have = {x[0]: x[1:] for x in saved}
            want = {x[0]: x[1:] for x in leaves}
            diff = [f"{k}: checkpoint {have.get(k)} vs config {want.get(k)}" for k in sorted(set(have) | set(want)) if have.get(k) != want.get(k)]
            raise CheckpointError(
                f"{checkpoint_dir(self.run_dir)}/{epoch}: checkpoint does not match this config's training state "
                f"({len(diff)} leaves differ, e.g. {'; '.join(diff[:3])})"
            )
        out = self.manager.restore(epoch, args=ocp.args.Composite(state=ocp.args.StandardRestore(on_this_device(abstract_item))))
        ts = unflatten_state(target, out["state"])
        if not saved_buffer:
            ts = ts.replace(buffer=fresh_buffer)
        return ts, meta

    def close(self) -> None:
        self.manager.close()


def restore_policy(run_dir, epoch: int | None = None) -> tuple[dict, RunningStats, dict]:
    """(actor_params, RunningStats, meta) of the latest (or given) checkpoint, as JAX arrays."""
    d = checkpoint_dir(run_dir)
    if not d.is_dir():
        raise CheckpointError(f"{run_dir}: no checkpoints/ folder (not a gait_mjx training run?)")
    with _manager(run_dir, read_only=True) as m:
        epoch = m.latest_step() if epoch is None else epoch
        if epoch is None:
            raise CheckpointError(f"{d}: holds no checkpoint")
        saved = m.item_metadata(epoch)["policy"]
        target = on_this_device(getattr(saved, "tree", saved))
        out = m.restore(epoch, args=ocp.args.Composite(policy=ocp.args.StandardRestore(target), meta=ocp.args.JsonRestore()))
    pol = jax.tree.map(lambda x: jax.numpy.asarray(np.asarray(x)), out["policy"])
    n = pol["normalizer"]
    return pol["actor_params"], RunningStats(count=n["count"], mean=n["mean"], m2=n["m2"]), out["meta"]
