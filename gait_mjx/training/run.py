"""The walker's trainer, built from a TrainConfig, and the trained policy read back from a run folder.

    trainer = make_trainer(cfg, subjects)                  # DDPGTrainer over WalkerEnv
    policy = load_trained_policy("runs/default")           # TrainedPolicy (the evaluation's entry point)
    action = policy.act(obs)                               # deterministic, normalised, jit-able, batched
"""

from __future__ import annotations

import dataclasses
import json
import pathlib
from typing import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from gait_mjx.agents.ddpg.networks import make_inference_fn, make_networks
from gait_mjx.agents.ddpg.train import DDPGTrainer
from gait_mjx.config import load_config
from gait_mjx.data.reference import SubjectReference, load_references
from gait_mjx.training.config import TrainConfig

def make_env(cfg: TrainConfig, subjects: Sequence[SubjectReference], compiler: Callable | None = None):
    """The training env (``compiler``: see ``WalkerEnv``; ``gait_mjx.training.precompile`` gives one)."""
    from gait_mjx.envs.walker_env import WalkerEnv

    return WalkerEnv(cfg.env, list(subjects), tuple(cfg.run.mass_scales), compiler=compiler)


def tracking_fn(env) -> Callable:
    """Batched State -> [num_envs] hip/knee tracking error per step: RMS over the 4 joints (rad)."""
    from gait_mjx.envs.walker_env import walker_signals

    idx = jnp.asarray(env.layout.tracked_ref)  # hip_r, knee_r, hip_l, knee_l in JOINTS order

    def fn(state):
        sig = jax.vmap(lambda s: walker_signals(env, s))(state)
        return jnp.sqrt(jnp.mean(jnp.square(sig["q"][:, idx] - sig["q_ref"][:, idx]), axis=-1))

    return fn


def per_subject_randomization_fns(env, num_envs: int) -> list[Callable]:
    """One randomization_fn per subject: walker i of training s gets combination (s, mass scale i % M)."""
    n_scales = len(env.mass_scales)
    fns = []
    for s in range(len(env.subjects)):
        sys_v, in_axes = env.slot_sys([s * n_scales + (i % n_scales) for i in range(num_envs)])
        fns.append(lambda _sys, sv=sys_v, ax=in_axes: (sv, ax))
    return fns


def trainings_of(cfg: TrainConfig, subjects: Sequence[SubjectReference], num_trainings: int = 1) -> int:
    """How many trainings ``make_trainer`` puts in one program (the leading axis of the TrainingState)."""
    return len(subjects) if cfg.run.per_subject and len(subjects) > 1 else max(1, int(num_trainings))


def make_trainer(cfg: TrainConfig, subjects: Sequence[SubjectReference], env=None, hparams: dict | None = None,
                 num_trainings: int = 1, devices: int | None = 1, compiler: Callable | None = None) -> DDPGTrainer:
    """The walker's DDPGTrainer. ``num_trainings`` > 1: that many independent trainings of all subjects in one
    program (a sweep's members; ``hparams`` = {SWEEPABLE name: one value per training}).

    ``devices``: how many of the visible devices it spreads over (``gait_mjx.training.devices.plan_mesh``:
    trainings over groups of devices, walkers and replay within a group); None: all of them (what
    ``gait-mjx train`` does without ``--devices``); 1 (the default here): one device. ``compiler(name, lower, key)``
    compiles the env's MJX check and the first epoch (``gait_mjx.training.precompile``; default: jit's own)."""
    from gait_mjx.training.devices import plan_mesh
    from gait_mjx.training.quality import check_quality_config

    check_quality_config(cfg.run)
    n = cfg.ddpg.num_envs
    mesh = plan_mesh(devices, trainings_of(cfg, subjects, num_trainings), n, cfg.ddpg.buffer_size)
    env = make_env(cfg, subjects, compiler) if env is None else env
    if cfg.run.per_subject and len(subjects) > 1:
        fns = per_subject_randomization_fns(env, n)
    else:
        fns = env.randomization_fn(n)
        if num_trainings > 1:
            fns = [fns] * int(num_trainings)
    # everything the trainer's programs are built from besides the walkers' systems (gait_mjx.program_key)
    key = ("make_trainer", getattr(env, "program_key", None), repr(cfg), int(num_trainings),
           tuple(sorted((hparams or {}).keys())), repr(mesh))
    trainer = DDPGTrainer(env, cfg.ddpg, env.config.episode_length_steps, randomization_fns=fns, track_fn=tracking_fn(env),
                          hparams=hparams, mesh=mesh, program_key=None if key[1] is None else key)
    trainer.set_compiler(compiler)
    return trainer


@dataclasses.dataclass
class TrainedPolicy:
    """A trained deterministic actor. ``act(obs [..., observation_size]) -> action [..., action_size]`` in
    [-1, 1] with the training's observation normalisation applied; jit-able, works on batches.

    Per-subject runs (``per_subject``) hold one actor per subject: ``act`` then maps obs [T, ..., obs] with
    training t = subjects[t] on its first axis, and ``subject_act(t)`` gives subject t's actor alone."""

    config: TrainConfig
    env_config: object
    subjects: list[SubjectReference]
    observation_size: int
    action_size: int
    act: Callable[[jax.Array], jax.Array]
    per_subject: bool
    epoch: int
    env_steps: int
    run_dir: pathlib.Path
    subject_act: Callable[[int], Callable[[jax.Array], jax.Array]] | None = None


def load_trained_policy(run_dir) -> TrainedPolicy:
    from gait_mjx.training.checkpoint import restore_policy

    run_dir = pathlib.Path(run_dir)
    cfg = load_config(TrainConfig, run_dir / "config.json")
    subjects = load_references(run_dir / "reference.json")
    actor_params, stats, meta = restore_policy(run_dir)
    obs_size, act_size = int(meta["observation_size"]), int(meta["action_size"])
    nets = make_networks(obs_size, act_size, cfg.ddpg.actor_hidden, cfg.ddpg.critic_hidden, cfg.ddpg.actor_last_layer_scale)
    use_norm = cfg.ddpg.normalize_observations
    per_subject = int(meta.get("num_trainings", 1)) > 1
    make_policy = make_inference_fn(nets)

    def one(params, st, obs):
        return make_policy(params, st if use_norm else None)(obs)

    if per_subject:
        def act(obs):
            return jax.vmap(one)(actor_params, stats, obs)

        def subject_act(t: int):
            p = jax.tree.map(lambda x: x[t], actor_params)
            st = jax.tree.map(lambda x: x[t], stats)
            return lambda obs: one(p, st, obs)
    else:
        def act(obs):
            return one(actor_params, stats, obs)

        subject_act = None

    return TrainedPolicy(
        config=cfg, env_config=cfg.env, subjects=subjects, observation_size=obs_size, action_size=act_size,
        act=act, per_subject=per_subject, epoch=int(meta["epoch"]), env_steps=int(meta["env_steps"]),
        run_dir=run_dir, subject_act=subject_act,
    )
