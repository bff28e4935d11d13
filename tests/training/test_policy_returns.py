"""experiments/policy_returns.py on a tiny training run: per-walker returns add up from the reward terms."""

import pytest

from experiments import policy_returns


@pytest.mark.slow
def test_returns_are_the_sum_of_the_reward_terms_and_pd_ignores_the_actor(tmp_path, capsys):
    from gait_mjx.cli import main

    run = tmp_path / "run"
    rc = main(["train", "--config", "cpu", "--subjects", "2014019", "--run-dir", str(run), "--no-progress",
               "--set", "run.total_env_steps=3200", "--set", "ddpg.learning_starts=1000",
               "--set", "env.episode_length_s=2.0"])
    assert rc == 0, capsys.readouterr().err
    res = policy_returns.episode_returns(run, ["pd", "0", "0.5"])
    n = len(res["walkers"])
    assert n >= 1 and all(w["subject"] == "2014019" for w in res["walkers"])
    for name, c in res["controllers"].items():
        assert len(c["returns"]) == n
        # the episode return is the sum of the seven signed terms (both masked once the walker falls)
        assert sum(c["terms_mean"].values()) == pytest.approx(c["mean"], rel=1e-3, abs=1e-2), name
    # noise changes the actor's episode; the PD (zero residual) is not the actor
    assert res["controllers"]["actor_sigma_0.5"]["returns"] != res["controllers"]["actor_sigma_0"]["returns"]
    assert res["controllers"]["pd"]["returns"] != res["controllers"]["actor_sigma_0"]["returns"]
