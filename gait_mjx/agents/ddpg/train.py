"""DDPG training over many parallel walkers of any brax ``Env``: one jitted epoch per host round trip.

    trainer = DDPGTrainer(env, cfg, episode_length=1000, randomization_fns=env.randomization_fn(cfg.num_envs))
    ts = trainer.init()                      # TrainingState (a pytree; leading axis per training if several)
    for _ in range(epochs):
        ts, metrics = trainer.epoch(ts)      # lax.scan over cfg.steps_per_epoch agent steps, donated state
    act = trainer.policy(ts)                 # deterministic actor, obs -> action in [-1, 1]

One agent step of all walkers: reset the walkers whose episode ended last step (fresh keys) -> actor + noise
(per dimension) -> env step -> insert the transitions (with the real last observation of an episode, the
termination flag apart from truncation) -> K gradient updates (critic, actor, Polyak targets) once the buffer holds
``learning_starts`` transitions.

A list of randomization functions (e.g. one per subject, each laying out that subject's systems over the
walkers) gives independent trainings vmapped in one program (``--per-subject``): every leaf of the
TrainingState then has a leading training axis.

With ``mesh=sharding.make_mesh(devices, num_trainings)`` the same epoch runs over several devices: walkers and
the replay buffer split over the mesh's data axis, trainings over its train axis, parameters replicated,
gradients averaged across devices; the sharded epoch equals the one-device epoch up to the order of float sums
(``gait_mjx.agents.ddpg.sharding``).

The env's ``sys`` is passed to the jitted functions as an argument (not baked in as a constant), so it can
differ per training; the walkers' batching, episode limit and auto-reset are ``gait_mjx.agents.ddpg.batched_env``'s.
"""

from __future__ import annotations

import time
from typing import Any, Callable, Sequence

import jax
import jax.numpy as jnp
import optax

from gait_mjx.agents.ddpg import losses, noise, replay, sharding
from gait_mjx.agents.ddpg.batched_env import BatchedEnv
from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.agents.ddpg.networks import DDPGNetworks, init_stats, make_inference_fn, make_networks, update_stats
from gait_mjx.agents.ddpg.train_state import (
    TrainingState,
    init_episode_stats,
    last_episodes_mean,
    record_episodes,
)

def _axes(in_axes):
    return jax.tree.flatten(in_axes, is_leaf=lambda x: x is None)[0]


def _optimizer(lr: float, clip: float) -> optax.GradientTransformation:
    parts = [optax.clip_by_global_norm(clip)] if clip and clip > 0 else []
    return optax.chain(*parts, optax.adam(lr))


def _check_config(cfg: DDPGConfig) -> None:
    def need(cond, msg):
        if not cond:
            raise ValueError(f"ddpg config: {msg}")

    need(cfg.num_envs >= 1, f"num_envs must be >= 1, got {cfg.num_envs}")
    need(cfg.batch_size >= 1, f"batch_size must be >= 1, got {cfg.batch_size}")
    need(cfg.buffer_size >= cfg.num_envs, f"buffer_size ({cfg.buffer_size}) must hold one step of all walkers (num_envs={cfg.num_envs})")
    need(cfg.steps_per_epoch >= 1, f"steps_per_epoch must be >= 1, got {cfg.steps_per_epoch}")
    need(cfg.updates_per_step >= 0, f"updates_per_step must be >= 0, got {cfg.updates_per_step}")
    need(0.0 < cfg.tau <= 1.0, f"tau must be in (0, 1], got {cfg.tau}")
    need(0.0 <= cfg.discount <= 1.0, f"discount must be in [0, 1], got {cfg.discount}")
    need(cfg.return_window >= 1, f"return_window must be >= 1, got {cfg.return_window}")
    need(cfg.noise.kind in ("ou", "gaussian", "none"), f"noise.kind must be 'ou', 'gaussian' or 'none', got {cfg.noise.kind!r}")
    need(cfg.policy_noise >= 0.0, f"policy_noise must be >= 0, got {cfg.policy_noise}")
    need(cfg.noise_clip >= 0.0, f"noise_clip must be >= 0, got {cfg.noise_clip}")
    need(cfg.policy_delay >= 1, f"policy_delay must be >= 1, got {cfg.policy_delay}")


# Scalar hyper-parameters that may be traced per training (a sweep, ``hparams=``): they change no shape.
SWEEPABLE = ("actor_lr", "critic_lr", "discount", "tau", "reward_scale", "policy_noise", "noise_clip", "noise.sigma")


def config_value(cfg: DDPGConfig, name: str) -> float:
    """The value of a SWEEPABLE name (dotted for nested) in ``cfg``."""
    obj = cfg
    for part in name.split("."):
        obj = getattr(obj, part)
    return float(obj)


def gradient_update_fn(loss_fn: Callable, optimizer: optax.GradientTransformation) -> Callable:
    """The grad-update-apply sequence of ``loss_fn(params, *args) -> (loss, info)``, written once (brax's
    ``gradient_update_fn``): ``update(params, opt_state, *args, lr=None) -> (params, opt_state, info, grad norm)``.
    ``lr``: a traced learning rate multiplying the updates (the optimiser then has a unit rate)."""
    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def update(params, opt_state, *args, lr=None) -> tuple[Any, Any, dict, jax.Array]:
        (_, info), grad = grad_fn(params, *args)
        upd, opt_state = optimizer.update(grad, opt_state, params)
        if lr is not None:
            upd = jax.tree.map(lambda u: u * lr, upd)
        return optax.apply_updates(params, upd), opt_state, info, optax.global_norm(grad)

    return update


class DDPGTrainer:
    """Builds the jitted ``init`` and ``epoch`` of DDPG for one env (or one per independent training)."""

    def __init__(self, env, cfg: DDPGConfig, episode_length: int,
                 randomization_fns: Sequence[Callable | None] | Callable | None = None, action_repeat: int = 1,
                 track_fn: Callable[[Any], jax.Array] | None = None, hparams: dict[str, Sequence[float]] | None = None,
                 mesh: jax.sharding.Mesh | None = None, program_key: Any = None):
        """``randomization_fns``: None or one brax randomization_fn (one training), or a list of them: one
        independent training per entry, vmapped (each fn gives that training's (sys_v, in_axes); the
        in_axes and tree structure must agree).

        ``hparams``: {SWEEPABLE name: one value per training}: those hyper-parameters become traced
        per-training values (a sweep in one program); the others stay the config's constants.

        ``mesh``: a (train, data) ``jax.sharding.Mesh`` (``sharding.make_mesh``) of several devices: the state is
        laid out over it (``sharding.state_specs``) and the same epoch runs partitioned, with every walker count
        global (``cfg.num_envs`` walkers in all, split over the data axis). None or a one-device mesh: one
        device, the program of a single-device run (the mesh's device, else the first).

        ``program_key``: a hashable name of everything the builder made this trainer from besides the env's
        systems (``gait_mjx.program_key``; ``gait_mjx.training.run.make_trainer`` gives one): with it,
        ``epoch_key`` names the epoch's program without lowering it; None: it has no key."""
        _check_config(cfg)
        self._program_key = program_key
        hparams = dict(hparams or {})
        for k in hparams:
            if k not in SWEEPABLE:
                raise ValueError(f"hparams: {k!r} cannot be traced per training; sweepable: {', '.join(SWEEPABLE)}")
        if randomization_fns is None or callable(randomization_fns):
            fns = [randomization_fns]
            self.batched = False
        else:
            fns = list(randomization_fns)
            if not fns:
                raise ValueError("randomization_fns: an empty list (one entry per training)")
            self.batched = len(fns) > 1
        if hparams:
            n = {len(v) for v in hparams.values()}
            if len(n) != 1 or (len(fns) > 1 and n != {len(fns)}):
                raise ValueError(f"hparams: one value per training for every key, got lengths {sorted(n)} for {len(fns)} training(s)")
            if len(fns) == 1:
                fns = fns * n.pop()
            self.batched = len(fns) > 1
        self.swept = tuple(sorted(hparams))
        self.hparams = {k: jnp.asarray(v, jnp.float32) for k, v in hparams.items()}
        if not self.batched:  # one training: scalars
            self.hparams = {k: v[0] for k, v in self.hparams.items()}
        self.cfg = cfg
        self.env = env  # the unbatched env every training steps (its walkers' systems swapped in per training)
        self.num_trainings = len(fns)
        self.track_fn = track_fn  # batched env State -> [num_envs] tracking error per step (shown, not learned)
        benvs = [BatchedEnv(env, cfg.num_envs, episode_length, action_repeat, f) for f in fns]
        self.benv = benvs[0]  # traced with each training's sys swapped in
        if self.batched:
            s0 = jax.tree.structure(benvs[0].sys_v)
            for i, b in enumerate(benvs[1:], 1):
                if jax.tree.structure(b.sys_v) != s0 or _axes(b.in_axes) != _axes(benvs[0].in_axes):
                    raise ValueError(f"training {i}'s system differs in structure from training 0's; "
                                     "independent trainings need systems of one shape")
            self.sys_v = jax.tree.map(lambda *xs: jnp.stack(xs), *[b.sys_v for b in benvs])
        else:
            self.sys_v = benvs[0].sys_v
        # Everything the jitted epoch takes lives committed on one device: the systems are copied there
        # once (not on every call), and ``epoch`` places the state there, since an uncommitted state
        # (init's output, a fresh buffer) and a committed one (the epoch's own output) would be two cache
        # keys: the second epoch would compile again.
        self.mesh = mesh if mesh is not None and mesh.devices.size > 1 else None
        # one device of this process's (the mesh's first it holds): where host-side helpers run (the quality probe)
        self.device = (next(d for d in mesh.devices.flat if d.process_index == jax.process_index())
                       if mesh is not None else jax.devices()[0])
        self.num_devices = 1 if self.mesh is None else int(self.mesh.devices.size)
        if self.mesh is not None:
            bad = sharding.layout_problems(self.mesh, cfg.num_envs, cfg.buffer_size)
            if bad:
                d = sharding.data_size(self.mesh)
                raise ValueError(f"sharding: {', '.join(f'{k}={v}' for k, v in bad)} not divisible by the data axis "
                                 f"of {d} devices (a multiple of {d} is needed)")
        in_axes = self.benv.in_axes
        if self.mesh is None:
            self.sys_v = jax.device_put(self.sys_v, self.device)
        else:
            self.sys_sharding = sharding.named(self.mesh, sharding.sys_specs(self.sys_v, in_axes, self.batched))
            self.sys_v = jax.device_put(self.sys_v, self.sys_sharding)
        obs_size = env.observation_size
        if not isinstance(obs_size, int):
            raise ValueError(f"DDPG needs a flat observation vector; the env's observation_size is {obs_size!r}")
        self.observation_size = int(obs_size)
        self.action_size = int(env.action_size)
        self.networks: DDPGNetworks = make_networks(
            self.observation_size, self.action_size, cfg.actor_hidden, cfg.critic_hidden, cfg.actor_last_layer_scale,
            twin_critic=cfg.twin_critic,
        )
        # a traced learning rate multiplies the updates of a unit-rate Adam (the same optimiser state)
        self.actor_opt = _optimizer(1.0 if "actor_lr" in self.swept else cfg.actor_lr, cfg.grad_clip_norm)
        self.critic_opt = _optimizer(1.0 if "critic_lr" in self.swept else cfg.critic_lr, cfg.grad_clip_norm)
        self.ring = cfg.episode_window + cfg.num_envs  # the newest episode_window survive one step
        self._batch_sharding = None if self.mesh is None else sharding.batch_sharding(self.mesh, cfg.batch_size)
        init_fn, epoch_fn = self._init_one, self._epoch_one
        if self.batched:  # on a mesh the training axis is split over its "train" axis
            vmap = jax.vmap if self.mesh is None else (lambda f: jax.vmap(f, spmd_axis_name=sharding.TRAIN))
            init_fn, epoch_fn = vmap(init_fn), vmap(epoch_fn)
        self._epoch_compiled = None  # compile_epoch's executable of self._epoch, once built
        self._compiler = None  # set_compiler's
        if self.mesh is None:
            self.hparams = jax.device_put(self.hparams, self.device)
            self._init = jax.jit(init_fn)
            self._epoch = jax.jit(epoch_fn, donate_argnums=(0,))
        else:
            lead = (sharding.TRAIN,) if self.batched else ()
            self.hparams = jax.device_put(self.hparams, jax.sharding.NamedSharding(self.mesh, jax.sharding.PartitionSpec(*lead)))
            key = jax.random.PRNGKey(0)
            abstract = jax.eval_shape(init_fn, jax.random.split(key, self.num_trainings) if self.batched else key, self.sys_v)
            self.state_sharding = sharding.named(self.mesh, sharding.state_specs(abstract, self.batched))
            replicated = jax.sharding.NamedSharding(self.mesh, jax.sharding.PartitionSpec())  # metrics: readable by every host
            self._init = jax.jit(init_fn, out_shardings=self.state_sharding)
            self._epoch = jax.jit(epoch_fn, out_shardings=(self.state_sharding, replicated), donate_argnums=(0,))

    # --- public -------------------------------------------------------------------------------------------

    def init(self, seed: int | None = None, seeds: Sequence[int] | None = None) -> TrainingState:
        """``seeds``: one seed per training (training t starts as a single run with seed seeds[t] would);
        else the trainings' keys are split from ``seed`` (default cfg.seed)."""
        if seeds is not None:
            if len(seeds) != self.num_trainings:
                raise ValueError(f"init: {len(seeds)} seeds for {self.num_trainings} trainings")
            keys = [jax.random.PRNGKey(int(s)) for s in seeds]
            return self._init(jnp.stack(keys) if self.batched else keys[0], self.sys_v)
        key = jax.random.PRNGKey(self.cfg.seed if seed is None else seed)
        if self.batched:
            key = jax.random.split(key, self.num_trainings)
        return self._init(key, self.sys_v)

    def place(self, ts: TrainingState) -> TrainingState:
        """``ts`` committed to the trainer's device, or laid out over its mesh (a no-op for a state already there)."""
        return jax.device_put(ts, self.device if self.mesh is None else self.state_sharding)

    def empty_buffer(self):
        """A zero replay buffer of this trainer's shapes, placed as the state's (for a checkpoint saved without one)."""
        abstract = self.abstract_state().buffer
        zeros = lambda a: jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), a)  # noqa: E731
        if self.mesh is None:
            return jax.device_put(zeros(abstract), self.device)
        return jax.jit(lambda: zeros(abstract), out_shardings=self.state_sharding.buffer)()

    def lower_epoch(self, ts: TrainingState | None = None):
        """The training epoch's program lowered for ``ts`` (default: the state's shapes, placed as ``epoch``
        places a state, so the program is the one ``epoch`` runs): ``jax.stages.Lowered``."""
        if ts is None:
            abstract = self.abstract_state()
            placed = (jax.tree.map(lambda _: jax.sharding.SingleDeviceSharding(self.device), abstract)
                      if self.mesh is None else self.state_sharding)
            ts = jax.tree.map(lambda a, s: jax.ShapeDtypeStruct(a.shape, a.dtype, sharding=s), abstract, placed)
        else:
            ts = self.place(ts)
        return self._epoch.lower(ts, self.sys_v, self.hparams)

    def epoch_key(self):
        """The epoch program's ``gait_mjx.program_key`` (the builder's ``program_key`` and the arguments' types),
        or None for a trainer built without one."""
        if self._program_key is None:
            return None
        from gait_mjx.program_key import program_key

        return program_key(("DDPGTrainer.epoch", self._program_key), self.abstract_state(), self.sys_v, self.hparams)

    def compile_epoch(self, compiler: Callable | None = None) -> float:
        """Compile the training epoch ahead of time (from the state's shapes, before ``init``; safe in a
        thread beside other work: XLA compiles without the GIL); ``epoch`` then runs that executable.
        ``compiler(name, lower, key) -> compiled`` (default: ``lower().compile()``) may hand over one compiled
        elsewhere (``key``: ``epoch_key``; ``lower``: ``lower_epoch``, called only if needed). Returns the seconds it took."""
        t = time.monotonic()
        if compiler is None:
            self._epoch_compiled = self.lower_epoch().compile()
        else:
            self._epoch_compiled = compiler("epoch", self.lower_epoch, self.epoch_key())
        return time.monotonic() - t

    def set_compiler(self, compiler: Callable | None) -> None:
        """The first ``epoch`` compiles through ``compiler("epoch", lower, key)`` (``compile_epoch``) instead of
        jit's own compile (``gait_mjx.training.precompile`` hands over the epoch it compiled meanwhile)."""
        self._compiler = compiler

    def epoch(self, ts: TrainingState) -> tuple[TrainingState, dict]:
        if self._epoch_compiled is None and self._compiler is not None:
            self.compile_epoch(self._compiler)
        run = self._epoch_compiled if self._epoch_compiled is not None else self._epoch
        return run(self.place(ts), self.sys_v, self.hparams)

    def abstract_state(self) -> TrainingState:
        """Shapes and dtypes of the TrainingState (for restoring a checkpoint without building one)."""
        key = jax.random.PRNGKey(0)
        if self.batched:
            key = jax.random.split(key, self.num_trainings)
        return jax.eval_shape(self._init, key, self.sys_v)

    def policy(self, ts: TrainingState) -> Callable[[jax.Array], jax.Array]:
        """The deterministic actor of ``ts`` (jitted; ``networks.make_inference_fn``)."""
        return jax.jit(make_inference_fn(self.networks)(ts.actor_params, self._norm(ts)))

    def env_steps(self, ts: TrainingState) -> int:
        """Environment steps of all walkers (per training)."""
        step = sharding.to_host(ts.step)
        step = int(step.flat[0]) if hasattr(step, "flat") else int(step)
        return step * self.cfg.num_envs * self.benv.action_repeat

    # --- traced -------------------------------------------------------------------------------------------

    def _init_one(self, key, sys_v) -> TrainingState:
        cfg = self.cfg
        k_actor, k_critic, k_env, k_run = jax.random.split(key, 4)
        actor_params = self.networks.actor_init(k_actor)
        critic_params = self.networks.critic_init(k_critic)
        # A placeholder state marked done: the first agent step resets every walker, so the reset is
        # compiled once (inside the epoch) instead of twice.
        shapes = jax.eval_shape(self.benv.reset, sys_v, k_env)
        env_state = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype), shapes)
        env_state = env_state.replace(done=jnp.ones_like(env_state.done))
        obs0 = env_state.obs[0]
        example = replay.Transition(
            obs=obs0, action=jnp.zeros((self.action_size,), jnp.float32), reward=jnp.zeros((), jnp.float32),
            next_obs=obs0, terminal=jnp.zeros((), jnp.float32),
        )
        return TrainingState(
            actor_params=actor_params,
            critic_params=critic_params,
            target_actor_params=actor_params,
            target_critic_params=critic_params,
            actor_opt_state=self.actor_opt.init(actor_params),
            critic_opt_state=self.critic_opt.init(critic_params),
            normalizer=init_stats(self.observation_size),
            buffer=replay.init(cfg.buffer_size, example),
            noise=noise.init_noise(cfg.noise, (cfg.num_envs,), self.action_size),
            env_state=env_state,
            key=k_run,
            episodes=init_episode_stats(cfg.num_envs, self.ring),
            step=jnp.zeros((), jnp.int32),
            updates=jnp.zeros((), jnp.int32),
            epoch=jnp.zeros((), jnp.int32),
        )

    def _norm(self, ts):
        return ts.normalizer if self.cfg.normalize_observations else None

    def _h(self, name: str, hp: dict):
        """A hyper-parameter: the training's traced value if swept, else the config's constant."""
        return hp[name] if name in self.swept else config_value(self.cfg, name)

    def _sigma(self, ts, hp=None):
        n = self.cfg.noise
        sigma = self._h("noise.sigma", hp or {})
        s = sigma * (1.0 - n.sigma_decay) ** ts.epoch.astype(jnp.float32)
        return jnp.maximum(s, n.sigma_min)

    # The fields of the TrainingState that gradient updates change. The update loop (and the cond that
    # skips it before learning_starts) carries only these, a few MB; the replay buffer (0.6 GB in the gpu
    # config) and the normaliser are read as loop invariants, so XLA has no reason to copy them.
    LEARNER_FIELDS = ("actor_params", "critic_params", "target_actor_params", "target_critic_params",
                       "actor_opt_state", "critic_opt_state", "updates")

    def _update_fns(self, hp: dict) -> tuple[Callable, Callable]:
        """(critic update, actor update) of one training: its losses with the hyper-parameters bound
        (``losses.make_losses``; traced values where swept), each as one ``gradient_update_fn``."""
        smoothing = self.cfg.policy_noise > 0 or "policy_noise" in self.swept
        critic_loss, actor_loss = losses.make_losses(
            self.networks, discount=self._h("discount", hp), reward_scale=self._h("reward_scale", hp),
            smoothing=smoothing, policy_noise=self._h("policy_noise", hp) if smoothing else 0.0,
            noise_clip=self._h("noise_clip", hp) if smoothing else 0.5)
        return gradient_update_fn(critic_loss, self.critic_opt), gradient_update_fn(actor_loss, self.actor_opt)

    def _update(self, learner: dict, key, buffer, norm, hp: dict) -> tuple[dict, dict]:
        """One critic update, then (every ``policy_delay`` critic updates) the actor and the Polyak targets."""
        cfg = self.cfg
        critic_update, actor_update = self._update_fns(hp)
        k_smooth = None
        if cfg.policy_noise > 0 or "policy_noise" in self.swept:  # TD3's target smoothing draws its own key
            key, k_smooth = jax.random.split(key)
        batch = replay.sample(buffer, key, cfg.batch_size)
        if self._batch_sharding is not None:  # data parallel: each device's share of the batch, gradients all-reduced
            batch = jax.lax.with_sharding_constraint(batch, self._batch_sharding)
        tau = self._h("tau", hp)
        critic_params, copt, cinfo, cnorm = critic_update(
            learner["critic_params"], learner["critic_opt_state"], norm, learner["target_actor_params"],
            learner["target_critic_params"], batch, k_smooth, lr=hp.get("critic_lr"))

        def actor_and_targets(_):
            actor_params, aopt, ainfo, anorm = actor_update(
                learner["actor_params"], learner["actor_opt_state"], norm, critic_params, batch, lr=hp.get("actor_lr"))
            return (actor_params, aopt, losses.polyak(learner["target_actor_params"], actor_params, tau),
                    losses.polyak(learner["target_critic_params"], critic_params, tau), ainfo, anorm)

        if cfg.policy_delay == 1:
            actor_params, aopt, t_actor, t_critic, ainfo, anorm = actor_and_targets(None)
        else:  # TD3's delayed actor: the traced update counter decides, no Python counter
            def keep(_):
                z = jnp.zeros((), jnp.float32)
                return (learner["actor_params"], learner["actor_opt_state"], learner["target_actor_params"],
                        learner["target_critic_params"], {"actor_loss": z, "action_abs_mean": z}, z)

            actor_params, aopt, t_actor, t_critic, ainfo, anorm = jax.lax.cond(
                learner["updates"] % cfg.policy_delay == 0, actor_and_targets, keep, None)
        learner = dict(
            actor_params=actor_params,
            critic_params=critic_params,
            actor_opt_state=aopt,
            critic_opt_state=copt,
            target_actor_params=t_actor,
            target_critic_params=t_critic,
            updates=learner["updates"] + 1,
        )
        info = {**cinfo, **ainfo, "critic_grad_norm": cnorm, "actor_grad_norm": anorm}
        return learner, info

    _UPDATE_KEYS = ("critic_loss", "q_mean", "target_mean", "actor_loss", "action_abs_mean", "critic_grad_norm", "actor_grad_norm")

    def gradient_updates(self, ts: TrainingState, key, hp: dict | None = None) -> tuple[TrainingState, dict]:
        """``updates_per_step`` gradient updates once the buffer holds ``learning_starts`` transitions (traced:
        call it inside ``jax.jit``; the epoch's own, also for profiling the updates alone)."""
        cfg = self.cfg
        hp = {} if hp is None else hp
        zeros = {k: jnp.zeros((), jnp.float32) for k in self._UPDATE_KEYS}
        if cfg.updates_per_step == 0:
            return ts, {**zeros, "updated": jnp.zeros((), jnp.float32)}
        buffer, norm = ts.buffer, self._norm(ts)
        learner = {f: getattr(ts, f) for f in self.LEARNER_FIELDS}

        def run(learner):
            step = lambda lr, k: self._update(lr, k, buffer, norm, hp)  # noqa: E731
            learner, infos = jax.lax.scan(step, learner, jax.random.split(key, cfg.updates_per_step))
            return learner, {**jax.tree.map(jnp.mean, infos), "updated": jnp.ones((), jnp.float32)}

        def skip(learner):
            return learner, {**zeros, "updated": jnp.zeros((), jnp.float32)}

        ready = ts.buffer.size >= max(cfg.learning_starts, cfg.batch_size)
        learner, info = jax.lax.cond(ready, run, skip, learner)
        return ts.replace(**learner), info

    def _agent_step(self, ts: TrainingState, sys_v, hp: dict) -> tuple[TrainingState, dict]:
        cfg = self.cfg
        key, k_noise, k_reset, k_upd = jax.random.split(ts.key, 4)
        env_state = self.benv.auto_reset(sys_v, ts.env_state, k_reset)  # walkers done last step start anew
        obs = env_state.obs
        a = self.networks.actor_apply(self._norm(ts), ts.actor_params, obs)
        noise_state, eps = noise.sample(cfg.noise, ts.noise, k_noise, self._sigma(ts, hp))
        action = jnp.clip(a + eps, -1.0, 1.0)
        ns = self.benv.step(sys_v, env_state, action)
        done = ns.done
        terminal = done * (1.0 - ns.info["truncation"])
        tr = replay.Transition(obs=obs, action=action, reward=ns.reward.astype(jnp.float32),
                               next_obs=ns.obs, terminal=terminal.astype(jnp.float32))
        track = self.track_fn(ns).astype(jnp.float32) if self.track_fn is not None else jnp.zeros_like(ns.reward)
        step_metrics = {"reward": jnp.mean(ns.reward), "tracking": jnp.mean(track),
                        "terminations": jnp.sum(terminal), "truncations": jnp.sum(ns.info["truncation"])}
        for k, v in ns.metrics.items():
            step_metrics[f"env/{k}"] = jnp.mean(v)
        ts = ts.replace(
            buffer=replay.insert(ts.buffer, tr),
            normalizer=update_stats(ts.normalizer, obs) if cfg.normalize_observations else ts.normalizer,
            episodes=record_episodes(ts.episodes, ns.reward, track, done),
            noise=noise.reset_where(cfg.noise, noise_state, done),
            env_state=ns,
            key=key,
            step=ts.step + 1,
        )
        ts, upd = self.gradient_updates(ts, k_upd, hp)
        return ts, {**step_metrics, **upd}

    def _epoch_one(self, ts: TrainingState, sys_v, hp: dict) -> tuple[TrainingState, dict]:
        ts, m = jax.lax.scan(lambda c, _: self._agent_step(c, sys_v, hp), ts, None, length=self.cfg.steps_per_epoch)
        updated = m.pop("updated")
        n_upd = jnp.sum(updated)
        out = {}
        for k, v in m.items():
            if k in self._UPDATE_KEYS:
                out[k] = jnp.where(n_upd > 0, jnp.sum(v * updated) / jnp.maximum(n_upd, 1.0), jnp.nan)
            else:
                out[k] = jnp.mean(v)
        out.update(last_episodes_mean(ts.episodes, self.cfg.episode_window))
        out["noise_sigma"] = self._sigma(ts, hp)
        out["buffer_size"] = ts.buffer.size
        ts = ts.replace(epoch=ts.epoch + 1)
        return ts, out
