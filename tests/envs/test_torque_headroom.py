"""experiments/torque_headroom.py: the hip's equation of motion balances, and the limit is counted where it binds."""

import warnings

import numpy as np
import pytest

from experiments import torque_headroom


def _env(hip_limit_nm: float):
    from gait_mjx.config import apply_overrides
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.rollouts import eval_env_config
    from gait_mjx.training.config import rehab_env_config

    cfg = apply_overrides(eval_env_config(rehab_env_config()),
                          ["control.feedforward_iterations=0", f"control.hip_torque_limit_nm={hip_limit_nm}"])
    return WalkerEnv(cfg, load_references(default_reference_path(), ["2014004"]), (1.0,))


@pytest.fixture(scope="module")
def free():
    return torque_headroom.walk(_env(200.0), 0, seconds=2.2, transient_s=0.2)


@pytest.fixture(scope="module")
def tight():
    """1 s under a 20 N*m hip limit: shorter than a cycle, so a phase bin has no sample. NumPy's RuntimeWarnings
    are errors here: an empty bin is NaN by choice, not numpy's mean of nothing."""
    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        return torque_headroom.walk(_env(20.0), 0, seconds=1.2, transient_s=0.2)


def test_hip_equation_of_motion_balances_per_phase_bin(free):
    for b in free["profile"]:
        if np.isnan(b["torque_nm"]):
            continue
        rhs = b["torque_nm"] + b["contact_nm"] + b["passive_nm"] + b["applied_nm"] - b["bias_nm"]
        # exact where no contact acts on the hip, to float32's rounding of the terms (relative 1e-4: measured 2.7e-5,
        # 0.0015 N*m of 56, at Kp 6600 / 4400); with contact to the solver's convergence (2 Newton iterations: the
        # contact force is the one at the last iterate, measured <= 0.13 N*m off)
        tol = 1e-3 if b["contact_nm"] == 0.0 else 0.5
        assert b["inertial_nm"] == pytest.approx(rhs, abs=tol, rel=1e-4)
    assert all(b["applied_nm"] == 0.0 for b in free["profile"] if not np.isnan(b["applied_nm"]))  # the rig acts elsewhere
    # the stance leg is on the belt early in its cycle and off it in swing
    assert free["profile"][5]["foot_on_belt_fraction"] == 1.0 and free["profile"][15]["foot_on_belt_fraction"] == 0.0


def test_a_limit_no_gait_reaches_is_never_counted(free):
    assert free["hip_saturated_fraction"] == 0.0
    assert 20.0 < free["hip_torque_p99_nm"] <= free["hip_torque_peak_nm"] < 200.0


def test_a_tight_limit_is_counted_where_it_binds(free, tight):
    assert tight["hip_torque_peak_nm"] == pytest.approx(20.0)
    assert 0.1 < tight["hip_saturated_fraction"] <= 1.0
    assert tight["hip_saturated_fraction"] > free["hip_saturated_fraction"]


def test_a_phase_bin_without_samples_is_no_number(tight):
    from gait_mjx.io_atomic import json_safe

    # the physics steps' fields; error_rms_rad is binned over the control steps, whose phases are not the same
    physics = [k for k in tight["profile"][0] if k not in ("phase", "error_rms_rad")]
    empty = [b for b in tight["profile"] if np.isnan(b["torque_nm"])]
    assert empty  # the record is shorter than a cycle
    assert all(np.isnan(b[k]) for b in empty for k in physics)
    assert all(np.isfinite(b[k]) for b in tight["profile"] if not np.isnan(b["torque_nm"]) for k in physics)
    assert all(json_safe(b)[k] is None for b in empty for k in physics)  # null in the JSON
