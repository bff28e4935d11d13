"""experiments/support_damping.py and the support's damper: it takes the hops of an 80 %-unloaded walker."""

import pytest

from experiments import support_damping


def _env(damping):
    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.config import rehab_env_config

    over = ["control.feedforward_iterations=0", "control.residual_scale_nm=0", "reset.random_phase=false",
            "reset.noise_q_rad=0", "reset.noise_dq_radps=0", f"support.vertical_damping_ns_per_m_per_kg={damping}"]
    return WalkerEnv(apply_overrides(rehab_env_config(), over), load_references(default_reference_path(), ["2014001"]))


def test_the_damper_takes_the_hops_of_the_fast_subject():
    """2014001 (1.42 m/s) flies under plain PD at 80 % support without the damper (measured: 62 % of the time,
    the pelvis moving 11 cm for its measured 3.3); with 10 N*s/m/kg it flies far less and moves about as its
    subject did, and the damper's force is the law's: c * v_z, here within 15 % of body weight in rms."""
    free = support_damping.rollout(_env(0.0), seconds=4.0, transient_s=1.5)
    damped = support_damping.rollout(_env(10.0), seconds=4.0, transient_s=1.5)
    assert free["damper_force_rms_pct_bw"] == 0.0
    assert free["flight_fraction"] > 0.3 and free["hip_ptp_cm"] > 6.0
    assert damped["flight_fraction"] < 0.5 * free["flight_fraction"]
    assert 1.5 < damped["hip_ptp_cm"] < 0.5 * free["hip_ptp_cm"]
    assert 0.0 < damped["damper_force_rms_pct_bw"] < 20.0
