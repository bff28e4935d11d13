"""The feedforward torque learnt by iterative learning control (gait_mjx.envs.feedforward), and its seams."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.control.pd import ControlConfigError
from gait_mjx.data.fourier import fourier_eval, fourier_eval_np
from gait_mjx.data.reference import default_reference_path, load_references
from gait_mjx.envs.walker_env import WalkerEnv
from gait_mjx.evaluation.rollouts import per_slot_feedforward
from gait_mjx.training.config import rehab_env_config


@pytest.fixture(scope="module")
def ff_env():
    cfg = apply_overrides(rehab_env_config(), ["control.feedforward_iterations=3", "control.residual_scale_nm=0"])
    return WalkerEnv(cfg, load_references(default_reference_path(), ["2014015"]), mass_scales=(0.95, 1.0))


def test_ilc_feedforward_cuts_the_pd_error_on_a_shipped_subject(ff_env):
    res = ff_env.feedforward_results["2014015"]
    pd_hip, pd_knee = res.rmse_rad[0]  # iteration 0 is plain PD
    best_hip, best_knee = res.rmse_rad[res.best_iteration]
    assert res.best_iteration > 0
    assert best_hip < 0.5 * pd_hip and best_knee < 0.6 * pd_knee  # measured: 0.018 -> 0.003, 0.011 -> 0.003 rad
    ff = np.asarray(ff_env.combination_sys(0).ff_coeffs)
    assert ff.shape == (4, 2 * ff_env.config.control.feedforward_harmonics + 1) and np.abs(ff).max() > 1.0
    # the same feedforward for every mass scale of the subject (the robot does not know the mass error)
    np.testing.assert_array_equal(ff, np.asarray(ff_env.combination_sys(1).ff_coeffs))


def test_feedforward_torque_is_one_fourier_series_in_both_engines(ff_env):
    ff = np.asarray(ff_env.combination_sys(0).ff_coeffs, np.float64)
    for phase in (0.0, 0.31, 0.77):
        np.testing.assert_allclose(np.asarray(fourier_eval(jnp.asarray(ff), phase)[0]), fourier_eval_np(ff, phase)[0],
                                   rtol=1e-4, atol=1e-3)


def test_plain_pd_slots_of_a_rollout_have_no_feedforward(ff_env):
    sys1 = ff_env.combination_sys(0)
    in_axes = jax.tree.map(lambda _: None, sys1)
    sys_v, axes = per_slot_feedforward(sys1, in_axes, jnp.asarray([1.0, 0.0, 1.0]))
    assert axes.ff_coeffs == 0 and sys_v.ff_coeffs.shape[0] == 3
    np.testing.assert_array_equal(np.asarray(sys_v.ff_coeffs[1]), 0.0)
    np.testing.assert_array_equal(np.asarray(sys_v.ff_coeffs[2]), np.asarray(sys1.ff_coeffs))


@pytest.mark.parametrize("override", ["control.feedforward_gain=0", "control.feedforward_iterations=-1",
                                      "control.feedforward_harmonics=0", "control.feedforward_transient_s=60",
                                      "control.feedforward_window_s=0"])
def test_bad_feedforward_settings_name_the_key(override):
    with pytest.raises(ControlConfigError, match="feedforward"):
        apply_overrides(rehab_env_config(), [override]).validate()


def test_a_known_feedforward_is_reused_not_relearnt(ff_env):
    known = ff_env.feedforward_coeffs
    assert set(known) == {"2014015"}
    env2 = WalkerEnv(ff_env.config, ff_env.subjects, mass_scales=(1.0,), feedforward=known)
    assert env2.feedforward_results == {}  # nothing learnt
    np.testing.assert_array_equal(np.asarray(env2.combination_sys(0).ff_coeffs), known["2014015"])


def test_a_known_feedforward_of_the_wrong_shape_names_the_subject(ff_env):
    from gait_mjx.envs.walker_env import EnvConfigError

    with pytest.raises(EnvConfigError, match="2014015.*shape"):
        WalkerEnv(ff_env.config, ff_env.subjects, mass_scales=(1.0,), feedforward={"2014015": np.zeros((4, 3))})
