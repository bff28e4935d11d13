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

Integrity: ``meta["checksums"]`` holds a CRC-32 of every saved leaf of ``state`` and ``policy``; a restore
recomputes them and also requires the policy's floating-point leaves to be finite. A checkpoint that cannot
be read or fails a check is *damaged*: restoring the latest falls back to the newest intact one and says so
on stderr (``restore_policy``; ``Checkpointer.restore`` also moves the damaged ones aside to
``<run_dir>/checkpoints_damaged/`` so that training can save those epochs again); with none intact, or
when a given epoch is damaged, it raises CheckpointError with one line naming the checkpoint.
"""

from __future__ import annotations

import pathlib
import shutil
import sys
import zlib
from typing import Any, Callable

import jax
import numpy as np
import orbax.checkpoint as ocp

from gait_mjx.agents.ddpg.networks import RunningStats
from gait_mjx.agents.ddpg.sharding import to_host


class CheckpointError(ValueError):
    """A checkpoint that cannot be used here (missing, or from an incompatible config)."""


class DamagedCheckpointError(CheckpointError):
    """A checkpoint that cannot be read back intact (unreadable, checksum mismatch, non-finite policy)."""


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
    """ShapeDtypeStructs of ``tree``'s leaves placed on this process's first device, or laid out as a leaf's
    own NamedSharding says (a trainer's ``abstract_state()`` on a mesh): a restore target.

    Orbax records each array's device ("cuda:0") or sharding and, without a target naming one, refuses to
    restore on another ("topology mismatch"): a run trained on a GPU could not be evaluated or resumed on a
    CPU. With this target it can, and a CPU run on a GPU as well. The stored arrays are global (Orbax writes
    every shard of a sharded one), so a checkpoint saved on N devices restores on any other count."""
    single = jax.sharding.SingleDeviceSharding(jax.devices()[0])

    def target(x):
        sh = getattr(x, "sharding", None)
        return jax.ShapeDtypeStruct(tuple(x.shape), x.dtype, sharding=sh if isinstance(sh, jax.sharding.NamedSharding) else single)

    return jax.tree.map(target, tree)


def latest_epoch(run_dir) -> int | None:
    d = checkpoint_dir(run_dir)
    if not d.is_dir():
        return None
    with _manager(run_dir, read_only=True) as m:
        return m.latest_step()


def leaf_checksums(tree) -> dict[str, str]:
    """{tree path: CRC-32 (hex) of the leaf's bytes} of every leaf of ``tree`` (host copies)."""
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    out = {}
    for path, x in flat:
        a = np.ascontiguousarray(to_host(x))  # the global array, also when it is spread over devices
        out[jax.tree_util.keystr(path)] = f"{zlib.crc32(a.view(np.uint8).reshape(-1)) & 0xFFFFFFFF:08x}"
    return out


def check_restored(item: str, tree, expected: dict[str, str] | None, where: str, finite: bool = False) -> None:
    """DamagedCheckpointError naming ``where`` and the first leaf of ``tree`` whose checksum differs from
    ``expected`` (None: a checkpoint saved before checksums; skipped) or, with ``finite``, that holds NaN/inf."""
    got = leaf_checksums(tree)
    if expected is not None:
        bad = [k for k in sorted(set(got) | set(expected)) if got.get(k) != expected.get(k)]
        if bad:
            raise DamagedCheckpointError(
                f"{where}: damaged: {len(bad)} leaves of '{item}' do not match the checksums saved with it "
                f"(e.g. {item}{bad[0]})")
    if finite:
        flat, _ = jax.tree_util.tree_flatten_with_path(tree)
        for path, x in flat:
            a = to_host(x)
            if np.issubdtype(a.dtype, np.floating) and not np.all(np.isfinite(a)):
                raise DamagedCheckpointError(
                    f"{where}: damaged: '{item}{jax.tree_util.keystr(path)}' holds non-finite values "
                    f"({int(np.sum(~np.isfinite(a)))} of {a.size})")


def _damage(where: str, e: Exception) -> DamagedCheckpointError:
    if isinstance(e, DamagedCheckpointError):
        return e
    first = (str(e).strip().splitlines() or [""])[0][:200]
    return DamagedCheckpointError(f"{where}: damaged: cannot be read ({type(e).__name__}: {first})")


def _warn(text: str) -> None:
    print(text, file=sys.stderr)


def newest_intact(steps, load: Callable[[int], Any], where: Callable[[int], str], warn: Callable[[str], None] = _warn):
    """(epoch, load(epoch), damaged newer epochs) of the newest epoch of ``steps`` whose ``load`` succeeds; each
    damaged newer one is reported through ``warn``. CheckpointError (one line) when there is none."""
    steps = sorted((int(s) for s in steps), reverse=True)
    if not steps:
        raise CheckpointError(f"{where(0).rsplit('/', 1)[0]}: holds no checkpoint")
    damaged = []
    for e in steps:
        try:
            out = load(e)
        except CheckpointError as err:
            if not isinstance(err, DamagedCheckpointError):
                raise
            damaged.append((e, err))
        except Exception as err:  # orbax / tensorstore errors of a damaged folder
            damaged.append((e, _damage(where(e), err)))
        else:
            for _, d in damaged:
                warn(f"warning: {d}; using the newest intact checkpoint, epoch {e}")
            return e, out, [x for x, _ in damaged]
    raise CheckpointError(f"no intact checkpoint: {'; '.join(str(d) for _, d in damaged[:2])}"
                          + (f" (and {len(damaged) - 2} more)" if len(damaged) > 2 else ""))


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
        sh = getattr(x, "sharding", None)  # a zero-size leaf (not stored) placed as its target says
        out.append(jax.numpy.asarray(item[k]) if k in item else jax.numpy.zeros(x.shape, x.dtype, device=sh))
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
        policy = policy_tree(ts)
        sums = {"state": leaf_checksums(item), "policy": leaf_checksums(policy)}
        if self.manager.latest_step() == epoch:  # already saved at this epoch (e.g. final == periodic)
            self.manager.delete(epoch)
        self.manager.save(
            int(epoch),
            args=ocp.args.Composite(
                state=ocp.args.StandardSave(item),
                policy=ocp.args.StandardSave(policy),
                meta=ocp.args.JsonSave({**meta, "leaves": leaves, "checksums": sums}),
            ),
            force=True,
        )
        self.manager.wait_until_finished()

    def where(self, epoch: int) -> str:
        return f"{checkpoint_dir(self.run_dir)}/{epoch}"

    def read_meta(self, epoch: int | None = None, warn: Callable[[str], None] = _warn) -> dict | None:
        """The meta item of ``epoch`` (DamagedCheckpointError if it cannot be read); without ``epoch``, that of
        the newest checkpoint whose meta can be read (damaged newer ones reported through ``warn``; None
        without checkpoints). The state is verified only when it is restored."""
        if epoch is None:
            steps = self.manager.all_steps()
            return newest_intact(steps, self.read_meta, self.where, warn)[1] if steps else None
        try:
            return self.manager.restore(epoch, args=ocp.args.Composite(meta=ocp.args.JsonRestore()))["meta"]
        except Exception as e:
            raise _damage(self.where(epoch), e) from None

    def latest_epoch(self) -> int | None:
        return self.manager.latest_step()

    def restore(self, abstract_ts, fresh_buffer=None, epoch: int | None = None, warn: Callable[[str], None] = _warn):
        """Restore (state, meta) at ``epoch`` (default: the newest intact one) into the shapes of ``abstract_ts``.

        Without a saved buffer, the state gets ``fresh_buffer`` (an empty one). Damaged checkpoints newer
        than the one restored are reported through ``warn`` and moved to ``<run_dir>/checkpoints_damaged/``
        (training saves those epochs again; Orbax would not save an epoch below its latest)."""
        if epoch is not None:
            return self._restore_at(abstract_ts, fresh_buffer, int(epoch))
        steps = self.manager.all_steps()
        if not steps:
            raise CheckpointError(f"{checkpoint_dir(self.run_dir)}: no checkpoint to resume from")
        _, out, damaged = newest_intact(steps, lambda e: self._restore_at(abstract_ts, fresh_buffer, e), self.where, warn)
        for e in damaged:
            self._move_aside(e, warn)
        return out

    def _move_aside(self, epoch: int, warn: Callable[[str], None]) -> None:
        src = checkpoint_dir(self.run_dir) / str(epoch)
        dst_dir = pathlib.Path(self.run_dir).resolve() / "checkpoints_damaged"
        dst_dir.mkdir(parents=True, exist_ok=True)
        dst = dst_dir / str(epoch)
        k = 1
        while dst.exists():
            dst, k = dst_dir / f"{epoch}.{k}", k + 1
        shutil.move(str(src), str(dst))
        self.manager.reload()
        warn(f"moved the damaged checkpoint {src} to {dst}")

    def _restore_at(self, abstract_ts, fresh_buffer, epoch: int):
        where = self.where(epoch)
        if epoch not in self.manager.all_steps():
            raise CheckpointError(f"{where}: no such checkpoint (saved epochs: {sorted(self.manager.all_steps())})")
        meta = self.read_meta(epoch)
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
        try:
            out = self.manager.restore(epoch, args=ocp.args.Composite(state=ocp.args.StandardRestore(on_this_device(abstract_item))))
        except Exception as e:
            raise _damage(where, e) from None
        sums = meta.get("checksums") or {}
        check_restored("state", out["state"], sums.get("state"), where)
        ts = unflatten_state(target, out["state"])
        check_restored("policy", policy_tree(ts), None, where, finite=True)
        if "policy" in sums:  # the item evaluation reads: damaged there = damaged checkpoint
            try:
                saved = self.manager.item_metadata(epoch)["policy"]
                pol = self.manager.restore(epoch, args=ocp.args.Composite(
                    policy=ocp.args.StandardRestore(on_this_device(getattr(saved, "tree", saved)))))["policy"]
            except Exception as e:
                raise _damage(where, e) from None
            check_restored("policy", pol, sums["policy"], where)
        if not saved_buffer:
            ts = ts.replace(buffer=fresh_buffer)
        return ts, meta

    def close(self) -> None:
        self.manager.close()


def restore_policy(run_dir, epoch: int | None = None, warn: Callable[[str], None] = _warn) -> tuple[dict, RunningStats, dict]:
    """(actor_params, RunningStats, meta) of the newest intact (or the given) checkpoint, as JAX arrays.

    A damaged newer checkpoint is reported through ``warn``; a damaged given one raises CheckpointError."""
    d = checkpoint_dir(run_dir)
    if not d.is_dir():
        raise CheckpointError(f"{run_dir}: no checkpoints/ folder (not a gait_mjx training run?)")
    where = lambda e: f"{d}/{e}"

    with _manager(run_dir, read_only=True) as m:
        def load(e: int):
            try:
                saved = m.item_metadata(e)["policy"]
                target = on_this_device(getattr(saved, "tree", saved))
                out = m.restore(e, args=ocp.args.Composite(policy=ocp.args.StandardRestore(target), meta=ocp.args.JsonRestore()))
            except Exception as err:
                raise _damage(where(e), err) from None
            meta = out["meta"] if isinstance(out["meta"], dict) else {}
            check_restored("policy", out["policy"], (meta.get("checksums") or {}).get("policy"), where(e), finite=True)
            return out

        steps = m.all_steps()
        if not steps:
            raise CheckpointError(f"{d}: holds no checkpoint")
        if epoch is not None:
            if int(epoch) not in steps:
                raise CheckpointError(f"{where(epoch)}: no such checkpoint (saved epochs: {sorted(steps)})")
            out = load(int(epoch))
        else:
            _, out, _ = newest_intact(steps, load, where, warn)
    pol = jax.tree.map(lambda x: jax.numpy.asarray(np.asarray(x)), out["policy"])
    n = pol["normalizer"]
    return pol["actor_params"], RunningStats(count=n["count"], mean=n["mean"], m2=n["m2"]), out["meta"]
