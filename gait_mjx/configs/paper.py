"""The method's DDPG as published (Sci. Rep. 2026; MATLAB RL Toolbox), on our walker.

Actor and critic 256-128 ReLU, learning rate 1e-4 for both, discount 0.99, replay 1e6, mini-batch 128,
OU exploration (MATLAB's defaults: mean attraction 0.15, sigma 0.3 per agent step), target smoothing 1e-3
and gradient threshold 1 (MATLAB's defaults, as in its biped example), one gradient update per
transition as MATLAB's single env does (here 5 walkers, one per default subject, and 5 updates per agent
step: a single walker would only ever see the first subject), up to 10,000 episodes, stop when the mean return over 100
consecutive episodes exceeds 250. Threshold: our Eq. 27 reward is scaled so that a 10 s episode of a
walker that stays up at the right speed collects about 390 (gait_mjx/envs/rewards.py); 250 needs most
episodes to last most of the 10 s (the method's own threshold, kept since our scale is comparable).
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
            actor_hidden=(256, 128), critic_hidden=(256, 128), actor_lr=1e-4, critic_lr=1e-4, discount=0.99,
            tau=1e-3, batch_size=128, grad_clip_norm=1.0, buffer_size=1_000_000,
            num_envs=5, steps_per_epoch=200, updates_per_step=5, learning_starts=128,
            normalize_observations=False, noise=NoiseConfig(kind="ou", sigma=0.3, theta=0.15, dt=1.0),
            return_window=100,
        ),
        run=RunConfig(max_episodes=10_000, stop_return=250.0, total_env_steps=0, checkpoint_every_epochs=50,
                      checkpoint_buffer=True),
    )
