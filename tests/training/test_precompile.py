"""Background compiles of a run (gait_mjx.training.precompile): the placeholder's programs are the run's.

A background program is handed over when the run's program has the same key (``gait_mjx.program_key``) or
lowers to the same text, so the property that makes the background compiles pay is that a placeholder with
a stand-in feedforward lowers the MJX check, the training epoch and the quality probe to exactly the text
the run lowers them to with its learnt feedforward (``placeholder_env``), under the same key, and that
another program has another key. Fast: lowering traces but does not compile (except the twin's reset for real starts).
The slow test runs it end to end against a run without it."""

import dataclasses
import threading

import jax
import numpy as np
import pytest

from gait_mjx.config import apply_overrides
from gait_mjx.envs import feedforward as ff
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import WalkerEnv
from gait_mjx.training.config import default_train_config
from gait_mjx.training.precompile import Precompile, canonical_text, placeholder_env
from gait_mjx.training.quality import make_quality_probe
from gait_mjx.training.run import make_trainer

OVERRIDES = ["env.control.feedforward_iterations=1", "env.control.feedforward_window_s=3",
             "env.control.feedforward_transient_s=1", "env.control.feedforward_check_s=2",
             "ddpg.num_envs=8", "ddpg.batch_size=16", "ddpg.actor_hidden=16", "ddpg.critic_hidden=16",
             "ddpg.steps_per_epoch=2", "ddpg.buffer_size=512", "ddpg.learning_starts=16", "run.mass_scales=0.95,1.0",
             "run.eval_every_epochs=1"]


@pytest.fixture(scope="module")
def setup():
    cfg = apply_overrides(default_train_config(), OVERRIDES).validate()
    subjects = [synthetic_reference("synA"), synthetic_reference("synB", stride_time_s=1.2, speed_mps=1.1)]
    c = cfg.env.control
    shape = (4, 2 * c.feedforward_harmonics + 1)
    rng = np.random.default_rng(0)
    learnt = {s.subject_id: rng.normal(0.0, 5.0, shape) for s in subjects}  # as if the ILC had found these
    real = WalkerEnv(cfg.env, subjects, tuple(cfg.run.mass_scales), feedforward=learnt)
    placeholder = placeholder_env(cfg, subjects)
    return cfg, subjects, real, placeholder


def test_the_placeholders_check_is_the_runs_check(setup, monkeypatch):
    cfg, subjects, real, placeholder = setup
    c = cfg.env.control
    combos = real.feedforward_check_combinations(range(len(subjects)))
    n0, n1 = real.nominal_combination(0), real.nominal_combination(1)
    assert real.uses_feedforward_adaptation  # the named configs adapt: one more slot per subject, plain PD held
    assert combos == [n0] * 2 + [n1] * 2 + [n0, n1]  # 1 iteration + plain PD, then plain PD held
    assert real.combinations[real.nominal_combination(1)] == (1, 1.0)
    twin = real.feedforward_twin()
    reset = jax.jit(twin.reset_with_sys)  # how the env computes the starts it checks from
    starts = [reset(twin.combination_sys(k), jax.random.PRNGKey(0)) for k in combos]
    by_combo = {real.nominal_combination(i): real.feedforward_coeffs[s.subject_id] for i, s in enumerate(subjects)}
    coeffs = np.stack([by_combo[k] for k in combos])
    theirs, their_key = ff.lower_check_keyed(real, combos, None, c.feedforward_check_s, c.feedforward_transient_s,
                                             starts=starts, coeffs=coeffs)  # one lowering for both the text and the key
    ptwin = placeholder.feedforward_twin()
    shape = jax.eval_shape(ptwin.reset_with_sys, ptwin.combination_sys(combos[0]), jax.random.PRNGKey(0))
    ours, our_key = ff.lower_check_keyed(placeholder, combos, shape, c.feedforward_check_s, c.feedforward_transient_s)
    assert ours.as_text() == theirs.as_text()
    assert our_key == their_key  # the key that hands it over without lowering names the same program
    other, other_key = ff.lower_check_keyed(placeholder, combos, shape, c.feedforward_check_s + 1.0, c.feedforward_transient_s)
    assert other.as_text() != theirs.as_text()  # the comparison can fail: a longer check is another program
    assert other_key != their_key
    # the run's lower_check is lower_check_keyed's program (lowered above once, for the program and its key)
    seen = []
    monkeypatch.setattr(ff, "lower_check_keyed", lambda *a: seen.append(a) or ("program", "key"))
    assert ff.lower_check(real, combos, None, 2.0, 1.0, starts=starts, coeffs=coeffs) == "program"
    assert seen == [(real, combos, None, 2.0, 1.0, starts, coeffs)]


def test_the_placeholders_epoch_and_probe_are_the_runs(setup):
    cfg, subjects, real, placeholder = setup
    run_trainer = make_trainer(cfg, subjects, env=real)
    ts = run_trainer.init()
    pl_trainer = make_trainer(cfg, subjects, env=placeholder)
    run_epoch = run_trainer.lower_epoch(ts).as_text()  # lowered once (~12 s), compared twice
    assert pl_trainer.lower_epoch().as_text() == run_epoch
    run_probe = make_quality_probe(cfg, subjects, run_trainer)
    pl_probe = make_quality_probe(cfg, subjects, pl_trainer)
    abstract = pl_trainer.abstract_state()
    assert pl_probe.lower(abstract.actor_params, abstract.normalizer).as_text() == \
        run_probe.lower(ts.actor_params, ts.normalizer).as_text()
    assert pl_trainer.epoch_key() == run_trainer.epoch_key() is not None  # equal keys, and equal programs above
    assert pl_probe.key(abstract.actor_params, abstract.normalizer) == run_probe.key(ts.actor_params, ts.normalizer)
    wider_cfg = apply_overrides(cfg, ["ddpg.actor_hidden=24"]).validate()
    wider = make_trainer(wider_cfg, subjects, env=placeholder_env(wider_cfg, subjects))
    assert wider.lower_epoch().as_text() != run_epoch
    assert wider.epoch_key() != run_trainer.epoch_key()  # another config: another key
    w_probe, w_abs = make_quality_probe(wider_cfg, subjects, wider), wider.abstract_state()
    assert w_probe.key(w_abs.actor_params, w_abs.normalizer) != run_probe.key(ts.actor_params, ts.normalizer)
    longer = make_trainer(apply_overrides(cfg, ["ddpg.steps_per_epoch=3"]).validate(), subjects, env=placeholder)
    assert longer.epoch_key() != run_trainer.epoch_key()  # a static of the program alone (no shape changes)


def test_start_only_where_something_waits(setup):
    cfg, subjects, _, _ = setup
    no_ff = dataclasses.replace(cfg, env=dataclasses.replace(
        cfg.env, control=dataclasses.replace(cfg.env.control, feedforward_iterations=0)))
    assert Precompile.start(no_ff, subjects) is None  # nothing runs before the trainer's own compiles


def test_the_host_can_turn_it_off_and_a_bad_value_says_what_is_expected(setup, monkeypatch):
    from gait_mjx.training.precompile import ENABLE_ENV, enabled_by_env

    cfg, subjects, _, _ = setup
    assert enabled_by_env({ENABLE_ENV: "1"}, cores=2) and not enabled_by_env({ENABLE_ENV: "0"}, cores=16)
    assert enabled_by_env({}, cores=16) and not enabled_by_env({}, cores=2)  # 2 cores: the ILC needs one
    with pytest.raises(ValueError, match="GAIT_MJX_PRECOMPILE='yes': expected 0"):
        enabled_by_env({ENABLE_ENV: "yes"})
    monkeypatch.setenv(ENABLE_ENV, "0")
    assert Precompile.start(cfg, subjects) is None


class _Lowered:
    def __init__(self, text):
        self.text, self.compiled = text, 0

    def as_text(self):
        return self.text

    def compile(self):
        self.compiled += 1
        return f"compiled {self.text}"


def _precompile_with(done):
    pre = Precompile.__new__(Precompile)  # its bookkeeping without the background threads
    pre.timing_s, pre.errors, pre.handed_over, pre.compiled_here = {"epoch": 1.0, "check": 2.0}, {}, [], []
    pre._done, pre._threads, pre.differences, pre.by_key = dict(done), {}, {}, []
    pre.lower_s, pre.ready_at_s, pre.waited_s = {}, {}, {}
    pre._probe_started = threading.Event()
    pre._probe_started.set()
    return pre


def test_compile_hands_over_only_the_same_program_and_only_once():
    pre = _precompile_with({"epoch": (None, "module A", "background A"), "check": (None, "module C", "background C")})
    same, other = _Lowered("module A"), _Lowered("module C'")
    assert pre.compile("epoch", same) == "background A" and same.compiled == 0
    assert pre.compile("check", other) == "compiled module C'" and other.compiled == 1  # another text: compiled here
    again = _Lowered("module A")
    assert pre.compile("epoch", again) == "compiled module A" and again.compiled == 1  # handed over once
    assert pre.handed_over == ["epoch"] and pre.compiled_here == ["check", "epoch"]
    assert pre.compile("probe", _Lowered("module P")) == "compiled module P"  # none in the background
    assert "epoch 1.0 s (handed over)" in pre.summary() and "check 2.0 s (compiled again here)" in pre.summary()
    assert pre.differences == {"check": "line 1: 'module C' | \"module C'\""}  # where the texts parted


def test_an_equal_key_hands_over_without_lowering_and_another_key_falls_back_to_the_text():
    pre = _precompile_with({"epoch": ("key A", "module A", "background A"), "check": ("key C", "module C", "background C"),
                            "probe": ("key P", "module P", "background P")})
    lowerings = []

    def lower(text):
        def f():
            lowerings.append(text)
            return _Lowered(text)
        return f

    assert pre.compile("epoch", lower("module A"), "key A") == "background A" and lowerings == []  # not lowered
    assert pre.compile("check", lower("module C"), "key C'") == "background C" and lowerings == ["module C"]  # the text decides
    assert pre.compile("probe", lower("module P'"), "key P'") == "compiled module P'"  # neither: compiled here
    assert pre.by_key == ["epoch"] and pre.handed_over == ["epoch", "check"] and pre.compiled_here == ["probe"]
    assert "epoch 1.0 s (handed over by key" in pre.summary()


MODULE = """module @jit_f attributes {mhlo.num_partitions = 1 : i32} {
  func.func public @main(%arg0: tensor<3xf32>) -> (tensor<3xf32>) {
    %0 = call @clip_7(%arg0) : (tensor<3xf32>) -> tensor<3xf32>
    %1 = call @where_3(%0) : (tensor<3xf32>) -> tensor<3xf32>
    %2 = call @clip_7(%1) : (tensor<3xf32>) -> tensor<3xf32>
    return %2 : tensor<3xf32>
  }
  func.func private @clip_7(%arg0: tensor<3xf32>) -> tensor<3xf32> {
    %0 = stablehlo.abs %arg0 : tensor<3xf32>
    return %0 : tensor<3xf32>
  }
  func.func private @where_3(%arg0: tensor<3xf32>) -> tensor<3xf32> {
    %0 = stablehlo.negate %arg0 : tensor<3xf32>
    return %0 : tensor<3xf32>
  }
}"""


def test_canonical_text_forgets_how_functions_are_named_and_shared_and_nothing_else():
    renamed = MODULE.replace("clip_7", "clip_9").replace("where_3", "where_4")
    duplicated = MODULE.replace("%2 = call @clip_7(%1)", "%2 = call @clip_8(%1)").replace(
        "  func.func private @where_3", "  func.func private @clip_8(%arg0: tensor<3xf32>) -> tensor<3xf32> {\n"
        "    %0 = stablehlo.abs %arg0 : tensor<3xf32>\n    return %0 : tensor<3xf32>\n  }\n  func.func private @where_3")
    assert "@clip_8" in duplicated and duplicated.count("stablehlo.abs") == 2
    same = canonical_text(_Lowered(MODULE))
    assert canonical_text(_Lowered(renamed)) == same and canonical_text(_Lowered(duplicated)) == same
    for other in (MODULE.replace("stablehlo.negate", "stablehlo.exponential"),  # another helper
                  MODULE.replace("%1 = call @where_3(%0)", "%1 = call @clip_7(%0)"),  # another call
                  MODULE.replace("mhlo.num_partitions = 1", "mhlo.num_partitions = 2")):  # another module
        assert canonical_text(_Lowered(other)) != same


@pytest.mark.slow  # ~3 min on 2 cores: the run with the background compiles, and without, from scratch
def test_a_run_with_background_compiles_takes_them_all_and_computes_the_same(setup, monkeypatch):
    cfg, subjects, _, _ = setup
    monkeypatch.setenv("GAIT_MJX_PRECOMPILE", "1")  # off by default on 2 cores
    pre = Precompile.start(cfg, subjects)
    trainer = make_trainer(cfg, subjects, compiler=pre.compile)  # the real ILC, then the check
    ts, m = trainer.epoch(trainer.init())
    probe = make_quality_probe(cfg, subjects, trainer)
    probe.set_compiler(pre.compile)
    q = probe.evaluate(ts)
    pre.wait()
    assert not pre.errors and sorted(pre.handed_over) == ["check", "epoch", "probe"] and not pre.compiled_here
    assert sorted(pre.by_key) == ["check", "epoch", "probe"]  # none of the run's programs was lowered again
    plain = make_trainer(cfg, subjects)
    for sid, coeffs in trainer.env.feedforward_coeffs.items():  # the same ILC and check, compiled by jit
        np.testing.assert_array_equal(coeffs, plain.env.feedforward_coeffs[sid])
    ts2, m2 = plain.epoch(plain.init())
    for a, b in zip(jax.tree.leaves(ts.actor_params), jax.tree.leaves(ts2.actor_params)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    q2 = make_quality_probe(cfg, subjects, plain).evaluate(ts2)
    assert q.record["quality_pd/hip_rmse_rad"] == q2.record["quality_pd/hip_rmse_rad"]
    assert q.record["quality/knee_rmse_rad"] == q2.record["quality/knee_rmse_rad"]
