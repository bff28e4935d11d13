"""Thousands of walkers on one GPU: the method's networks, batched data collection.

4096 walkers over the 5 default subjects (x3 link-mass scales, +-5 %), 50 agent steps per epoch
(204,800 transitions), replay of 2e6 transitions (~0.6 GB float32 with obs 34 + next obs 34), mini-batches of
4096 and 8 updates per agent step of all walkers (1 update per 512 transitions). The ratio by measurement
(experiments/profile_epoch.py on one H100, experiments/results/train_gpu_nvidia-h100-80gb-hbm3.json): an
agent step of the 4096 walkers costs 5.2 ms of collection (4.2 of it the env) and 0.225 ms per gradient
update, so K=8 adds a third to the step (7.7 ms: 529 k env steps/s, 1.03 k updates/s; `gait-mjx train`
measured 538 k and 1.05 k); other K were not yet compared for learning speed per second. Larger
learning rates than the paper's (3e-4 / 1e-3) go with the larger batches; the stopping rule is the paper's threshold (mean return > 250) over the last 4096 episodes
(DDPGConfig.episode_window: one per walker); max_episodes is raised since 10,000 episodes over all walkers
would stop after ~2.5 episodes per walker. Discount 0.95 as in the cpu config (docs/training.md). On the rig the
return rule is met within ~20 epochs (PD + feedforward walks well before any training), so the config as it
stands stops there; a 3-minute run on one H100 (``--set run.stop_return=none`` and quality targets below PD +
feedforward's) reached 0.0022 / 0.0017 rad in `gait-mjx eval`, the cpu config's result
(experiments/results/eval_gpu_h100_rig/report.md; an H200 run before the sensing delay and the 120 N*m hips:
0.0055 / 0.0050, experiments/results/eval_gpu_h200_final/report.md).

Measured on one H200 (experiments/results/train_gpu_nvidia-h200.json): 526 k env steps/s, 1027 updates/s;
the rule was not reached in 15 min (444 M env steps; the statistic peaked at 181) because two of the five
subjects' walkers walk backwards (docs/training.md, "Measured").

Quality inside training (gait_mjx/training/quality.py): every 24 epochs (~9 s of training at 0.39 s per epoch
on one H100/H200) the deterministic evaluation of the 5 subjects at nominal mass, the per-cycle hip / knee
RMSE of ``gait-mjx eval``; one evaluation is one jitted rollout of ~1700 sequential control steps, ~5 s on
an H100 (``quality/eval_s``), so every 12 epochs halved the training rate. The run stops at 0.008 / 0.008
rad with no fall (what the cpu config's policy reached before the sensing delay and the new ILC; PD +
feedforward is at 0.0022 / 0.0017 now, so this stop, like the method's 0.028 / 0.035, is met at the first
check: ``experiments/time_to_quality.py RUN_DIR`` reads the time to either from the log).

TD3's critic (two Q heads, target smoothing 0.2 clipped at 0.5, actor every 2nd update) and exploration
sigma 0.1, as the cpu config (docs/training.md); this combination with the feedforward env has not been
run on a GPU yet.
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
            tau=5e-3, batch_size=4096, grad_clip_norm=1.0, buffer_size=2_000_000,
            num_envs=4096, steps_per_epoch=50, updates_per_step=8, learning_starts=100_000,
            normalize_observations=True, noise=NoiseConfig(kind="gaussian", sigma=0.1),
            return_window=100,
            twin_critic=True, policy_delay=2, policy_noise=0.2, noise_clip=0.5,  # TD3's critic (docs/training.md)
        ),
        run=RunConfig(mass_scales=(0.95, 1.0, 1.05), max_episodes=1_000_000, stop_return=250.0,
                      total_env_steps=200_000_000, checkpoint_every_epochs=50, checkpoint_buffer=False,
                      eval_every_epochs=24, stop_hip_rmse_rad=0.008, stop_knee_rmse_rad=0.008),
    )
