"""experiments/swing_clearance.py: the contact bookkeeping balances the unsupported weight (momentum)."""

import pytest

from experiments import swing_clearance


@pytest.fixture(scope="module")
def env():
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.training.config import rehab_env_config

    from gait_mjx.config import apply_overrides

    # the momentum balance holds for any controller: plain PD, without learning the ILC (~50 s)
    return WalkerEnv(apply_overrides(rehab_env_config(), ["control.feedforward_iterations=0"]),
                     load_references(default_reference_path(), ["2014019"]), (1.0,))


def test_vertical_ground_impulse_carries_the_unsupported_weight(env):
    out = swing_clearance.pd_ground_impulses(env, 0, seconds=1.0, stance_fraction=0.6)
    total = out["vertical_stance"] + out["vertical_swing"]
    # momentum balance over 1 s: ground impulse = (1 - support) m g T + m dv_z, to the contact solver's accuracy
    assert total == pytest.approx(out["expected_vertical_n_s"], rel=0.03)
    assert out["expected_vertical_n_s"] > 50.0  # 20 % of a ~70 kg walker's weight over 1 s is ~140 N*s


def test_kinematic_clearance_is_read_in_the_right_swing(env):
    k = swing_clearance.kinematic_clearance(env, 0, n=100)
    assert 0.65 < k["at_phase"] < 0.95
    # in mid-swing the foot of this subject clears the stance foot; nowhere by more than a leg length
    assert -0.2 < k["min_m"] <= k["mean_m"] < 0.5
    assert k["mean_m"] > 0.0
