"""Issue 15, evaluation side: plain PD never depends on the policy's numbers; sweeps of per-subject runs;
eval/sweep arguments checked before any rollout."""

from __future__ import annotations

import types

import numpy as np
import pytest

from gait_mjx.cli import main
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import WalkerEnv, default_env_config
from gait_mjx.evaluation import rollouts as RO

STEPS = 20


def test_masked_actions_are_exactly_zero_for_pd_slots_whatever_the_policy_outputs():
    acts = np.array([[np.nan, np.inf], [0.5, np.nan], [-np.inf, 0.25]], np.float32)
    mask = np.array([[1.0], [0.0], [1.0]], np.float32)
    out = np.asarray(RO.masked_actions(acts, mask))
    np.testing.assert_array_equal(out[1], [0.0, 0.0])
    np.testing.assert_array_equal(out[[0, 2]], acts[[0, 2]])


@pytest.mark.slow
def test_nan_policy_leaves_plain_pd_untouched():
    env = WalkerEnv(RO.eval_env_config(default_env_config()), [synthetic_reference("syn")], (1.0,))
    nan_act = lambda obs: np.full((obs.shape[0], env.action_size), np.nan, np.float32) + 0.0 * obs[:, :1]
    r = RO.run_rollouts(env, nan_act, STEPS, record_qpos=False)
    pd = r.index("syn", 1.0, "pd")
    assert np.all(np.isfinite(r.signals["torque_nm"][pd])) and np.all(np.isfinite(r.signals["q"][pd]))
    assert not r.signals["done"][pd].any()  # PD stands; a NaN * 0 mask made it 'fall at 0.00 s'
    assert r.signals["done"][r.index("syn", 1.0, "policy")].all()  # the NaN policy itself is flagged


def _per_subject_policy(subjects, action_size):
    """A stand-in of a per-subject TrainedPolicy: ``act`` maps [T, B, obs] (one actor per training) and
    ``subject_act(t)`` one subject's actor, as gait_mjx.training.run.load_trained_policy builds them."""
    import jax
    import jax.numpy as jnp

    T = len(subjects)
    w = jnp.linspace(-0.2, 0.2, T)

    def one(wt, obs):
        return jnp.tanh(wt * jnp.ones((obs.shape[0], action_size)))

    return types.SimpleNamespace(
        per_subject=True, subjects=list(subjects), action_size=action_size,
        act=lambda obs: jax.vmap(one)(w, obs),
        subject_act=lambda t: (lambda obs: one(w[t], obs)),
    )


@pytest.mark.slow
def test_sweep_of_a_per_subject_run_routes_slots_to_their_actors(tmp_path, monkeypatch, capsys):
    """`gait-mjx sweep --run-dir` of a per-subject run (the run loader stubbed with a per-subject policy):
    each slot gets its subject's actor (was: 'vmap got inconsistent sizes', 2 actors against 4 walkers)."""
    import json

    from gait_mjx.evaluation import evaluate as E

    subjects = [synthetic_reference("s0"), synthetic_reference("s1")]
    env = WalkerEnv(RO.eval_env_config(default_env_config()), subjects[:1], (1.0,))
    pol = _per_subject_policy(subjects, env.action_size)
    pol.env_config, pol.observation_size = default_env_config(), env.observation_size
    monkeypatch.setattr(E, "load_run", lambda run_dir: pol)
    out = tmp_path / "sweep"
    assert main(["sweep", "--run-dir", str(tmp_path), "--steps", str(STEPS), "--out", str(out)]) == 0, capsys.readouterr().err
    result = json.loads((out / "sweep.json").read_text())
    rows = result["rows"]
    assert sorted((r["subject"], r["controller"]) for r in rows) == [("s0", "pd"), ("s0", "policy"), ("s1", "pd"), ("s1", "policy")]
    # the gain rule judges plain PD's one gain set; rollouts this short keep no stable cycle, so none qualifies
    (only,) = result["gain_rule"]["sets"]
    assert result["gain_rule"]["best"] is None and "without a stable cycle" in only["why_not"] and only["walkers"] == 2
    assert "## The gain rule" in (out / "sweep.md").read_text()


@pytest.mark.parametrize("argv,text", [
    (["--steps", "0"], "--steps"),
    (["--keep-cycles", "0"], "--keep-cycles"),
    (["--transient-cycles", "-1"], "--transient-cycles"),
])
def test_eval_and_sweep_numbers_are_checked_first(tmp_path, capsys, argv, text):
    for cmd in (["eval", "--run-dir", str(tmp_path / "missing")], ["sweep"]):
        assert main(cmd + argv) == 2
        err = capsys.readouterr().err
        assert text in err and "no such run folder" not in err


def test_eval_out_that_is_a_file_is_refused_before_loading(tmp_path, capsys):
    f = tmp_path / "out"
    f.write_text("keep")
    assert main(["eval", "--run-dir", str(tmp_path / "missing"), "--out", str(f)]) == 2
    err = capsys.readouterr().err
    assert "--out" in err and "is a file" in err and f.read_text() == "keep"


def test_eval_refuses_to_overwrite_an_existing_report_folder(tmp_path, capsys):
    from gait_mjx.evaluation.cli import check_out_dir

    out = tmp_path / "eval"
    check_out_dir(out, overwrite=False)  # absent: fine
    out.mkdir()
    check_out_dir(out, overwrite=False)  # empty: fine
    (out / "metrics.json").write_text("{}")
    with pytest.raises(ValueError, match="already holds.*--overwrite"):
        check_out_dir(out, overwrite=False)
    check_out_dir(out, overwrite=True)


@pytest.mark.slow
@pytest.mark.parametrize("per_subject", [False, True])
def test_sweep_and_eval_on_both_kinds_of_run(tmp_path, capsys, per_subject):
    """`gait-mjx train` (one short epoch, two subjects, shared or per-subject actors), then `sweep` and `eval`
    of that run folder: both work on both kinds (a per-subject sweep was 'vmap got inconsistent sizes')."""
    import json

    run = tmp_path / "run"
    argv = ["train", "--config", "cpu", "--subjects", "2014001", "2014007", "--run-dir", str(run), "--no-progress",
            "--set", "ddpg.num_envs=4", "--set", "ddpg.steps_per_epoch=10", "--set", "ddpg.buffer_size=1000",
            "--set", "ddpg.learning_starts=40", "--set", "ddpg.batch_size=16", "--set", "ddpg.actor_hidden=16",
            "--set", "ddpg.critic_hidden=16", "--set", "run.total_env_steps=40"]
    assert main(argv + (["--per-subject"] if per_subject else [])) == 0, capsys.readouterr().err
    assert main(["sweep", "--run-dir", str(run), "--steps", "20", "--kp-scales", "1.0", "0.8"]) == 0, capsys.readouterr().err
    rows = json.loads((run / "sweep" / "sweep.json").read_text())["rows"]
    assert sorted({(r["subject"], r["controller"]) for r in rows}) == [
        ("2014001", "pd"), ("2014001", "policy"), ("2014007", "pd"), ("2014007", "policy")]
    assert len(rows) == 2 * 2 * 2
    assert main(["eval", "--run-dir", str(run), "--no-heldout", "--mass-scales", "1.0", "--transient-cycles", "0",
                 "--keep-cycles", "1", "--steps", "20", "--videos", "0", "--no-figures"]) == 0, capsys.readouterr().err
    assert (run / "eval" / "metrics.json").is_file()
