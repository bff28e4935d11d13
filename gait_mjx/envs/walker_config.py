"""Options of the walker environment (frozen dataclasses; override with ``--set env.KEY=VALUE``).

``WalkerEnvConfig`` gathers the simulation (``SimOptions``), model (``WalkerModelConfig``), control
(``ControlConfig``), reward (``RewardConfig``), termination, reset and body-weight-support options that
``gait_mjx.envs.walker_env.WalkerEnv`` is built from; ``validate`` names the key of any bad value.
"""

from __future__ import annotations

import dataclasses
import math

from gait_mjx.config import AT_LEAST_ONE, FRACTION, NON_NEGATIVE, POSITIVE, check_tree
from gait_mjx.control.pd import ControlConfig
from gait_mjx.envs import rewards as R
from gait_mjx.envs.walker_model import SimOptions, WalkerModelConfig


class EnvConfigError(ValueError):
    """An env option that cannot be used (names the key and the expected value)."""


@dataclasses.dataclass(frozen=True)
class TerminationConfig:
    min_hip_height_frac: float = 0.6  # of the standing leg length
    max_trunk_pitch_rad: float = 0.8
    min_body_height_m: float = 0.1  # knees and head

    RANGES = {"min_hip_height_frac": FRACTION, "max_trunk_pitch_rad": POSITIVE, "min_body_height_m": NON_NEGATIVE}


@dataclasses.dataclass(frozen=True)
class ResetConfig:
    random_phase: bool = True
    noise_q_rad: float = 0.02
    noise_dq_radps: float = 0.1
    # "stance_foot": root velocity such that the lowest heel/toe point is at rest (kinematically consistent
    # with the reference joint rates, no impact at the first step); "speed": forward velocity = the
    # subject's speed, vertical = reference hip-height rate (feet may slide at the start).
    root_velocity: str = "stance_foot"

    RANGES = {"noise_q_rad": NON_NEGATIVE, "noise_dq_radps": NON_NEGATIVE}


@dataclasses.dataclass(frozen=True)
class SupportConfig:
    fraction: float = 0.0  # body-weight support, fraction of m*g carried at the trunk CoM; 0 = off
    # harness stiffness/damping about the trunk pitch (a torque -k*pitch - c*pitch_rate on the HAT); 0 = off
    pitch_stiffness_nm_per_rad: float = 0.0
    pitch_damping_nms_per_rad: float = 0.0
    # damper of the support's vertical guide (a force -c * v_z on root_z, c = this x body mass); 0 = off. A constant
    # unloading force leaves 1 - fraction of gravity to hold the walker down, so a push-off that a loaded walker
    # absorbs lifts an 80 %-unloaded one off the belt; the damper takes that hop's energy (gait_mjx.envs.rig)
    vertical_damping_ns_per_m_per_kg: float = 0.0

    RANGES = {"vertical_damping_ns_per_m_per_kg": NON_NEGATIVE}


@dataclasses.dataclass(frozen=True)
class TreadmillConfig:
    """The pelvis held fore-aft over a treadmill belt (free vertically), as a Lokomat-type trainer does.

    Simulated in the frame of the belt's far end: the pelvis is carried forward at the belt speed over a
    floor at rest (the same mechanics by Galilean invariance; ``gait_mjx.envs.rig``)."""

    enabled: bool = False
    belt_speed_scale: float = 1.0  # belt speed = this x the subject's walking speed
    pelvis_stiffness_n_per_m_per_kg: float = 300.0  # carriage spring, x body mass (~21 kN/m at 70 kg)
    pelvis_damping_ns_per_m_per_kg: float = 30.0  # carriage damper, x body mass (damping ratio ~0.9)


@dataclasses.dataclass(frozen=True)
class FootLifterConfig:
    """Elastic foot lifters: a one-sided dorsiflexion torque k * max(0, rest - ankle) on each ankle."""

    stiffness_nm_per_rad_per_kg: float = 0.0  # x body mass; 0 = off
    rest_angle_rad: float = 0.3  # dorsiflexion at which the strap goes slack


@dataclasses.dataclass(frozen=True)
class WalkerEnvConfig:
    sim: SimOptions = SimOptions()
    model: WalkerModelConfig = WalkerModelConfig()
    control: ControlConfig = ControlConfig()
    reward: R.RewardConfig = R.RewardConfig()
    termination: TerminationConfig = TerminationConfig()
    reset: ResetConfig = ResetConfig()
    support: SupportConfig = SupportConfig()
    treadmill: TreadmillConfig = TreadmillConfig()
    lifter: FootLifterConfig = FootLifterConfig()
    episode_length_s: float = 10.0
    min_harmonics: int = 3
    # where p_zhip / p_za take their reference heights: "model" = the walker's own hip and ankle heights
    # when it holds the reference pose with the lowest heel/toe on the floor (zero for a perfect tracker);
    # "reference" = the heights measured in the reference file (markers; 2-8 cm off the model's geometry)
    height_reference: str = "model"

    @property
    def episode_length_steps(self) -> int:
        return int(round(self.episode_length_s / self.sim.control_dt_s))

    # ranges of the numeric fields (gait_mjx.config.check_tree: every number, new ones included, must also be
    # finite; each option class may declare its own RANGES)
    RANGES = {"episode_length_s": POSITIVE, "min_harmonics": AT_LEAST_ONE}

    def validate(self) -> None:
        check_tree(self, "env", EnvConfigError)
        self.sim.validate()
        self.model.validate()
        self.control.validate()
        if self.support.pitch_stiffness_nm_per_rad < 0 or self.support.pitch_damping_nms_per_rad < 0:
            raise EnvConfigError("support.pitch_stiffness_nm_per_rad and pitch_damping_nms_per_rad must be >= 0")
        if not (0.0 <= self.support.fraction < 1.0):
            raise EnvConfigError(f"support.fraction = {self.support.fraction!r}, expected 0 <= f < 1")
        if self.episode_length_s <= 0:
            raise EnvConfigError(f"episode_length_s = {self.episode_length_s!r} must be > 0")
        if self.height_reference not in ("model", "reference"):
            raise EnvConfigError(f"height_reference = {self.height_reference!r}, expected 'model' or 'reference'")
        if self.reset.root_velocity not in ("stance_foot", "speed"):
            raise EnvConfigError(f"reset.root_velocity = {self.reset.root_velocity!r}, expected 'stance_foot' or 'speed'")
        tm, lf = self.treadmill, self.lifter
        for key, v in (("treadmill.belt_speed_scale", tm.belt_speed_scale),
                       ("treadmill.pelvis_stiffness_n_per_m_per_kg", tm.pelvis_stiffness_n_per_m_per_kg),
                       ("treadmill.pelvis_damping_ns_per_m_per_kg", tm.pelvis_damping_ns_per_m_per_kg),
                       ("lifter.stiffness_nm_per_rad_per_kg", lf.stiffness_nm_per_rad_per_kg)):
            if not (math.isfinite(float(v)) and float(v) >= 0):
                raise EnvConfigError(f"{key} = {v!r}, expected a finite value >= 0")
        if tm.enabled and tm.pelvis_stiffness_n_per_m_per_kg <= 0:
            raise EnvConfigError("treadmill.pelvis_stiffness_n_per_m_per_kg must be > 0 when treadmill.enabled (the carriage holds the pelvis)")
        if not (math.isfinite(float(lf.rest_angle_rad)) and -0.5 <= lf.rest_angle_rad <= 0.5):
            raise EnvConfigError(f"lifter.rest_angle_rad = {lf.rest_angle_rad!r}, expected -0.5..0.5 rad (the ankle's range)")
        if tm.enabled and self.reward.r_speed != 0:
            raise EnvConfigError(
                f"reward.r_speed = {self.reward.r_speed!r} rewards the pelvis speed, which the treadmill's carriage fixes; "
                "set reward.r_speed=0 with treadmill.enabled=true (or treadmill.enabled=false for the overground walker)")
        if self.reward.speed_sigma_mps <= 0:
            raise EnvConfigError(f"reward.speed_sigma_mps = {self.reward.speed_sigma_mps!r} must be > 0")
        if not (self.reward.track_sigma_rad > 0 and math.isfinite(self.reward.track_sigma_rad)):
            raise EnvConfigError(f"reward.track_sigma_rad = {self.reward.track_sigma_rad!r} must be > 0")


def default_env_config() -> WalkerEnvConfig:
    """The default env config (100 Hz control over 2 ms physics, passive ankles, no support)."""
    return WalkerEnvConfig()
