"""In-training quality: the probe's numbers are gait-mjx eval's, the stop rule, bad settings (fast: a
short rollout of two synthetic subjects, one compiled probe shared by the tests)."""

import dataclasses
import math

import jax
import numpy as np
import pytest

from gait_mjx.agents.ddpg.networks import init_stats, make_networks, update_stats
from gait_mjx.config import ConfigError, apply_overrides
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import WalkerEnv
from gait_mjx.evaluation.metrics import CycleConfig
from gait_mjx.evaluation.rollouts import eval_env_config
from gait_mjx.training.config import default_train_config
from gait_mjx.training.quality import QualityProbe, QualityTarget, check_quality_config, reached

CYCLES = CycleConfig(transient_cycles=0, keep_cycles=2)
STEPS = 330  # 3.3 s at 100 Hz: 2 cycles of the ~1 s strides (longer rollouts drift apart chaotically: see quality.py)


# a short ILC (1 iteration over 2 s, no MJX check) instead of the named config's 16 over 10 s and a 20 s check (~45 s
# here): the probe still runs its policy slots with a learnt feedforward and its plain-PD slots without, as in a run
FAST_FEEDFORWARD = ["env.control.feedforward_iterations=1", "env.control.feedforward_window_s=2",
                    "env.control.feedforward_transient_s=1", "env.control.feedforward_check_s=0"]


@pytest.fixture(scope="module")
def setup():  # builds the probe; it compiles at its first evaluation
    cfg = apply_overrides(default_train_config(), FAST_FEEDFORWARD)
    subjects = [synthetic_reference("synA"), synthetic_reference("synB", stride_time_s=1.2, speed_mps=1.1)]
    # x0.95 beside the nominal mass (run.eval_mass_scales): the headline numbers stay the nominal walkers'
    env = WalkerEnv(eval_env_config(cfg.env), subjects, (1.0, 0.95))
    nets = make_networks(env.observation_size, env.action_size, (32,), (32,), actor_last_layer_scale=0.05)
    params = nets.actor_init(jax.random.PRNGKey(1))
    stats = update_stats(init_stats(env.observation_size), jax.random.normal(jax.random.PRNGKey(2), (64, env.observation_size)))
    probe = QualityProbe(env, nets.actor_apply, 1, [[0, 1]], True, n_steps=STEPS, cycles=CYCLES,
                         target=QualityTarget(10.0, 10.0))
    ts = type("TS", (), {"actor_params": params, "normalizer": stats})()
    return cfg, subjects, nets, params, stats, probe, ts


@pytest.mark.slow  # ~100 s on 2 cores (evaluate's own rollout compile); the loop test below uses the probe fast
def test_probe_equals_gait_mjx_eval_for_the_same_actor(setup):
    from gait_mjx.evaluation.evaluate import SimplePolicy, evaluate

    cfg, subjects, nets, params, stats, probe, ts = setup
    q = q_pd = probe.evaluate(ts)
    pol = SimplePolicy(act=lambda obs: nets.actor_apply(stats, params, obs), observation_size=probe.env.observation_size,
                       env_config=cfg.env, subjects=subjects)
    res = evaluate(pol, subjects, [s.subject_id for s in subjects], mass_scales=(1.0,), cycles=CYCLES, figures=False,
                   video=0, n_steps=STEPS, log=lambda _: None)
    kept = 0
    for ctrl, qq, prefix in (("policy", q, "quality"), ("pd", q_pd, "quality_pd")):
        for sid in ("synA", "synB"):
            m = res["subjects"][sid][ctrl]
            kept += m["cycles"]["kept"] if ctrl == "policy" else 0
            for j in ("hip", "knee"):
                ev = math.nan if m["rmse_rad"][j] is None else m["rmse_rad"][j][0]
                if ctrl == "pd":  # no actor: the same program on the same walkers, the same bits
                    assert qq.record[f"{prefix}/{sid}/{j}_rmse_rad"] == ev or (math.isnan(ev) and math.isnan(qq.record[f"{prefix}/{sid}/{j}_rmse_rad"]))
                else:  # the evaluation bakes the actor in as a constant: last-bit differences grow in the walk
                    np.testing.assert_allclose(qq.record[f"{prefix}/{sid}/{j}_rmse_rad"], ev, rtol=1e-2)
            assert qq.record[f"{prefix}/{sid}/fell"] == float(m["fell"])
        for j in ("hip", "knee"):  # the evaluation's overall skips subjects without cycles, the probe's is NaN then
            ev = [res["subjects"][sid][ctrl]["rmse_rad"][j] for sid in ("synA", "synB")]
            ev = np.mean([math.nan if v is None else v[0] for v in ev])
            np.testing.assert_allclose(qq.record[f"{prefix}/{j}_rmse_rad"], ev, rtol=1e-2 if ctrl == "policy" else 1e-12)
        assert qq.record[f"{prefix}/falls"] == res["overall"][ctrl]["falls"]
    assert kept >= 1  # the comparison is about numbers, not only Nones
    # the residual does something, and the PD reference shares the compiled program
    assert q.record["quality/hip_rmse_rad"] != q_pd.record["quality_pd/hip_rmse_rad"]
    assert probe._program._cache_size() == 1


def test_every_evaluation_counts_the_subjects_smoother_than_plain_pd(setup):
    from gait_mjx.training.quality import smoother_than_pd, torque_rate_of

    *_, probe, ts = setup
    q = probe.evaluate(ts)
    pol = [s["metrics"] for s in q.slots]
    assert q.record["quality/walkers"] == 2.0
    rates = [torque_rate_of(m) for m in pol]
    if all(np.isfinite(rates)):
        np.testing.assert_allclose(q.record["quality/torque_rate_rms"], np.mean(rates), rtol=1e-12)
    for sid, m in zip(("synA", "synB"), pol):
        assert q.record[f"quality/{sid}/torque_rate_rms"] == torque_rate_of(m) or np.isnan(torque_rate_of(m))
    pd_rates = [q.record[f"quality_pd/{sid}/torque_rate_rms"] for sid in ("synA", "synB")]
    assert all(np.isfinite(pd_rates)) and all(r > 0 for r in pd_rates)  # plain PD keeps its cycles here
    expect = sum(a < b for a, b in zip(rates, pd_rates))
    assert q.record["quality/smoother_than_pd"] == float(expect)
    # the count without PD's own numbers in the record is the same (PD runs in the rollout either way)
    assert probe.evaluate(ts, pd=False).record["quality/smoother_than_pd"] == float(expect)
    # the count itself: slot by slot, strictly below, a walker without cycles never counts
    rough, calm, none = {"torque_rate_rms": {"all": 900.0}}, {"torque_rate_rms": {"all": 800.0}}, {"torque_rate_rms": {"all": None}}
    assert smoother_than_pd([calm, rough, calm], [rough, calm, calm]) == 1.0
    assert smoother_than_pd([none, calm], [rough, none]) == 0.0


def test_the_mass_scales_give_the_worst_change_of_the_evaluations_robustness_goal(setup):
    from gait_mjx.evaluation.metrics import change_pct, mean_rmse

    *_, probe, ts = setup
    assert [s["mass_scale"] for s in probe.slots] == [1.0, 1.0] and [s["mass_scale"] for s in probe.mass_slots] == [0.95, 0.95]
    assert {s["row"] for s in probe.slots + probe.mass_slots} == set(range(probe.n_rows)) and probe.n_rows == 4
    q = probe.evaluate(ts)
    sig = probe.signals(ts.actor_params, ts.normalizer)
    for prefix, off in (("quality", 0), ("quality_pd", probe.n_rows)):
        nom, light = probe.metrics(sig, off), probe.metrics(sig, off, probe.mass_slots)
        assert [s["subject_id"] for s in probe.mass_slots] == [s["subject_id"] for s in probe.slots]
        for j in ("hip", "knee"):
            changes = [change_pct(mean_rmse(b, j), mean_rmse(a, j)) for a, b in zip(nom, light)]
            finite = [c for c in changes if c is not None and np.isfinite(c)]
            assert finite and any(c != 0 for c in finite)  # the lighter walkers track differently
            assert q.record[f"{prefix}/mass_worst_{j}_pct"] == max(finite)
        assert q.record[f"{prefix}/mass_falls"] == float(sum(bool(m["fell"]) for m in light))
    # the headline stays the nominal walkers' (what the stop target and the smoothness count read)
    nominal = probe.metrics(sig)
    assert q.record["quality/synA/hip_rmse_rad"] == mean_rmse(nominal[0], "hip") or np.isnan(q.record["quality/synA/hip_rmse_rad"])


def test_eval_mass_scales_must_hold_the_nominal_one():
    cfg = default_train_config()
    assert apply_overrides(cfg, ["run.eval_mass_scales=0.95,1,1.05"]).validate().run.eval_mass_scales == (0.95, 1.0, 1.05)
    for bad in ("0.95,1.05", "1,1", "1,2"):
        with pytest.raises(ConfigError, match="run.eval_mass_scales"):
            apply_overrides(cfg, [f"run.eval_mass_scales={bad}"]).validate()


def test_target_reached_needs_both_joints_and_no_fall():
    t = QualityTarget(0.028, 0.035)
    assert reached({"hip_rmse_rad": 0.02, "knee_rmse_rad": 0.03, "falls": 0.0}, t)
    assert not reached({"hip_rmse_rad": 0.02, "knee_rmse_rad": 0.036, "falls": 0.0}, t)
    assert not reached({"hip_rmse_rad": 0.02, "knee_rmse_rad": 0.03, "falls": 1.0}, t)
    assert not reached({"hip_rmse_rad": math.nan, "knee_rmse_rad": 0.03, "falls": 0.0}, t)  # no stable cycle
    assert not reached({"hip_rmse_rad": 0.0, "knee_rmse_rad": 0.0, "falls": 0.0}, QualityTarget())  # no target
    assert reached({"hip_rmse_rad": 0.02, "knee_rmse_rad": 9.0, "falls": 0.0}, QualityTarget(0.028, None))


def test_loop_logs_pd_and_quality_and_stops_at_the_target(setup, tmp_path):
    """The loop on a toy trainer with a stand-in probe: PD at the start, quality every 2 epochs, stop when reached."""
    import json

    from gait_mjx.agents.ddpg.config import DDPGConfig
    from gait_mjx.agents.ddpg.toy_env import PointMassEnv
    from gait_mjx.agents.ddpg.train import DDPGTrainer
    from gait_mjx.training.checkpoint import Checkpointer
    from gait_mjx.training.logging import RunLogger
    from gait_mjx.training.loop import Budget, train_loop

    *_, probe, _ = setup
    target = QualityTarget(0.028, 0.035)

    class StandIn:  # the probe's summary over canned walker metrics: unreached at the 1st evaluation, reached at the 2nd
        calls = 0
        pd_calls = 0

        def evaluate(self, ts, pd=True):
            self.calls += 1
            self.pd_calls += int(pd)
            v = 0.02 if self.calls >= 2 else 0.1
            m = {"rmse_rad": {"hip": [v, 0.0], "knee": [v, 0.0]}, "fell": False}
            saved, probe.target = probe.target, target
            try:
                q = probe.summarize([m, m], "quality")
                if pd:
                    q.record.update(probe.summarize([m, m], "quality_pd").record)
                return q
            finally:
                probe.target = saved

    cfg = DDPGConfig(num_envs=4, steps_per_epoch=5, batch_size=16, buffer_size=300, learning_starts=16,
                     actor_hidden=(8,), critic_hidden=(8,), return_window=8)
    trainer = DDPGTrainer(PointMassEnv(), cfg, episode_length=15)
    ck = Checkpointer(tmp_path, 2, True)
    log = RunLogger(tmp_path, progress=False)
    stand_in = StandIn()
    res = train_loop(trainer, trainer.init(), ck, log, Budget(total_env_steps=10**9), start_epoch=0, log_every=100,
                     checkpoint_every=0, quality=stand_in, eval_every=2, setup_s=1.5)
    log.close()
    ck.close()
    rows = [json.loads(x) for x in (tmp_path / "metrics.jsonl").read_text().splitlines()]
    assert res.finished and "quality target reached" in res.reason and res.epoch == 4
    assert [r["epoch"] for r in rows] == [2, 4]  # logged at every evaluation even with log_every=100
    assert rows[0]["quality_pd/hip_rmse_rad"] == 0.1 and rows[0]["quality/hip_rmse_rad"] == 0.1
    assert rows[0]["quality/reached"] == 0.0 and "device" in rows[0]
    assert rows[1]["quality/reached"] == 1.0 and rows[1]["setup_s"] == 1.5 and rows[1]["quality/wall_s"] >= rows[1]["wall_s"]
    # plain PD comes from the first evaluation's rollout (PD runs beside the actor): no evaluation before the loop
    assert (stand_in.calls, stand_in.pd_calls) == (2, 1) and "quality_pd/hip_rmse_rad" not in rows[1]

    # without evaluations in the loop, plain PD's quality is evaluated once at the start and logged first
    once = StandIn()
    (tmp_path / "once").mkdir()
    log = RunLogger(tmp_path / "once", progress=False)
    ck = Checkpointer(tmp_path / "once", 2, True)
    train_loop(trainer, trainer.init(), ck, log, Budget(total_env_steps=2 * 4 * 5), start_epoch=0, log_every=1,
               checkpoint_every=0, quality=once, eval_every=0)
    log.close()
    ck.close()
    rows = [json.loads(x) for x in (tmp_path / "once" / "metrics.jsonl").read_text().splitlines()]
    assert (once.calls, once.pd_calls) == (1, 1) and rows[0]["quality_pd/hip_rmse_rad"] == 0.1
    assert "quality/hip_rmse_rad" not in rows[0] and "quality_pd/hip_rmse_rad" not in rows[1]


def test_bad_quality_settings_are_one_line_errors():
    cfg = default_train_config()
    check_quality_config(cfg.run)
    for over, key in ((["run.eval_every_epochs=-1"], "run.eval_every_epochs"),
                      (["run.stop_hip_rmse_rad=0.028"], "run.stop_hip_rmse_rad"),
                      (["run.eval_every_epochs=5", "run.stop_knee_rmse_rad=-1"], "run.stop_knee_rmse_rad")):
        with pytest.raises(ConfigError, match=key):
            check_quality_config(apply_overrides(cfg, over).run)


@pytest.mark.slow  # a third compiled rollout (~60 s on the CPU)
def test_per_subject_probe_evaluates_each_training_on_its_own_subject(setup):
    import jax.numpy as jnp

    cfg, subjects, nets, params, stats, probe, ts = setup
    last = sorted(params["params"])[-1]
    # a saturated constant residual (+1 on every joint): unlike the small random actor's sign flip, it changes the gait
    flip = {"params": {**params["params"], last: {"kernel": jnp.zeros_like(params["params"][last]["kernel"]),
                                                  "bias": jnp.full_like(params["params"][last]["bias"], 3.0)}}}
    both = jax.tree.map(lambda a, b: jnp.stack([a, b]), params, flip)
    TS = type(ts)
    ps = QualityProbe(probe.env, nets.actor_apply, 2, [[0], [1]], True, n_steps=STEPS, cycles=CYCLES, pooled=True)
    q = ps.evaluate(type("TS2", (), {"actor_params": both, "normalizer": jax.tree.map(lambda x: jnp.stack([x, x]), stats)})())
    a = probe.evaluate(ts)  # the shared probe with training 0's actor ...
    t = TS()
    t.actor_params, t.normalizer = flip, stats
    b = probe.evaluate(t)  # ... and with training 1's
    for sid, ref in (("synA", a), ("synB", b)):
        for j in ("hip", "knee"):
            np.testing.assert_array_equal(q.record[f"quality_pd/{sid}/{j}_rmse_rad"], ref.record[f"quality_pd/{sid}/{j}_rmse_rad"])
            np.testing.assert_allclose(q.record[f"quality/{sid}/{j}_rmse_rad"], ref.record[f"quality/{sid}/{j}_rmse_rad"], rtol=1e-2)
    # the two actors differ on a subject by more than twice the comparison's 1 % (on some joint), so the comparison
    # above checks the routing: with the trainings swapped that subject would get the other actor's number (a swap
    # exchanges both subjects, so one that differs is enough; on the damped rig synB's gait barely notices the
    # residual, 0.0567 against 0.0567 rad, while synA's leaves its stable cycles, nan). An actor that leaves no
    # stable cycle reads nan, which differs from a number as much as any change does.
    differs = {}
    for sid in ("synA", "synB"):
        pairs = [(a.record[f"quality/{sid}/{j}_rmse_rad"], b.record[f"quality/{sid}/{j}_rmse_rad"]) for j in ("hip", "knee")]
        differs[sid] = any(np.isnan(x) != np.isnan(y) or (np.isfinite(x) and np.isfinite(y) and abs(x / y - 1) > 0.02)
                           for x, y in pairs)
    assert any(differs.values()), differs
    # pooled: the headline is the mean over the trainings' subjects, no per-training lists
    np.testing.assert_allclose(q.record["quality/hip_rmse_rad"],
                               np.mean([q.record["quality/synA/hip_rmse_rad"], q.record["quality/synB/hip_rmse_rad"]]))
    assert not q.per_training


def test_the_probe_of_a_feedforward_training_reuses_the_trainers_feedforward():
    # the named configs learn a feedforward: the probe takes the trainer's env's, not a second ILC
    # (this path raised AttributeError on every gpu-config run: DDPGTrainer had no .env)
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.training.quality import make_quality_probe
    from gait_mjx.training.run import make_trainer

    cfg = apply_overrides(default_train_config(), [
        "env.control.feedforward_iterations=1", "env.control.feedforward_window_s=2", "env.control.feedforward_transient_s=1",
        "env.control.feedforward_check_s=0", "ddpg.num_envs=2", "run.eval_every_epochs=1"])
    subjects = load_references(default_reference_path(), ["2014015"])
    trainer = make_trainer(cfg, subjects)
    assert isinstance(trainer.env, WalkerEnv) and trainer.env.feedforward_results  # learnt once, by the trainer's env
    probe = make_quality_probe(cfg, subjects, trainer)
    assert probe.env.feedforward_results == {}  # nothing learnt again
    np.testing.assert_array_equal(probe.env.feedforward_coeffs["2014015"], trainer.env.feedforward_coeffs["2014015"])
