"""Rollouts on the MJX walker: one small compiled program shared by the fast tests (random policy vs PD)."""

import dataclasses
import math
import pathlib

import numpy as np
import pytest

from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import WalkerEnv, default_env_config
from gait_mjx.evaluation import rollouts as RO

STEPS = 60


@pytest.fixture(scope="module")
def env():
    return WalkerEnv(RO.eval_env_config(default_env_config()), [synthetic_reference("syn")], (0.95, 1.0))


@pytest.fixture(scope="module")
def rollout(env):
    act = RO.random_policy(env.observation_size, env.action_size, seed=3, scale=3.0)
    # explicit combinations, in reverse order (evaluate's path); the slow tests cover randomization_fn's.
    # Blocks of 2 slots: 2 blocks, one after the other (test_a_slots_rollout_does_not_depend_on_its_batch)
    return RO.run_rollouts(env, act, STEPS, combinations=[1, 0], block_slots=2)


def test_slots_cover_subjects_scales_controllers(rollout):
    keys = [(s["subject_id"], s["mass_scale"], s["controller"]) for s in rollout.slots]
    assert keys == [("syn", 1.0, "policy"), ("syn", 0.95, "policy"), ("syn", 1.0, "pd"), ("syn", 0.95, "pd")]
    assert rollout.signals["q"].shape == (4, STEPS, 7)
    assert rollout.signals["torque_nm"].shape == (4, STEPS, 4)
    assert rollout.signals["qpos"].shape[:2] == (4, STEPS)
    assert rollout.dt == pytest.approx(0.01)


def test_policy_slot_differs_from_pd_and_mass_matters(rollout):
    tau = rollout.signals["torque_nm"]
    p, b = rollout.index("syn", 1.0, "policy"), rollout.index("syn", 1.0, "pd")
    assert np.max(np.abs(tau[p] - tau[b])) > 1.0  # the residual acts (up to 20 N*m)
    q = rollout.signals["q"]
    light = rollout.index("syn", 0.95, "pd")
    assert np.max(np.abs(q[light] - q[b])) > 1e-5
    # deterministic reset: both start from the reference at phase 0
    np.testing.assert_allclose(rollout.signals["q_ref"][p, 0], rollout.signals["q_ref"][b, 0], atol=1e-6)


def test_done_is_monotone_and_fallen_walkers_are_frozen(rollout):
    done = rollout.signals["done"]
    assert np.all(np.diff(done.astype(int), axis=1) >= 0)
    for i in range(done.shape[0]):
        idx = np.flatnonzero(done[i])
        if idx.size > 1:
            qp = rollout.signals["qpos"][i]
            np.testing.assert_array_equal(qp[idx[0]:], np.broadcast_to(qp[idx[0]], qp[idx[0]:].shape))


def test_pd_torque_is_the_pd_law_on_the_recorded_state(rollout, env):
    # the PD slot's torque at the last physics substep is close to Kp e + Kd de on the recorded state
    # (recorded after the control step; the residual is zero) - a loose check of the masking
    b = rollout.index("syn", 1.0, "pd")
    s = rollout.walker(b)
    n = int(np.argmax(s["done"])) if s["done"].any() else STEPS
    cols = [0, 1, 3, 4]
    e = s["q_ref"][:n, cols] - s["q"][:n, cols]
    de = s["dq_ref"][:n, cols] - s["dq"][:n, cols]
    kp, kd = np.asarray(env.sys.kp), np.asarray(env.sys.kd)
    pd = np.clip(kp * e + kd * de, -80, 80)
    corr = np.corrcoef(pd[:, 0], s["torque_nm"][:n, 0])[0, 1]
    assert corr > 0.9


def _same_walker(a, b, ctrl):
    assert set(a) == set(b)
    for k in a:
        np.testing.assert_array_equal(a[k], b[k], err_msg=f"{ctrl} {k}")


def test_a_slots_rollout_does_not_depend_on_what_shares_its_block(rollout, env):
    """The issue's honest-reporting rule: a walker's numbers must not depend on what shares its evaluation batch.
    The fixture's 4 slots in 2 blocks of 2 hold mass x0.95 beside x1 (its policy slot second in the first block, its PD
    slot second in the second); here the same 4 slots hold x0.95 twice (first in each block, beside itself): equal to
    the bit, every signal. (The same program as the fixture's: the test suite's compile cache serves it.)"""
    act = RO.random_policy(env.observation_size, env.action_size, seed=3, scale=3.0)
    twice = RO.run_rollouts(env, act, STEPS, combinations=[0, 0], block_slots=2)
    assert [(s["mass_scale"], s["controller"]) for s in twice.slots] == [(0.95, "policy")] * 2 + [(0.95, "pd")] * 2
    for ctrl in ("policy", "pd"):
        _same_walker(twice.walker(twice.index("syn", 0.95, ctrl)), rollout.walker(rollout.index("syn", 0.95, ctrl)), ctrl)
    pol, pd = rollout.index("syn", 0.95, "policy"), rollout.index("syn", 0.95, "pd")
    assert np.max(np.abs(rollout.signals["torque_nm"][pol] - rollout.signals["torque_nm"][pd])) > 1.0  # not trivially equal
    with pytest.raises(RO.RolloutError, match="block"):
        RO.run_rollouts(env, act, STEPS, combinations=[0], block_slots=0)


@pytest.mark.slow  # a second program (~25 s on 2 cores)
def test_a_slots_rollout_does_not_depend_on_how_many_share_its_batch(rollout, env):
    """Mass x0.95 alone (its policy and PD slots: one block of 2) against the fixture's 4 slots in 2 blocks."""
    act = RO.random_policy(env.observation_size, env.action_size, seed=3, scale=3.0)
    alone = RO.run_rollouts(env, act, STEPS, combinations=[0], block_slots=2)
    assert [s["controller"] for s in alone.slots] == ["policy", "pd"]
    for ctrl in ("policy", "pd"):
        _same_walker(alone.walker(alone.index("syn", 0.95, ctrl)), rollout.walker(rollout.index("syn", 0.95, ctrl)), ctrl)


def test_mass_scale_must_be_positive():
    with pytest.raises(RO.RolloutError, match="must be > 0"):
        RO.check_mass_scales([1.0, 0.0])
    with pytest.raises(RO.RolloutError, match="must be > 0"):
        RO.check_mass_scales([-0.5])
    assert RO.check_mass_scales([1.05, 0.95, 1.0]) == (0.95, 1.0, 1.05)


def test_rollout_steps_cover_the_cycles():
    from gait_mjx.evaluation.metrics import CycleConfig

    n = RO.rollout_steps([1.0, 1.2], 0.01, CycleConfig(transient_cycles=2, keep_cycles=10))
    assert n * 0.01 >= 13 * 1.2


@pytest.mark.slow
def test_zero_action_equals_residual_scale_zero(env):
    """PD baseline = policy env with zero action = env with control.residual_scale_nm = 0."""
    rnd = RO.random_policy(env.observation_size, env.action_size, seed=1, scale=3.0)
    a = RO.run_rollouts(env, rnd, 40, controllers=("pd",))
    cfg0 = RO.pd_env_config(env.config)
    env0 = WalkerEnv(cfg0, env.subjects, env.mass_scales)
    b = RO.run_rollouts(env0, rnd, 40, controllers=("policy",))
    for k in ("q", "torque_nm", "qpos"):
        np.testing.assert_allclose(a.signals[k], b.signals[k], atol=1e-5)


@pytest.mark.slow
def test_vmapped_gains_equal_an_env_built_with_them(env):
    kp = np.asarray(env.sys.kp) * 0.7
    kd = np.asarray(env.sys.kd) * 1.3
    a = RO.run_rollouts(env, None, 40, controllers=("pd",), gains=[(np.asarray(env.sys.kp), np.asarray(env.sys.kd)), (kp, kd)])
    c = env.config.control
    ctl = dataclasses.replace(c, kp_hip=c.kp_hip * 0.7, kp_knee=c.kp_knee * 0.7, kd_hip=c.kd_hip * 1.3, kd_knee=c.kd_knee * 1.3)
    env2 = WalkerEnv(dataclasses.replace(env.config, control=ctl), env.subjects, env.mass_scales)
    b = RO.run_rollouts(env2, None, 40, controllers=("pd",))
    for k in range(len(b.slots)):
        i = a.index(b.slots[k]["subject_id"], b.slots[k]["mass_scale"], "pd", gains=1)
        np.testing.assert_allclose(a.signals["q"][i], b.signals["q"][k], atol=1e-5)


def test_report_schema_on_a_small_rollout(rollout, env, tmp_path):
    """A real (short, falling or not) rollout through assemble -> metrics.json/report.md; the schema holds."""
    import json

    from gait_mjx.evaluation import evaluate as E
    from gait_mjx.evaluation.metrics import CycleConfig
    from gait_mjx.evaluation.report import check_schema, write_report

    recs = {}
    for i, s in enumerate(rollout.slots):
        recs[(s["subject_id"], s["mass_scale"], s["controller"])] = E.Record(rollout.walker(i), rollout.dt, model=rollout.mj_model(i))
    res = E.assemble(recs, env.subjects, ["syn"], (0.95, 1.0), CycleConfig(transient_cycles=0, keep_cycles=1))
    md, js = write_report(res, tmp_path)
    doc = json.loads(js.read_text())
    assert check_schema(doc) == []
    for ctrl in ("policy", "pd"):
        m = doc["subjects"]["syn"][ctrl]
        assert m["falls"] in (0, 1) and m["record"]["duration_s"] > 0
        assert m["record"]["rmse_rad"]["hip"] >= 0
    assert "## Robustness" in md.read_text()


@pytest.mark.slow
def test_evaluate_end_to_end_writes_report_figures_and_video(tmp_path):
    """evaluate() with a zero-action policy (= PD) and a random one: report, metrics.json, PNGs, video or its message."""
    import json

    from gait_mjx.data.reference import save_references
    from gait_mjx.evaluation import evaluate as E
    from gait_mjx.evaluation.metrics import CycleConfig
    from gait_mjx.evaluation.report import check_schema

    subs = [synthetic_reference("a"), synthetic_reference("h", height_m=1.6, mass_kg=60.0, stride_time_s=1.0)]
    cfg = default_env_config()
    pol = E.SimplePolicy(act=RO.random_policy(34, 4, seed=0), observation_size=34, env_config=cfg, subjects=subs[:1])
    res = E.evaluate(pol, subs, ["a"], mass_scales=(0.95, 1.0, 1.05), cycles=CycleConfig(transient_cycles=0, keep_cycles=1),
                     out_dir=tmp_path, n_steps=150, video=1)
    doc = json.loads((tmp_path / "metrics.json").read_text())
    assert check_schema(doc) == []
    assert set(doc["robustness"]["subjects"]) == {"a"}  # held-out subject only at the nominal scale
    assert doc["generalisation"]["heldout_subjects"] == ["h"]
    for p in doc["figures"]["subjects"]["a"].values():
        assert (tmp_path / p).is_file() or pathlib.Path(p).is_file()
    assert doc["video"]["message"]
