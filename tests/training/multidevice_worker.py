"""The multi-device checks, run in a process of their own (tests/training/test_devices.py starts it).

    XLA_FLAGS=--xla_force_host_platform_device_count=4 JAX_PLATFORMS=cpu python multidevice_worker.py CHECK DIR

XLA_FLAGS must be set before JAX starts, so these run apart from the test session (which sees one CPU
device). Each CHECK prints one JSON line (the numbers the test asserts on). ``distributed`` is one process of
a two-process run (JAX_COORDINATOR_ADDRESS / JAX_NUM_PROCESSES / JAX_PROCESS_ID set by the test).
"""

from __future__ import annotations

import json
import pathlib
import re
import sys

import jax
import numpy as np

from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.agents.ddpg.noise import NoiseConfig
from gait_mjx.agents.ddpg.sharding import make_mesh, tree_to_host
from gait_mjx.agents.ddpg.toy_env import PointMassEnv, gain_randomization
from gait_mjx.agents.ddpg.train import DDPGTrainer

# TD3's options on (twin critic, target smoothing, delayed actor): every traced branch of the update runs;
# learning_starts = one agent step of all walkers, so the second epoch updates
CFG = DDPGConfig(num_envs=8, steps_per_epoch=10, batch_size=16, buffer_size=320, learning_starts=16,
                 actor_hidden=(16,), critic_hidden=(16,), return_window=8, twin_critic=True, policy_noise=0.2,
                 policy_delay=2, noise=NoiseConfig(kind="ou", sigma=0.3))


def trainer(mesh, hparams=None):
    return DDPGTrainer(PointMassEnv(), CFG, episode_length=15, randomization_fns=gain_randomization(CFG.num_envs),
                       hparams=hparams, mesh=mesh)


def epochs(t, ts, n):
    m = None
    for _ in range(n):
        ts, m = t.epoch(ts)
    return ts, m


def differences(a, b) -> dict:
    """The largest |a - b| / (1 + |a|) over the float leaves, and the integer leaves that differ (paths)."""
    fa = jax.tree_util.tree_flatten_with_path(tree_to_host(a))[0]
    fb = jax.tree.leaves(tree_to_host(b))
    worst, where, ints = 0.0, "", []
    assert len(fa) == len(fb)
    for (path, x), y in zip(fa, fb):
        assert x.shape == y.shape, (jax.tree_util.keystr(path), x.shape, y.shape)
        if np.issubdtype(x.dtype, np.floating):
            e = float(np.max(np.abs(x - y) / (1.0 + np.abs(x)))) if x.size else 0.0
            if e > worst:
                worst, where = e, jax.tree_util.keystr(path)
        elif not np.array_equal(x, y):
            ints.append(jax.tree_util.keystr(path))
    return {"max_rel": worst, "where": where, "int_diffs": ints}


def exact(a, b) -> bool:
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(tree_to_host(a)), jax.tree.leaves(tree_to_host(b))))


def shard_rows(x) -> int:
    return int(x.sharding.shard_shape(x.shape)[0])


def check_epoch(_dir) -> dict:
    one = trainer(None)
    ref, m_ref = epochs(one, one.init(seed=1), 2)
    four = trainer(make_mesh(jax.devices()))
    ts0 = four.init(seed=1)
    hlo = re.sub(r"/\*index=\d+\*/", "", four._epoch.lower(ts0, four.sys_v, four.hparams).compile().as_text())
    ts, m = epochs(four, ts0, 2)
    gathered = [tuple(int(d) for d in s.split(",") if d) for s in re.findall(r"= \w+\[([\d,]*)\][^ ]* all-gather\(", hlo)]
    # the shapes all-reduced (tuples included), each as sorted dims: every parameter's gradient must be one
    reduced = {tuple(sorted(int(d) for d in dims.split(",") if d))
               for res in re.findall(r"= (\([^=]*?\)|\w+\[[\d,]*\])\S* all-reduce\(", hlo)
               for dims in re.findall(r"\w+\[([\d,]*)\]", res)}
    params = jax.tree.leaves((ts0.actor_params, ts0.critic_params))
    grads_reduced = all(tuple(sorted(p.shape)) in reduced for p in params)
    return {"devices": len(jax.devices()), "state": differences(ref, ts), "metrics": differences(m_ref, m),
            "updates": int(np.asarray(tree_to_host(ts.updates))),
            "buffer_rows_per_device": shard_rows(ts.buffer.data.obs), "walkers_per_device": shard_rows(ts.env_state.obs),
            "params_replicated": bool(jax.tree.leaves(ts.actor_params)[0].sharding.is_fully_replicated),
            "all_gather_shapes": gathered, "buffer_size": CFG.buffer_size, "grads_all_reduced": grads_reduced}


def check_batched(_dir) -> dict:
    from gait_mjx.agents.ddpg.sharding import per_device_bytes

    hp = {"critic_lr": [1e-3, 3e-3]}
    one = trainer(None, hp)
    ref, m_ref = epochs(one, one.init(seed=2), 2)
    mesh = make_mesh(jax.devices(), 2)
    four = trainer(mesh, hp)
    ts, m = epochs(four, four.init(seed=2), 2)
    return {"mesh": dict(mesh.shape), "state": differences(ref, ts), "metrics": differences(m_ref, m),
            "bytes_one": per_device_bytes(one.abstract_state()), "bytes_mesh": per_device_bytes(four.abstract_state()),
            "buffer_shard": list(ts.buffer.data.obs.sharding.shard_shape(ts.buffer.data.obs.shape))}


def check_checkpoint(d) -> dict:
    from gait_mjx.training.checkpoint import Checkpointer, restore_policy

    d = pathlib.Path(d)
    two_mesh = make_mesh(jax.devices()[:2])
    two, one = trainer(two_mesh), trainer(None)
    out = {}
    ts2, _ = epochs(two, two.init(seed=4), 1)
    saved2 = tree_to_host(ts2)
    ck = Checkpointer(d / "run", keep=3)
    ck.save(1, ts2, {"epoch": 1, "includes_buffer": True})
    ckb = Checkpointer(d / "nobuf", keep=1, include_buffer=False)
    ckb.save(1, ts2, {"epoch": 1, "includes_buffer": False})
    # 2 devices -> 1: the same state, on one device; its next epoch as the 2-device one's (within tolerance)
    r1, meta = Checkpointer(d / "run").restore(one.abstract_state(), fresh_buffer=one.empty_buffer())
    out["to_one_exact"] = exact(saved2, r1)
    out["to_one_devices"] = len(jax.tree.leaves(r1.buffer.data)[0].sharding.device_set)
    params, _, _ = restore_policy(d / "run", epoch=1)  # what gait-mjx eval reads: on one device
    out["policy_exact"] = exact(params, saved2.actor_params)
    out["policy_devices"] = len(jax.tree.leaves(params)[0].sharding.device_set)
    n2, _ = two.epoch(ts2)
    n1, _ = one.epoch(r1)
    out["next_epoch"] = differences(n2, n1)
    saved1 = tree_to_host(n1)
    ck.save(2, n1, {"epoch": 2, "includes_buffer": True})
    # 1 device -> 2: restored into the 2-device layout
    r2, meta = Checkpointer(d / "run").restore(two.abstract_state(), fresh_buffer=two.empty_buffer())
    out["to_two_exact"] = exact(saved1, r2)
    out["to_two_epoch"] = int(meta["epoch"])
    out["to_two_buffer_rows_per_device"] = shard_rows(r2.buffer.data.obs)
    out["to_two_sharding_as_trainer"] = all(
        x.sharding == s for x, s in zip(jax.tree.leaves(r2), jax.tree.leaves(two.state_sharding)))
    r2n, _ = two.epoch(r2)
    n1n, _ = one.epoch(n1)
    out["after_round_trip"] = differences(n1n, r2n)
    # a checkpoint without the buffer: the fresh one is laid out as the trainer's
    rb, _ = Checkpointer(d / "nobuf", include_buffer=False).restore(two.abstract_state(), fresh_buffer=two.empty_buffer())
    out["no_buffer_size"] = int(np.asarray(tree_to_host(rb.buffer.size)))
    out["no_buffer_rows_per_device"] = shard_rows(rb.buffer.data.obs)
    ck.close()
    ckb.close()
    return out


def check_cli(d) -> dict:
    """One-line errors naming --devices, before anything is built or written."""
    import contextlib
    import io

    from gait_mjx.cli import main as cli_main

    out = {}
    for name, extra in (("too_many", ["--devices", "5"]), ("indivisible", ["--devices", "4", "--set", "ddpg.num_envs=6"]),
                        ("default_indivisible", ["--set", "ddpg.num_envs=6"]), ("zero", ["--devices", "0"])):
        run = pathlib.Path(d) / name
        err = io.StringIO()
        with contextlib.redirect_stderr(err):
            rc = cli_main(["train", "--config", "cpu", "--subjects", "2014001", "--run-dir", str(run), "--no-progress", *extra])
        out[name] = {"rc": rc, "stderr": err.getvalue(), "written": run.exists()}
    return out


WALKER_SMALL = ["--set", "ddpg.num_envs=4", "--set", "ddpg.steps_per_epoch=10", "--set", "ddpg.learning_starts=40",
                "--set", "ddpg.batch_size=32", "--set", "ddpg.buffer_size=2000", "--set", "run.checkpoint_every_epochs=2",
                "--set", "ddpg.actor_hidden=32", "--set", "ddpg.critic_hidden=32"]


def check_cli_resume(d) -> dict:
    """The walker through ``gait-mjx train``: 2 devices (with the in-training quality probe), resumed on 1, then on 2."""
    from gait_mjx.cli import main as cli_main
    from gait_mjx.training.checkpoint import Checkpointer

    run = pathlib.Path(d) / "run"
    out = {"rc": [], "num_devices": [], "mesh": []}

    def leg(args):
        out["rc"].append(cli_main(args))
        ck = Checkpointer(run)
        meta = ck.read_meta()
        ck.close()
        out["num_devices"].append(meta.get("num_devices"))
        out["mesh"].append(meta.get("mesh"))

    leg(["train", "--config", "cpu", "--subjects", "2014001", "--run-dir", str(run), "--no-progress", *WALKER_SMALL,
         "--set", "run.eval_every_epochs=4", "--set", "run.total_env_steps=160", "--devices", "2"])
    leg(["train", "--run-dir", str(run), "--resume", "--no-progress", "--set", "run.total_env_steps=240", "--devices", "1"])
    leg(["train", "--run-dir", str(run), "--resume", "--no-progress", "--set", "run.total_env_steps=320", "--devices", "2"])
    recs = [json.loads(x) for x in (run / "metrics.jsonl").read_text().splitlines()]
    out["env_steps"] = [r["env_steps"] for r in recs]
    out["quality_keys"] = sorted({k for r in recs for k in r if k.startswith("quality/hip")})
    out["finite_losses"] = all(np.isfinite(r["critic_loss"]) for r in recs if r.get("updates", 0) > 0 and "critic_loss" in r)
    return out


def check_distributed(d) -> dict:
    """One of two processes (2 CPU devices each): a 4-device training over both, checkpointed together."""
    from gait_mjx.training.checkpoint import Checkpointer
    from gait_mjx.training.devices import initialize_distributed, select_devices

    assert initialize_distributed(True)
    devices = select_devices(None)
    t = trainer(make_mesh(devices))
    ts, m = epochs(t, t.init(seed=6), 2)
    ck = Checkpointer(pathlib.Path(d) / "run", keep=1)
    ck.save(2, ts, {"epoch": 2, "includes_buffer": True})
    ck.close()
    host = tree_to_host((ts, m))  # collectives: both processes
    out = {"process": jax.process_index(), "processes": jax.process_count(), "global_devices": len(devices),
           "local_devices": len(jax.local_devices())}
    if jax.process_index() == 0:
        np.savez(pathlib.Path(d) / "distributed_state.npz", *jax.tree.leaves(host))
    return out


def main() -> None:
    check, d = sys.argv[1], sys.argv[2]
    res = {"epoch": check_epoch, "batched": check_batched, "checkpoint": check_checkpoint, "cli": check_cli,
           "cli_resume": check_cli_resume, "distributed": check_distributed}[check](d)
    print("RESULT " + json.dumps(res))


if __name__ == "__main__":
    main()
