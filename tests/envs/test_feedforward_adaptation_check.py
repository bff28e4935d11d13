"""The feedforward's online adaptation as the ILC's MJX check sees it: the adapting candidates and plain PD held,
which one a subject keeps, and that what is held (a subject kept held, a plain-PD slot) does not adapt. Apart from
test_feedforward.py so that pytest-xdist can run the two files' slow fixtures on two workers."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.data.reference import default_reference_path, load_references
from gait_mjx.envs.walker_env import WalkerEnv
from gait_mjx.evaluation.rollouts import per_slot_feedforward
from gait_mjx.training.config import rehab_env_config


@pytest.fixture(scope="module")
def adapt_env():
    cfg = apply_overrides(rehab_env_config(), ["control.feedforward_iterations=2", "control.feedforward_window_s=3",
                                               "control.feedforward_transient_s=1", "control.feedforward_check_s=3",
                                               "control.feedforward_adapt_per_cycle=0.25",
                                               "control.feedforward_adapt_after_s=0"])  # adapting from the first step
    return WalkerEnv(cfg, load_references(default_reference_path(), ["2014015"]), mass_scales=(1.0,))


def test_an_adapting_feedforward_is_checked_on_mjx_from_each_candidate(adapt_env):
    # the check's starts are the ILC twin's resets (no adaptation state); the adapting env must still build
    env = adapt_env
    res = env.feedforward_results["2014015"]
    assert len(res.check_rmse_rad) == 3 and np.all(np.isfinite(res.check_rmse_rad))
    assert sum(res.check_rmse_rad[res.best_iteration]) < sum(res.check_rmse_rad[0])  # the ILC still pays with adaptation
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))  # jitted: op by op the reset costs ~20 s of small compiles
    np.testing.assert_array_equal(np.asarray(state.info["ff_adapt"]), res.candidates[res.best_iteration].astype(np.float32))


def test_an_adapting_check_also_scores_plain_pd_held(adapt_env):
    res = adapt_env.feedforward_results["2014015"]
    assert res.check_held_pd_rmse_rad is not None and np.all(np.isfinite(res.check_held_pd_rmse_rad))
    assert len(adapt_env.feedforward_check_combinations([0])) == len(res.candidates) + 1
    assert res.adapt and adapt_env.feedforward_adapting == {"2014015": True}


def test_where_every_adapting_candidate_is_worse_than_plain_pd_held_the_subject_keeps_plain_pd_held(monkeypatch):
    """2015043 (held out): its ILC and the adaptation walk it into another gait (0.0225 rad and worse against
    plain PD's 0.0085 on the MJX check): the check must keep plain PD, held, not the best of the adapting ones."""
    import types

    from gait_mjx.envs import feedforward as F

    cands = np.stack([np.zeros((4, 5)), np.ones((4, 5)), 2 * np.ones((4, 5))])
    res = F.FeedforwardResult(coeffs=cands[2], rmse_rad=[(0.008, 0.007), (0.015, 0.007), (0.024, 0.008)], best_iteration=0,
                              candidates=cands)
    seen = {}

    def fake_check(env, combos, starts, coeffs, seconds, transient_s, compiler, adapt=None):
        seen["adapt"] = adapt
        return np.array([[0.0225, 0.008], [0.023, 0.008], [0.025, 0.009], [0.0085, 0.0068]])  # 3 adapting, 1 held

    monkeypatch.setattr(F, "check_on_mjx", fake_check)
    env = types.SimpleNamespace(uses_feedforward_adaptation=True)
    (kept,) = F.keep_best_on_mjx(env, [(0, None, res)], 20.0, 3.0)
    np.testing.assert_array_equal(seen["adapt"], [1, 1, 1, 0])
    assert not kept.adapt and kept.best_iteration == 0 and np.all(kept.coeffs == 0)
    assert kept.check_held_pd_rmse_rad == (0.0085, 0.0068) and len(kept.check_rmse_rad) == 3
    fake = np.array([[0.0225, 0.008], [0.006, 0.004], [0.025, 0.009], [0.0085, 0.0068]])  # now candidate 1 wins
    monkeypatch.setattr(F, "check_on_mjx", lambda *a, **k: fake)
    (kept,) = F.keep_best_on_mjx(env, [(0, None, res)], 20.0, 3.0)
    assert kept.adapt and kept.best_iteration == 1


def test_a_subject_kept_held_does_not_adapt_on_either_engine():
    from gait_mjx.envs.mujoco_c import CWalker

    cfg = apply_overrides(rehab_env_config(), ["control.feedforward_iterations=1", "control.feedforward_check_s=0",
                                               "control.feedforward_adapt_after_s=0"])  # adapting from the first step
    subj = load_references(default_reference_path(), ["2014015", "2014019"])
    shape = (4, 2 * cfg.control.feedforward_harmonics + 1)
    known = {"2014015": np.ones(shape), "2014019": np.ones(shape)}
    env = WalkerEnv(cfg, subj, feedforward=known, feedforward_adapt={"2014015": False})
    assert env.feedforward_adapting == {"2014015": False, "2014019": True}
    reset = jax.jit(env.reset_with_sys)  # one wrapper for both engines' starts: compiled once
    s = reset(env.combination_sys(0), jax.random.PRNGKey(0))
    s = jax.jit(env.step_with_sys)(env.combination_sys(0), s, jnp.zeros(4))
    np.testing.assert_array_equal(np.asarray(s.info["ff_adapt"]), np.ones(shape, np.float32))  # held
    for c, moves in ((0, False), (1, True)):
        cw = CWalker(env, c)
        cw.set_state(reset(env.combination_sys(c), jax.random.PRNGKey(0)))
        cw.control_step(np.zeros(4))
        assert bool(np.any(cw.feedforward != 1.0)) == moves


def test_plain_pd_slots_do_not_adapt_a_feedforward_online(adapt_env):
    env = adapt_env
    sys1 = env.combination_sys(0)
    sys_v, axes = per_slot_feedforward(sys1, jax.tree.map(lambda _: None, sys1), jnp.asarray([1.0, 0.0]))
    np.testing.assert_array_equal(np.asarray(sys_v.ff_adapt_per_cycle), [0.25, 0.0])
    reset = jax.jit(jax.vmap(env.reset_with_sys, in_axes=(axes, 0)))  # jitted: op by op it costs ~30 s
    state = reset(sys_v, jax.random.split(jax.random.PRNGKey(0), 2))
    step = jax.jit(jax.vmap(env.step_with_sys, in_axes=(axes, 0, 0)))
    for _ in range(30):
        state = step(sys_v, state, jnp.zeros((2, env.action_size)))
    ff = np.asarray(state.info["ff_adapt"])
    assert np.abs(ff[0] - np.asarray(sys1.ff_coeffs)).max() > 1e-3  # the feedforward slot adapts
    np.testing.assert_array_equal(ff[1], 0.0)  # plain PD stays plain PD
