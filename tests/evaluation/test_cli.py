"""Bad input gives one clear line, not a traceback."""

import json

import pytest

from gait_mjx.cli import main
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import default_env_config
from gait_mjx.evaluation import evaluate as E
from gait_mjx.evaluation.rollouts import zero_policy


def _run(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err
    return rc, err


def test_eval_run_folder_without_checkpoint(tmp_path, capsys):
    (tmp_path / "config.json").write_text("{}")
    rc, err = _run(["eval", "--run-dir", str(tmp_path)], capsys)
    assert rc == 2 and "no checkpoint" in err and str(tmp_path) in err and "Traceback" not in err
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "7").mkdir()  # an empty step folder is no checkpoint either
    rc, err = _run(["eval", "--run-dir", str(tmp_path)], capsys)
    assert rc == 2 and "no checkpoint" in err


def test_eval_missing_run_folder(tmp_path, capsys):
    rc, err = _run(["eval", "--run-dir", str(tmp_path / "nope")], capsys)
    assert rc == 2 and "no such run folder" in err


@pytest.mark.parametrize("cmd", ["eval", "sweep"])
def test_mass_scale_zero_or_below(tmp_path, capsys, cmd):
    for bad in ("0", "-0.1"):
        rc, err = _run([cmd, "--run-dir", str(tmp_path), "--mass-scales", "1.0", bad], capsys)
        assert rc == 2 and "must be > 0" in err and bad in err


def test_policy_that_cannot_take_the_subjects_observations():
    s = synthetic_reference("x")
    pol = E.SimplePolicy(act=zero_policy(4), observation_size=30, env_config=default_env_config(), subjects=[s])
    with pytest.raises(E.EvaluationError, match=r"observations of size 34, the policy takes 30"):
        E.evaluate(pol, [s], ["x"], mass_scales=(1.0,), n_steps=5, video=0)


def test_unknown_subject_ids(tmp_path):
    from gait_mjx.data.reference import save_references

    s = synthetic_reference("x")
    pol = E.SimplePolicy(act=zero_policy(4), observation_size=34, env_config=default_env_config(), subjects=[s])
    with pytest.raises(E.EvaluationError, match=r"\['nobody'\] are not among the run's training subjects"):
        E.select_subjects(pol, None, ["nobody"], None)
    ref = tmp_path / "ref.json"
    save_references(ref, [synthetic_reference("h1"), synthetic_reference("h2")])
    subjects, trained, _ = E.select_subjects(pol, None, None, ref)  # held-out file adds its subjects
    assert [t.subject_id for t in subjects] == ["x", "h1", "h2"] and trained == ["x"]
    subjects, _, _ = E.select_subjects(pol, ref, ["h2"], None)
    assert [t.subject_id for t in subjects] == ["h2"]
    with pytest.raises(ValueError, match="not found"):
        E.select_subjects(pol, ref, ["zz"], None)


def test_per_subject_policy_routes_each_slot_to_its_subjects_actor():
    import types

    import jax.numpy as jnp
    import numpy as np

    from gait_mjx.evaluation.rollouts import RolloutError, policy_act_factory

    subs = [synthetic_reference("s0"), synthetic_reference("s1")]
    pol = types.SimpleNamespace(per_subject=True, subjects=subs, action_size=2,
                                subject_act=lambda t: (lambda obs: jnp.full((obs.shape[0], 2), float(t + 1))))
    act = policy_act_factory(pol)(["s1", "s0", "s1"])
    np.testing.assert_array_equal(np.asarray(act(jnp.zeros((3, 5)), jnp.arange(3)))[:, 0], [2.0, 1.0, 2.0])
    # a block of rows (blocked_rollout_scan): each row's slot picks the actor, padding rows repeat a slot
    np.testing.assert_array_equal(np.asarray(act(jnp.zeros((4, 5)), jnp.asarray([1, 2, 2, 0])))[:, 0], [1.0, 2.0, 2.0, 2.0])
    with pytest.raises(RolloutError, match="one actor per subject"):
        policy_act_factory(pol)(["s0", "held_out"])
    shared = types.SimpleNamespace(per_subject=False, act=lambda obs: obs[:, :2] + 7.0)
    np.testing.assert_array_equal(np.asarray(policy_act_factory(shared)(["anything"])(jnp.zeros((2, 5)), jnp.asarray([0, 0]))),
                                  np.full((2, 2), 7.0))


def test_checkpoint_folders(tmp_path):
    ck = tmp_path / "checkpoints"
    (ck / "3").mkdir(parents=True)
    (ck / "3" / "state").mkdir()
    (ck / "12.orbax-checkpoint-tmp-99").mkdir()
    (ck / "12.orbax-checkpoint-tmp-99" / "x").mkdir()
    (ck / "20").mkdir()  # empty: an interrupted save
    assert [p.name for p in E.find_checkpoints(tmp_path)] == ["3"]


@pytest.mark.slow
def test_eval_after_a_tiny_training_run(tmp_path, capsys):
    """`gait-mjx train` (a few thousand steps) then `gait-mjx eval --run-dir`: report, metrics.json, figures."""
    from gait_mjx.evaluation.report import check_schema

    run = tmp_path / "run"
    rc = main(["train", "--config", "cpu", "--subjects", "2014001", "--run-dir", str(run), "--no-progress",
               "--set", "run.total_env_steps=3200", "--set", "ddpg.learning_starts=1000"])
    assert rc == 0, capsys.readouterr().err
    rc = main(["eval", "--run-dir", str(run), "--no-heldout", "--mass-scales", "0.95", "1.0",
               "--transient-cycles", "0", "--keep-cycles", "1", "--steps", "150", "--videos", "0"])
    out = capsys.readouterr()
    assert rc == 0, out.err
    doc = json.loads((run / "eval" / "metrics.json").read_text())
    assert check_schema(doc) == [] and list(doc["subjects"]) == ["2014001"]
    assert (run / "eval" / "report.md").is_file() and (run / "eval" / "figures" / "2014001_joints.png").is_file()
    assert "2014001" in out.out  # the summary table
