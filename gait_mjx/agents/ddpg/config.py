"""DDPG hyperparameters, each documented where it is declared (a frozen dataclass; see gait_mjx.config)."""

from __future__ import annotations

import dataclasses

from gait_mjx.agents.ddpg.noise import NoiseConfig
from gait_mjx.config import AT_LEAST_ONE, FRACTION, NON_NEGATIVE, POSITIVE, ConfigError, between, check_tree


@dataclasses.dataclass(frozen=True)
class DDPGConfig:
    # networks (the method: 256-128 ReLU for both; the actor ends in tanh)
    actor_hidden: tuple[int, ...] = (256, 128)
    critic_hidden: tuple[int, ...] = (256, 128)
    actor_last_layer_scale: float = 1e-2  # small initial actor output: the untrained residual starts near 0
    # optimisation (the method: lr 1e-4 for both, discount 0.99, batch 128; MATLAB: gradient threshold 1)
    actor_lr: float = 1e-4
    critic_lr: float = 1e-4
    discount: float = 0.99
    tau: float = 1e-3  # Polyak rate of the target networks (MATLAB's TargetSmoothFactor default)
    batch_size: int = 128
    grad_clip_norm: float = 1.0  # global-norm clipping of each network's gradient (<= 0: off)
    reward_scale: float = 1.0  # multiplies rewards in the TD target
    # TD3 (Fujimoto et al. 2018) as options; the defaults are plain DDPG
    twin_critic: bool = False  # two Q heads; the TD target takes their min (clipped double-Q), the actor uses Q1
    policy_noise: float = 0.0  # target policy smoothing: std of N(0, s) added to mu'(s') (TD3: 0.2); 0 = off
    noise_clip: float = 0.5  # ... that noise clipped to [-c, c] before the action is clipped to [-1, 1]
    policy_delay: int = 1  # actor and target updates every this many critic updates (TD3: 2)
    # data
    buffer_size: int = 1_000_000  # replay capacity in transitions (the method: 1e6)
    num_envs: int = 64  # walkers stepped in parallel
    steps_per_epoch: int = 100  # agent steps of all walkers per jitted epoch (one host round trip)
    updates_per_step: int = 1  # K gradient updates (critic + actor + targets) per agent step of all walkers
    learning_starts: int = 1_000  # no updates before the buffer holds this many transitions (>= batch_size)
    normalize_observations: bool = True  # running mean/var of observations, shared by actor and critic
    noise: NoiseConfig = dataclasses.field(default_factory=NoiseConfig)
    # stopping rule (the method: mean return over 100 consecutive episodes above a threshold)
    return_window: int = 100  # at least this many of the last completed episodes; see episode_window
    seed: int = 0

    # ranges of the numeric fields for validate() (gait_mjx.config.check_tree, which also requires every
    # number, new fields included, to be finite); "noise.x" reaches into NoiseConfig
    RANGES = {
        "actor_hidden": AT_LEAST_ONE, "critic_hidden": AT_LEAST_ONE, "actor_last_layer_scale": POSITIVE,
        "actor_lr": POSITIVE, "critic_lr": POSITIVE, "discount": FRACTION, "tau": between(0, 1, lo_open=True),
        "batch_size": AT_LEAST_ONE, "reward_scale": POSITIVE, "buffer_size": AT_LEAST_ONE, "num_envs": AT_LEAST_ONE,
        "steps_per_epoch": AT_LEAST_ONE, "updates_per_step": NON_NEGATIVE, "learning_starts": NON_NEGATIVE,
        "return_window": AT_LEAST_ONE, "seed": NON_NEGATIVE,
        "policy_noise": NON_NEGATIVE, "noise_clip": NON_NEGATIVE, "policy_delay": AT_LEAST_ONE,
        "noise.sigma": NON_NEGATIVE, "noise.theta": NON_NEGATIVE, "noise.dt": POSITIVE,
        "noise.sigma_decay": between(0, 1, hi_open=True), "noise.sigma_min": NON_NEGATIVE,
    }

    def validate(self, where: str = "ddpg") -> "DDPGConfig":
        """ConfigError naming ``<where>.<field>`` of a non-finite or out-of-range number; returns self."""
        check_tree(self, where, ConfigError)
        return self

    @property
    def episode_window(self) -> int:
        """Completed episodes averaged for the logged return and the stopping rule: the last
        ``max(return_window, num_envs)``, at least one per walker.

        With one walker (the method), the last 100 episodes are 100 consecutive attempts. With thousands
        of walkers started together, the walkers that never fell truncate together every episode length,
        so the last 100 completions are 100 of that cohort right after such a step and only falls
        between them: on the gpu config the last-100 mean swung between -222 and +266 from one epoch to
        the next while the mean reward per step hardly moved
        (experiments/results/train_gpu_nvidia-h100-80gb-hbm3.json). About one episode per walker spans
        a whole episode length and weighs every walker alike."""
        return max(int(self.return_window), int(self.num_envs))
