"""The default of ``make train`` without a GPU: finishes within 15 minutes on 2 CPU cores.

32 walkers over the 5 default subjects, 100 agent steps per epoch, replay 3e5, mini-batch 256, two updates
per agent step of all walkers (1 per 16 transitions; experiments/bench_train.py on the shared 2 cores: K=1
3.2 k env steps/s + 100 updates/s, K=2 2.5 k + 154, K=4 1.6 k + 198: ~3.4 ms per update against ~6.5 ms of
collection per agent step, so K=2 splits the step about evenly;
experiments/results/bench_train_cpu_cpu.json), the method's networks; larger learning rates
(3e-4 / 1e-3) and tau 5e-3 than the paper's so that learning shows within the budget. A budget of 1e6 env
steps (~10 minutes of loop after ~2.7 of setup on 2 free cores with the feedforward's 24 harmonics, 2026-12-24;
~6.3 after ~2.4 at 8) and a 12-minute wall cap on the whole
loop, compilation included, as a guard on a loaded machine (a capped run leaves a checkpoint; `make train`
continues it). TD3's critic (two Q heads, target smoothing 0.2 clipped at 0.5, actor every 2nd update) and
exploration sigma 0.1: with the plain DDPG critic the actor saturated and the residual made the knee worse
than PD (docs/training.md, "Learning per second"). The walkers are spread over the link-mass scales 0.95, 1,
1.05 of each subject (as the gpu config's): trained at the nominal mass only, the policy's worst hip RMSE
under +-5 % mass rose by 33 % (docs/training.md). Discount 0.95 (a horizon of ~0.2 s at 100 Hz) instead of the
method's 0.99: with 0.99 the critic had not converged in this budget (mean Q still rising, 12.7 against ~30) and
the actor's residual lowered its own return below the zero residual's (331 against 372 per 10 s episode,
experiments/policy_returns.py); with 0.95 the policy tracks as PD + feedforward does (knee 61 % below PD in
two seeds, 58-59 % before; docs/training.md).
"""

import dataclasses

from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.agents.ddpg.noise import NoiseConfig
from gait_mjx.training.config import RunConfig, TrainConfig, default_train_config


def config() -> TrainConfig:
    base = default_train_config()
    return dataclasses.replace(
        base,
        ddpg=DDPGConfig(
            actor_hidden=(256, 128), critic_hidden=(256, 128), actor_lr=3e-4, critic_lr=1e-3, discount=0.95,
            tau=5e-3, batch_size=256, grad_clip_norm=1.0, buffer_size=300_000,
            num_envs=32, steps_per_epoch=100, updates_per_step=2, learning_starts=5_000,
            normalize_observations=True, noise=NoiseConfig(kind="gaussian", sigma=0.1),
            return_window=100,
            twin_critic=True, policy_delay=2, policy_noise=0.2, noise_clip=0.5,  # TD3's critic (docs/training.md)
        ),
        run=RunConfig(mass_scales=(0.95, 1.0, 1.05), total_env_steps=1_000_000, max_episodes=0, stop_return=None,
                      minutes=12.0, checkpoint_every_epochs=50, keep_checkpoints=2, checkpoint_buffer=True),
    )
