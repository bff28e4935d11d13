"""gait_mjx: motion capture -> reference gait -> MJX walker -> PD + DDPG residual -> evaluation."""

__version__ = "0.1.0"
