"""Training config: one frozen nested dataclass ``TrainConfig(name, ddpg, env, run)``.

The named configs (``gait_mjx.configs``: ``cpu``, ``gpu``, ``paper``) are built from
:func:`default_train_config`; ``gait_mjx.configs.build_config(name, overrides)`` loads one with dotted
overrides (``--set ddpg.batch_size=256``, through ``gait_mjx.config.apply_overrides``).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
from typing import Any, Sequence

from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.config import AT_LEAST_ONE, NON_NEGATIVE, POSITIVE, ConfigError, check_tree, to_dict
from gait_mjx.envs.walker_env import WalkerEnvConfig, default_env_config

@dataclasses.dataclass(frozen=True)
class RunConfig:
    """What a run trains on, when it stops, and how often it logs and saves."""

    subjects: tuple[str, ...] = ()  # subject ids of the reference file; () = all of them
    mass_scales: tuple[float, ...] = (1.0,)  # link-mass scales spread over the walkers (randomisation)
    per_subject: bool = False  # independent agents, one per subject, vmapped in one program
    total_env_steps: int = 0  # per training; 0 = no step budget
    max_episodes: int = 10_000  # completed episodes per training (the method: up to 10,000)
    stop_return: float | None = None  # stop once the mean return of the last ddpg.episode_window episodes exceeds it
    minutes: float = 0.0  # wall-clock cap of one invocation's training loop, setup not counted (0 = none; --minutes overrides)
    log_every_epochs: int = 1
    checkpoint_every_epochs: int = 20
    keep_checkpoints: int = 3
    checkpoint_buffer: bool = True  # include the replay buffer (resume bit-exact); off for huge buffers
    # in-training quality (gait_mjx/training/quality.py): the evaluation's per-cycle RMSE of the actor
    eval_every_epochs: int = 0  # every this many epochs (0 = never); plain PD once at the start
    stop_hip_rmse_rad: float | None = None  # stop once hip RMSE <= this (and knee, if set) with no fall
    stop_knee_rmse_rad: float | None = None  # ... knee RMSE <= this (the method: 0.028 / 0.035 rad)
    eval_keep_cycles: int = 10  # cycles kept after the 2 transient ones (gait-mjx eval: 10); fewer = a shorter, cheaper rollout
    # link-mass scales of the in-training check (1.0 among them): the others give quality/mass_worst_*_pct, the
    # largest RMSE change at the scales within +-5 % (gait-mjx eval's robustness goal), in the same rollout
    eval_mass_scales: tuple[float, ...] = (1.0,)

    # ranges for TrainConfig.validate (gait_mjx.config.check_tree; every number must also be finite)
    RANGES = {
        "mass_scales": POSITIVE, "total_env_steps": NON_NEGATIVE,
        "max_episodes": NON_NEGATIVE, "minutes": NON_NEGATIVE, "log_every_epochs": AT_LEAST_ONE,
        "checkpoint_every_epochs": NON_NEGATIVE, "keep_checkpoints": AT_LEAST_ONE, "eval_every_epochs": NON_NEGATIVE,
        "stop_hip_rmse_rad": POSITIVE, "stop_knee_rmse_rad": POSITIVE, "eval_keep_cycles": AT_LEAST_ONE,
        "eval_mass_scales": POSITIVE,
    }


@dataclasses.dataclass(frozen=True)
class TrainConfig:
    name: str = "custom"
    ddpg: DDPGConfig = dataclasses.field(default_factory=DDPGConfig)
    env: WalkerEnvConfig = dataclasses.field(default_factory=default_env_config)
    run: RunConfig = dataclasses.field(default_factory=RunConfig)

    @staticmethod
    def upgrade_dict(d: dict) -> dict:
        """A config dict of an older run folder in today's keys (``RETIRED_KEYS``; ``gait_mjx.config.from_dict``)."""
        d = json.loads(json.dumps(d))
        for old, new in RETIRED_KEYS.items():
            *head, last = old.split(".")
            parent = d
            for k in head:
                parent = parent.get(k) if isinstance(parent, dict) else None
            if isinstance(parent, dict) and last in parent:
                value = parent.pop(last)
                *nhead, nlast = new.split(".")
                target = d
                for k in nhead:
                    target = target.setdefault(k, {})
                target[nlast] = value
        return d

    def validate(self) -> "TrainConfig":
        """Every number finite and in its class's ``RANGES`` (errors name the dotted key), then the env's own
        cross-field rules; before anything is built or compiled. Returns self."""
        check_tree(self, "", ConfigError)
        if not self.run.mass_scales:
            raise ConfigError("run.mass_scales = (): expected at least one link-mass scale, e.g. 1.0")
        ks = tuple(float(k) for k in self.run.eval_mass_scales)
        if 1.0 not in ks or len(set(ks)) != len(ks) or any(not (0.5 <= k <= 1.5) for k in ks):
            raise ConfigError(f"config key 'run.eval_mass_scales': {self.run.eval_mass_scales!r} must hold 1.0 and distinct "
                              f"link-mass scales in 0.5..1.5, e.g. 0.95,1,1.05")
        self.env.validate()
        return self


def rehab_env_config() -> WalkerEnvConfig:
    """The walker as a rehabilitation robot holds it: the env the named configs train and evaluate on.

    * 80 % body-weight support at the trunk's centre of mass and a trunk-pitch harness (1000 N*m/rad,
      100 N*m*s/rad), as treadmill gait trainers carry a patient and strap the trunk upright. At 300 / 30
      a walker could settle into a second gait from a perturbed start, bent forward at the trunk by
      ~0.45 rad with its hips at their torque limit (2 of 90 starts of PD + feedforward; 0 of 90 at
      1000 / 100: experiments/harness_stiffness.py, docs/envs.md). Without them the plain PD falls within
      about 1 s for every subject (experiments/results/pd_baseline_cpu.json), and neither PD nor a residual
      learnt on 2 CPU cores in 15 minutes walks 10 s; with them PD stays up (95 % of 10 s episodes) but
      tracks with 0.08..0.19 rad RMSE, which is what the residual is to improve.
    * A damper in the support's vertical guide, 15 N*s/m per kg (``support.vertical_damping_ns_per_m_per_kg``).
      The constant unloading leaves 0.2 g to hold the walker on the belt, and a push-off lifts it: without the
      damper 2014001's plain PD is in the air 62 % of the time, its pelvis moving 11 cm for its subject's 3.3, and
      its "cycles" are not strides. 15 is the smallest of 0 / 5 / 10 / 15 / 20 at which plain PD takes strides on
      every default subject (20 hangs 2014004's pelvis and it flies again); it costs a damper force of at most
      18 % of body weight rms and holds the pelvis's vertical excursion at 61-82 % of the subjects' measured one
      (experiments/support_damping.py, docs/envs.md "The support's damper").
    * p_pd (tracking, Eq. 27) scaled 500 per s instead of the env's 50, so that tracking error is worth as
      much as survival: at 0.1 rad on each of the 4 joints it costs 0.2 per step, like r_survival. With 50
      the residual learnt to stay up and keep speed but cut tracking error by only 10 % (26-30 % with 500;
      same cpu config, experiments/compare_pd.py).

    * The treadmill (``env.treadmill``): the pelvis held fore-aft over a belt at the subject's walking
      speed, free vertically, as a Lokomat-type trainer holds it; and elastic foot lifters
      (``env.lifter``: 4 N*m/rad per kg, slack at 0.4 rad dorsiflexion) that lift the forefoot in swing.
      Without them the swing foot of 3 of the 5 default subjects is below the floor in the reference pose
      (docs/envs.md) and their walkers drag it and drift backwards; with them every default subject's
      plain PD walks at the subject's stride time (docs/envs.md, "The rig"). ``r_speed`` is off: the
      carriage sets the pelvis speed (the env refuses it with the treadmill on).

    * A sensing delay of one physics step (2 ms, ``control.sensing_delay_steps``): the PD reads the joints as
      they were 2 ms ago, as a robot's sensors and bus deliver them. Without a delay plain PD tracks closer the
      stiffer it is, with no optimum (Kp up to 96 x the env's, docs/envs.md "Plain PD over a wider gain grid"),
      so no gain is "the best plain PD"; with it the stiff gains chatter and plain PD has a best.
    * PD gains Kp 6300 / 4200 N*m/rad, Kd 27.5 / 13.75 N*m*s/rad (hip / knee): that best, the lowest RMSE without a
      fall or chatter on the MJX walker under the delay, all five default subjects, at every link mass of the
      robustness test (x0.95, x1, x1.05), chatter judged at the physics rate (every walker's torque-rate RMS under
      2,100 N*m/s there less a 10 % margin, since at the edge the buzz's size depends on the vmapped batch): ``gait-mjx
      sweep --mass-scales 0.95 1 1.05`` names it (``sweep.gain_rule``; 0.0058 / 0.0067 rad; docs/envs.md "A sensing
      delay", "Judged at every mass the robustness test applies"). Earlier on 2026-12-22 they were Kp 6600 / 4400, Kd
      25 / 12.5 (the best at x1 alone, which buzzes on 2014015 at x0.95: the eval's knee +14.7 % there), then Kp 6300 /
      4200, Kd 30 / 15 (the best over the masses without the margin, at 2,018 N*m/s); before that Kp 4800 / 3200, Kd
      40 / 20, the best of a coarser grid judged at the tables' 100 Hz rate, which hid the buzz. The Table 2 baseline
      is plain PD at these gains, the best a delayed robot could run, not a weakened one.
    * A feedforward torque of the gait phase per subject, learnt by iterative learning control on the
      MuJoCo C twin (gait_mjx.envs.feedforward): 24 harmonics, ILC gain 0.25, 16 iterations of 10 s each
      scored after 3 s, each iteration fitting the law's torque on the joints' present (undelayed) state at
      every physics step (``control.feedforward_signal=undelayed``) with a 20 ms learning lead
      (``control.feedforward_lead_s``). On the applied torque, as before, the ILC drove the *sensed* error to
      zero and left the delay times the joint rate (PD + ff 0.0064 / 0.0066 rad, 27 % / 18 % below that PD);
      with this signal and lead 0.0036 / 0.0026 on the C twin, at a torque rate below PD's for four subjects
      (experiments/feedforward_choice.py --tag delay1_k4 / delay1_k4_lead, docs/envs.md "What the ILC learns
      from"). No lead left 2014004's hip at PD's; 4 harmonics stayed at 0.006 / 0.004. 24 harmonics since
      2026-12-24 (8 before): the heel strike's loading is a ~20 ms event, which 8 harmonics of a 1-1.5 s stride
      (5-8 Hz) smear, so the PD's delayed loop caught it and rang; with more the feedforward carries it. Held ILC on
      the C twin, the five at x1: torque rate falls 8 -> 12 -> 16 harmonics (2014015 872 -> 827 -> 710 against
      plain PD's 870) and is flat at 24; played at 0.65 x their speed (longer strides, so each harmonic is slower)
      it falls on to 24 (smoother than plain PD for 4, 4, 5 of 5 at 12, 16, 24). 8 seeds of the gpu config on the
      five at 1 x and 0.65 x: smoother than plain PD in every member for 5 of the 10 walkers at 8, 8 at 16, 9 at
      24; tracking 0.0017 / 0.0014 -> 0.0014 / 0.0012 rad; worst hip at +-5 % mass 6.9-7.5 -> 5.2-6.8 % (docs/envs.md
      "How many harmonics the feedforward needs"; training subjects only).
      The residual (5 N*m per unit action) learns the rest; ``gait-mjx eval`` reports PD + feedforward beside
      plain PD.
    * The feedforward adapts while walking (``control.feedforward_adapt_per_cycle=0.25``: a quarter of the way
      per stride, from the ILC's at every reset), by feedback-error learning on the same undelayed signal: the
      PD on the delay-aligned error (the sensed joints against the reference of the phase they were measured at),
      with the ILC's lead and the torque limit's anti-windup (gait_mjx.control.adaptation). The robot does not
      know a +-5 % link-mass error; the ILC's feedforward, learnt on the nominal walker, is then off by that mass's
      torque. On the delayed PD torque the adaptation diverged (gain 0.5: 2014001 / 2014004 at 0.28 / 0.11 rad).
      ``gait-mjx sweep --mass-scales 0.95 1 1.05`` on the five subjects, worst change against x1, PD + ff hip /
      knee: +54 % / +106 % held fixed, +45 / +39 % at 0.1, +32 / +9 % at 0.25, +47 / +11 % at 0.5, +66 / +72 %
      adapting harmonics 1-4 only (docs/envs.md "Adapting the feedforward while walking"). A subject whose
      adapting candidates all track worse than plain PD held on the MJX check keeps plain PD without adaptation
      (held-out 2015043: its ILC and the adaptation walk it into another gait). The adaptation starts 3 s after a
      reset (``control.feedforward_adapt_after_s``, the ILC's own transient): from a perturbed start it learnt the
      start's transient errors and took ~8 strides to recover (2014004 x1.05, the eval's third start: hip 0.00365
      -> 0.00237 rad over the kept cycles, +23 % on their mean); held for 3 s, PD + ff over the eval's 3 perturbed
      starts changes by +7.5 % / +4.7 % at +-5 % mass instead of +11.2 % / +6.5 % (docs/envs.md "Adapting the
      feedforward while walking").
    * Hip motors of +-120 N*m (``control.hip_torque_limit_nm``; the knee's 80): the motor sized to the gait. PD +
      feedforward asks the hip for up to 102 N*m at swing initiation (2014004 and 2014001, phase 0.60-0.65: the
      thigh's acceleration and the toe still on the belt), so at 80 the hip sat at its limit for 8 % of the steps
      of the nominal gait and a 5 % heavier leg could not follow (worst +16 % hip RMSE on the C twin, +21 % in the
      eval). 120 is the smallest of 80 / 100 / 120 at which no training subject's hip reaches its limit at link
      masses 0.95-1.05 (100: 0.3 % of the steps); ``experiments/torque_headroom.py``, docs/envs.md "The hip
      motor's size". The method reports hip torques within 0..50 N*m, at 12 x our tracking error.
    * Reward: besides Eq. 27, a bounded tracking bonus ``r_track`` (20 per s, sigma 0.025 rad: its slope
      is largest near the errors left by that PD, 0.01-0.03 rad), an action-rate penalty ``p_smooth``
      (20 per s) for a smooth residual, and a residual-size penalty ``p_residual`` (5 per s): without it the
      actor saturated (mean |a| 0.87) and the residual made the knee worse than plain PD (cpu config:
      knee 0.017 against PD's 0.013 rad); with it and the TD3 critic, |a| ~0.15 and both joints beat PD
      on every subject (docs/training.md).

    The overground walker is ``--set env.treadmill.enabled=false env.lifter.stiffness_nm_per_rad_per_kg=0
    env.reward.r_speed=20``; the free one also drops the support (``env.support.fraction=0
    env.support.pitch_stiffness_nm_per_rad=0 env.support.pitch_damping_nms_per_rad=0``).
    """
    env = default_env_config()
    return dataclasses.replace(
        env,
        support=dataclasses.replace(env.support, fraction=0.8, pitch_stiffness_nm_per_rad=1000.0,
                                    pitch_damping_nms_per_rad=100.0, vertical_damping_ns_per_m_per_kg=15.0),
        treadmill=dataclasses.replace(env.treadmill, enabled=True),
        lifter=dataclasses.replace(env.lifter, stiffness_nm_per_rad_per_kg=4.0, rest_angle_rad=0.4),
        control=dataclasses.replace(env.control, kp_hip=6300.0, kd_hip=27.5, kp_knee=4200.0, kd_knee=13.75,
                                    sensing_delay_steps=1, feedforward_signal="undelayed", feedforward_lead_s=0.02,
                                    residual_scale_nm=5.0, feedforward_iterations=16, feedforward_harmonics=24,
                                    feedforward_gain=0.25, feedforward_window_s=10.0, feedforward_transient_s=3.0,
                                    feedforward_check_s=20.0, feedforward_adapt_per_cycle=0.25,
                                    feedforward_adapt_after_s=3.0, hip_torque_limit_nm=120.0),
        reward=dataclasses.replace(env.reward, p_pd=500.0, r_speed=0.0, r_track=20.0, track_sigma_rad=0.025,
                                   p_smooth=20.0, p_residual=5.0),
    )


def default_train_config() -> TrainConfig:
    return TrainConfig(env=rehab_env_config())


# Keys of older config files and where their value lives now: the episode length was both
# run.episode_seconds (what training used) and env.episode_length_s; the env's is the one now.
RETIRED_KEYS = {"run.episode_seconds": "env.episode_length_s"}

# Keys that may differ between a checkpoint's config and the config a resumed run uses (budgets, logging).
RESUMABLE_KEYS = (
    "name",
    "run.total_env_steps",
    "run.max_episodes",
    "run.stop_return",
    "run.minutes",
    "run.log_every_epochs",
    "run.checkpoint_every_epochs",
    "run.keep_checkpoints",
    "run.eval_every_epochs",
    "run.stop_hip_rmse_rad",
    "run.stop_knee_rmse_rad",
    "run.eval_keep_cycles",
    "run.eval_mass_scales",
)


def _flat(d: dict, prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        if isinstance(v, dict):
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def flat_config(cfg: TrainConfig) -> dict[str, Any]:
    """{dotted key: value} of every leaf of ``cfg`` (what a checkpoint's meta keeps as ``config``)."""
    return _flat(to_dict(cfg))


_ABSENT = "<absent>"


def flat_differences(a: dict[str, Any], b: dict[str, Any], ignore: Sequence[str] = ()) -> list[str]:
    """Dotted keys whose values differ between the flat configs ``a`` and ``b`` (a key missing on one side
    differs), but those in ``ignore``."""
    return sorted(k for k in set(a) | set(b) if a.get(k, _ABSENT) != b.get(k, _ABSENT) and k not in ignore)


def config_differences(a: TrainConfig, b: TrainConfig) -> list[str]:
    """Dotted keys whose values differ between ``a`` and ``b``."""
    return flat_differences(flat_config(a), flat_config(b))


def checkpoint_differences(saved: dict[str, Any], cfg: TrainConfig) -> list[str]:
    """The keys a checkpoint's flat ``config`` (its meta) differs in from ``cfg`` that forbid resuming it."""
    return flat_differences(saved, flat_config(cfg), ignore=(*RESUMABLE_KEYS, *RETIRED_KEYS))


def incompatible_differences(stored: TrainConfig, new: TrainConfig) -> list[str]:
    return [k for k in config_differences(stored, new) if k not in RESUMABLE_KEYS]


def config_fingerprint(cfg: TrainConfig) -> str:
    """A hash of everything that fixes the TrainingState's meaning (all keys but RESUMABLE_KEYS)."""
    flat = {k: v for k, v in flat_config(cfg).items() if k not in RESUMABLE_KEYS}
    for old, new in RETIRED_KEYS.items():  # as before they retired: older checkpoints keep matching
        flat[old] = flat[new]
    return hashlib.sha256(json.dumps(flat, sort_keys=True).encode()).hexdigest()[:16]
