"""The feedforward torque learnt by iterative learning control (gait_mjx.envs.feedforward), and its seams."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.control.pd import ControlConfigError
from gait_mjx.data.fourier import fourier_eval, fourier_eval_np
from gait_mjx.data.reference import default_reference_path, load_references
from gait_mjx.envs.feedforward import pick_candidate
from gait_mjx.envs.walker_env import WalkerEnv
from gait_mjx.evaluation.rollouts import per_slot_feedforward
from gait_mjx.training.config import rehab_env_config


@pytest.fixture(scope="module")
def ff_env():
    """One learnt feedforward shared by the file (an ILC and its MJX check cost ~50 s): 4 iterations on a 4 s window,
    checked on MJX over the same 4 s (window = check: the C twin and the MJX walker score the same seconds of the
    same rollout), the twin not adapting; two mass scales of one shipped subject."""
    cfg = apply_overrides(rehab_env_config(), ["control.feedforward_iterations=4", "control.feedforward_window_s=4",
                                               "control.feedforward_transient_s=1", "control.feedforward_check_s=4",
                                               "control.feedforward_adapt_per_cycle=0"])  # the twin does not adapt
    return WalkerEnv(cfg, load_references(default_reference_path(), ["2014015"]), mass_scales=(0.95, 1.0))


def test_the_mjx_check_scores_every_iteration_and_keeps_the_best_there(ff_env):
    env, cfg = ff_env, ff_env.config
    res = env.feedforward_results["2014015"]
    assert res.candidates.shape == (5, 4, 2 * cfg.control.feedforward_harmonics + 1)
    np.testing.assert_array_equal(res.candidates[0], 0.0)  # iteration 0 is plain PD
    assert len(res.check_rmse_rad) == 5 and np.all(np.isfinite(res.check_rmse_rad))
    assert res.best_iteration == pick_candidate(res.check_rmse_rad, res.rmse_rad)
    assert sum(res.check_rmse_rad[res.best_iteration]) <= 1.05 * min(sum(e) for e in res.check_rmse_rad)
    np.testing.assert_array_equal(np.asarray(env.combination_sys(1).ff_coeffs), res.candidates[res.best_iteration].astype(np.float32))
    # one model in two engines: on this steady gait they agree (measured: within 1 %)
    np.testing.assert_allclose(np.asarray(res.check_rmse_rad), np.asarray(res.rmse_rad), rtol=0.1)
    assert sum(res.check_rmse_rad[res.best_iteration]) < 0.7 * sum(res.check_rmse_rad[0])  # measured 0.37
    assert set(env.feedforward_timing_s) == {"start_s", "ilc_s", "check_s"} and min(env.feedforward_timing_s.values()) > 0


def test_pick_candidate_keeps_the_mjx_best_and_lets_the_twin_rank_near_equals():
    inf = float("inf")
    # a gait change on the MJX walker (candidate 2: best on the twin, 3 x worse in MJX) is never kept
    assert pick_candidate([(0.02, 0.01), (0.010, 0.008), (0.05, 0.04)], [(0.02, 0.01), (0.011, 0.009), (0.005, 0.004)]) == 1
    # 2014001's iterations 7 and 8 (measured, hip / knee): 0.4 % apart in MJX in one batch, the other way in
    # another; the C twin prefers 8 both times
    check_a = [(0.03, 0.02), (0.00968, 0.00980), (0.00978, 0.00977)]
    check_b = [(0.03, 0.02), (0.00985, 0.00984), (0.00974, 0.00974)]
    twin = [(0.06, 0.025), (0.00933, 0.00979), (0.00929, 0.00972)]
    assert pick_candidate(check_a, twin) == pick_candidate(check_b, twin) == 2
    assert pick_candidate(check_a, twin, tie_fraction=0.0) == 1  # the MJX best alone
    # fell on the MJX walker (inf) is never near; nothing finite: plain PD
    assert pick_candidate([(0.02, 0.01), (inf, inf)], [(0.02, 0.01), (0.001, 0.001)]) == 0
    assert pick_candidate([(inf, inf), (inf, inf)], [(0.02, 0.01), (0.001, 0.001)]) == 0
    # a twin that fell (inf) on a near-equal loses to one that did not
    assert pick_candidate([(0.010, 0.010), (0.0101, 0.0100)], [(inf, inf), (0.02, 0.02)]) == 1


def test_a_feedforward_that_breaks_the_rollout_scores_inf(ff_env):
    from gait_mjx.envs.feedforward import check_on_mjx

    # the env's own check (its slots, starts and seconds: the program it compiled), the last candidate broken
    c = ff_env.config.control
    combos = ff_env.feedforward_check_combinations([0])
    starts = ff_env.feedforward_start_states(combos)
    coeffs = ff_env.feedforward_results["2014015"].candidates.copy()
    assert len(combos) == len(coeffs) == 5
    coeffs[-1, 1, 0] = np.nan  # a non-finite knee torque: the state goes non-finite (a constant 80 N*m does not
    # throw this supported walker down: measured 0.08 / 0.11 rad, finite)
    err = check_on_mjx(ff_env, combos, starts, coeffs, seconds=c.feedforward_check_s, transient_s=c.feedforward_transient_s)
    assert np.all(np.isfinite(err[:-1])) and np.all(np.isinf(err[-1]))


def test_the_check_with_rates_scores_as_the_check_and_flags_the_broken_slot(ff_env):
    from gait_mjx.envs.feedforward import check_on_mjx, check_rates_on_mjx

    c = ff_env.config.control
    combos = ff_env.feedforward_check_combinations([0])[:2]
    starts = ff_env.feedforward_start_states(combos)
    coeffs = ff_env.feedforward_results["2014015"].candidates[[0, -1]].copy()
    coeffs[-1, 1, 0] = np.nan  # the second slot goes non-finite
    seconds = c.feedforward_transient_s + 1.0
    err = check_on_mjx(ff_env, combos, starts, coeffs, seconds=seconds, transient_s=c.feedforward_transient_s)
    err_r, rate_control, rate_physics, fell = check_rates_on_mjx(ff_env, combos, starts, coeffs, seconds,
                                                                 c.feedforward_transient_s)
    assert fell.tolist() == [False, True]
    np.testing.assert_allclose(err_r[0], err[0], rtol=1e-5)  # the same rollout, one more output
    assert np.isfinite(rate_control[0]) and np.isfinite(rate_physics[0])
    assert rate_control[0] > 10.0 and rate_physics[0] > 10.0  # a walking PD changes its torque (N*m/s)


def test_ilc_feedforward_cuts_the_pd_error_on_a_shipped_subject(ff_env):
    res = ff_env.feedforward_results["2014015"]
    pd_hip, pd_knee = res.rmse_rad[0]  # iteration 0 is plain PD
    best_hip, best_knee = res.rmse_rad[res.best_iteration]
    assert res.best_iteration > 0
    assert best_hip < 0.5 * pd_hip and best_knee < 0.6 * pd_knee  # measured: 0.0054 -> 0.0021, 0.0065 -> 0.0023 rad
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
                                      "control.feedforward_window_s=0", "control.feedforward_check_s=2",
                                      "control.feedforward_check_s=-1", "control.feedforward_check_s=61"])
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
