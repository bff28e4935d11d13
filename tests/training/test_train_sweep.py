"""Vmapped sweeps: one program equals separate single runs per member; the plan; bad input before compiling."""

import dataclasses
import json

import jax
import numpy as np
import pytest

from gait_mjx.agents.ddpg.config import DDPGConfig
from gait_mjx.agents.ddpg.toy_env import PointMassEnv, gain_randomization
from gait_mjx.agents.ddpg.train import DDPGTrainer
from gait_mjx.cli import main as cli_main
from gait_mjx.config import ConfigError
from gait_mjx.configs import build_config
from gait_mjx.training.sweep import SweepError, check_fits, member_rows, plan_sweep, plot_quality, write_summary, write_tables

CFG = DDPGConfig(num_envs=4, steps_per_epoch=8, batch_size=16, buffer_size=300, learning_starts=16, updates_per_step=2,
                 actor_hidden=(16,), critic_hidden=(16,), return_window=8, tau=5e-3, critic_lr=1e-3)


def test_two_values_x_two_seeds_in_one_program_equal_four_single_runs():
    lrs, seeds = [1e-3, 1e-3, 3e-3, 3e-3], [0, 1, 0, 1]
    fn = gain_randomization(4)
    sweep = DDPGTrainer(PointMassEnv(), CFG, 15, randomization_fns=fn, hparams={"critic_lr": lrs, "tau": [5e-3, 5e-3, 1e-2, 1e-2]})
    assert sweep.num_trainings == 4 and sweep.batched
    ts = sweep.init(seeds=seeds)
    for _ in range(3):
        ts, mb = sweep.epoch(ts)
    assert sweep._epoch._cache_size() == 1  # one compiled program for the 4 trainings
    singles = {}
    for i, (lr, s) in enumerate(zip(lrs, seeds)):
        tau = [5e-3, 5e-3, 1e-2, 1e-2][i]
        if (lr, tau) not in singles:  # one compiled single run per value; seeds reuse it
            singles[lr, tau] = DDPGTrainer(PointMassEnv(), dataclasses.replace(CFG, critic_lr=lr, tau=tau), 15, randomization_fns=fn)
        single = singles[lr, tau]
        t1 = single.init(seed=s)
        for _ in range(3):
            t1, m1 = single.epoch(t1)
        # traced hyper-parameters round like constants up to float32 rounding
        for a, b in zip(jax.tree.leaves(jax.tree.map(lambda x: x[i], ts.critic_params)), jax.tree.leaves(t1.critic_params)):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-4, atol=1e-6)
        np.testing.assert_allclose(float(mb["critic_loss"][i]), float(m1["critic_loss"]), rtol=1e-4)
        np.testing.assert_allclose(ts.env_state.obs[i], t1.env_state.obs, rtol=1e-4, atol=1e-5)
    # different values and seeds do train differently
    assert not np.allclose(ts.env_state.obs[0], ts.env_state.obs[1])
    assert not np.allclose(np.asarray(jax.tree.leaves(ts.critic_params)[0][0]), np.asarray(jax.tree.leaves(ts.critic_params)[0][2]))


def test_plan_vmaps_scalars_and_runs_shape_keys_apart():
    cfg = build_config("cpu", ["run.eval_every_epochs=2"])
    plan = plan_sweep(cfg, ["ddpg.critic_lr=1e-3,3e-3", "ddpg.batch_size=64,128", "ddpg.noise.sigma=0.1,0.2"], seeds=2)
    assert len(plan.programs) == 2 and [len(p.members) for p in plan.programs] == [8, 8]
    p1 = plan.programs[1]
    assert p1.config.ddpg.batch_size == 128 and p1.overrides == ("ddpg.batch_size=128",)
    assert p1.hparams["critic_lr"] == [1e-3, 1e-3, 1e-3, 1e-3, 3e-3, 3e-3, 3e-3, 3e-3]
    assert p1.hparams["noise.sigma"][:4] == [0.1, 0.1, 0.2, 0.2] and [m.seed for m in p1.members][:2] == [0, 1]
    assert plan_sweep(cfg, [], seeds=3).programs[0].members[2].seed == 2


@pytest.mark.parametrize("items, seeds, match", [
    (["ddpg.critic_lr=abc"], None, "ddpg.critic_lr"),
    (["ddpg.nope=1,2"], None, "ddpg.nope"),
    (["ddpg.tau="], None, "ddpg.tau"),
    (["ddpg.tau=1e-3,,2e-3"], None, "ddpg.tau"),
    (["ddpg.tau"], None, "KEY=V1"),
    (["ddpg.tau=2.0"], None, "ddpg.tau"),  # out of range for its key
    (["ddpg.tau=1e-3", "ddpg.tau=2e-3"], None, "twice"),
    (["ddpg.seed=1,2"], None, "--seeds"),
    ([], 0, "--seeds"),
])
def test_bad_sweeps_are_one_line_errors(items, seeds, match):
    with pytest.raises(ConfigError, match=match) as e:
        plan_sweep(build_config("cpu"), items, seeds)
    assert "\n" not in str(e.value)


def test_bad_sweep_from_the_cli_writes_nothing(tmp_path, capsys):
    run = tmp_path / "sw"
    assert cli_main(["train", "--config", "cpu", "--run-dir", str(run), "--sweep", "ddpg.critic_lr=1e-3,x"]) != 0
    err = capsys.readouterr().err
    assert "ddpg.critic_lr" in err and len(err.strip().splitlines()) == 1
    assert not run.exists()


def test_a_program_too_large_for_the_device_is_refused():
    t = DDPGTrainer(PointMassEnv(), CFG, 15, hparams={"tau": [5e-3] * 3})
    (size,) = check_fits([t], None)
    assert size > 3 * 300 * 4  # three buffers at least
    with pytest.raises(SweepError, match="GiB"):
        check_fits([t], int(size))  # no headroom


def test_table_and_figure_from_program_logs(tmp_path):
    cfg = build_config("cpu", ["run.eval_every_epochs=2"])
    plan = plan_sweep(cfg, ["ddpg.critic_lr=1e-3,3e-3"])
    d = tmp_path / "program_0"
    d.mkdir()
    per = {"quality/hip_rmse_rad": [0.05, 0.02], "quality/knee_rmse_rad": [0.05, 0.03], "quality/falls": [0, 0],
           "episode_return": [10.0, 20.0]}
    recs = [{"epoch": 2, "env_steps": 100, "wall_s": 5.0, "quality/wall_s": 6.0, "setup_s": 2.0, "quality/hip_rmse_rad": 0.035,
             "per_training": per}]
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    rows = member_rows(plan, [d])
    assert [r["time_to_quality_s"] for r in rows] == [None, 8.0] and rows[1]["final_episode_return"] == 20.0
    md, js = write_tables(tmp_path, plan, rows, {})
    assert "ddpg.critic_lr" in md.read_text() and json.loads(js.read_text())["members"][1]["values"]["ddpg.critic_lr"] == 3e-3
    assert plot_quality(tmp_path, plan, rows).is_file()
    assert md.read_text().splitlines()[-1].endswith("| - | - | - / - |")  # a log from before the torque-rate count

    # each member's torque rate and its count of subjects smoother than plain PD, from its per-training lists
    recs[0]["per_training"].update({"quality/torque_rate_rms": [812.5, 790.25], "quality/smoother_than_pd": [4.0, 5.0]})
    recs[0].update({"quality/walkers": 5.0, "quality/smoother_than_pd": 4.5})
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    rows = member_rows(plan, [d])
    assert [(r["final"]["torque_rate_rms"], r["final"]["smoother_than_pd"]) for r in rows] == [(812.5, 4.0), (790.25, 5.0)]
    md, _ = write_tables(tmp_path, plan, rows, {})
    assert [ln.split("|")[-4:-2] for ln in md.read_text().splitlines()[-2:]] == [[" 812.5 ", " 4 of 5 "], [" 790.2 ", " 5 of 5 "]]
    table = [ln for ln in md.read_text().splitlines() if ln.startswith("|")]
    assert len({ln.count("|") for ln in table}) == 1  # header, separator and rows have as many cells

    # with run.eval_mass_scales: each member's worst change at +-5 % link mass, from its per-training lists
    recs[0]["per_training"].update({"quality/mass_worst_hip_pct": [7.25, 9.5], "quality/mass_worst_knee_pct": [3.0, 4.125]})
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in recs))
    rows = member_rows(plan, [d])
    assert [(r["final"]["mass_worst_hip_pct"], r["final"]["mass_worst_knee_pct"]) for r in rows] == [(7.25, 3.0), (9.5, 4.125)]
    md, _ = write_tables(tmp_path, plan, rows, {})
    assert [ln.split("|")[-2] for ln in md.read_text().splitlines()[-2:]] == [" 7.2 / 3.0 ", " 9.5 / 4.1 "]

    # a seeds-only sweep (no keys): no empty key column, every line as many cells
    seeds = plan_sweep(cfg, [], seeds=2)
    md, _ = write_tables(tmp_path, seeds, member_rows(seeds, [d]), {})
    table = [ln for ln in md.read_text().splitlines() if ln.startswith("|")]
    assert len({ln.count("|") for ln in table}) == 1 and "|  |" not in table[0]


def test_the_tables_after_each_program_keep_what_a_cut_off_sweep_finished(tmp_path):
    # written after every program: cut off during program 1, sweep.json lists program 0's members and says so
    cfg = build_config("cpu", ["run.eval_every_epochs=2"])
    plan = plan_sweep(cfg, ["ddpg.batch_size=64,128"], seeds=2)
    assert len(plan.programs) == 2
    d = tmp_path / "program_0"
    d.mkdir()
    per = {"quality/hip_rmse_rad": [0.02, 0.03], "quality/knee_rmse_rad": [0.02, 0.03], "quality/falls": [0, 0]}
    (d / "metrics.jsonl").write_text(json.dumps({"epoch": 2, "env_steps": 100, "quality/wall_s": 3.0, "quality/hip_rmse_rad": 0.025, "per_training": per}) + "\n")
    done = [{"state_bytes": 1, "wall_s": 4.0, "dir": str(d)}]
    md, js, _ = write_summary(tmp_path, plan, cfg, done, "cpu")
    doc = json.loads(js.read_text())
    assert (doc["programs_planned"], doc["complete"], [p["index"] for p in doc["programs"]]) == (2, False, [0])
    assert [(m["program"], m["seed"], m["final"]["hip_rmse_rad"]) for m in doc["members"]] == [(0, 0, 0.02), (0, 1, 0.03)]
    assert len([ln for ln in md.read_text().splitlines() if ln.startswith("| 0 |")]) == 2
    assert not list(tmp_path.glob(".sweep*"))  # no temporary left beside the tables
    d1 = tmp_path / "program_1"
    d1.mkdir()
    (d1 / "metrics.jsonl").write_text(json.dumps({"epoch": 2, "env_steps": 100, "quality/wall_s": 3.0, "quality/hip_rmse_rad": 0.025, "per_training": per}) + "\n")
    _, js, _ = write_summary(tmp_path, plan, cfg, done + [{"state_bytes": 1, "wall_s": 4.0, "dir": str(d1)}], "cpu")
    doc = json.loads(js.read_text())
    assert doc["complete"] and [m["program"] for m in doc["members"]] == [0, 0, 1, 1]
