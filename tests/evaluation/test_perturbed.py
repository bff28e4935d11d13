"""`gait-mjx eval --perturbed-starts N`: the aggregation over starts (pure), the plan, the report section, the
wiring of evaluate (a stand-in for run_plan: no simulation) and, slow, the real rollouts."""

import dataclasses
import json
import types

import numpy as np
import pytest

from gait_mjx.cli import main
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import default_env_config
from gait_mjx.evaluation import evaluate as E
from gait_mjx.evaluation.plan import EvaluationError, eval_plan, heldout_perturbed_plan, perturbed_plan
from gait_mjx.evaluation.report import markdown
from gait_mjx.evaluation.results import perturbed_robustness, smoothness_over_starts
from gait_mjx.evaluation.rollouts import Rollout
from tests.evaluation.walks import DT, synthetic_walk


def _m(hip, knee=None, fell=False, rate=None):
    """The part of walker_metrics the aggregation reads: per-cycle RMSE [mean, sd over cycles] (None: no cycle),
    the torque-rate RMS (N*m/s, all joints)."""
    knee = hip if knee is None else knee
    return {"rmse_rad": {"hip": None if hip is None else [hip, 0.001], "knee": None if knee is None else [knee, 0.002]},
            "fell": fell, "cycles": {"kept": 0 if hip is None else 10},
            "torque_rate_rms": {"all": None if hip is None else rate}}


def test_mean_sd_counts_and_the_change_is_that_of_the_means():
    ps = {
        ("a", 1.0, "policy"): [_m(0.01), _m(0.03)],  # mean 0.02
        ("a", 1.05, "policy"): [_m(0.02), _m(0.03)],  # mean 0.025: +25 % (the mean of per-start changes is +50 %)
        ("a", 0.95, "policy"): [_m(0.02), _m(None, fell=True)],
        ("a", 1.1, "policy"): [_m(0.2), _m(0.2)],  # not a ±5 % scale: not in the worst change
        ("b", 1.0, "policy"): [_m(0.01), _m(0.01)],
        ("b", 1.05, "policy"): [_m(0.01), _m(0.0116)],  # sd 10.5 % of the mean
        ("b", 0.95, "policy"): [_m(0.01), _m(0.0114)],  # sd 9.3 % of the mean
        ("b", 1.1, "policy"): [_m(0.01), _m(0.01)],
    }
    r = perturbed_robustness(ps, (0.95, 1.0, 1.05, 1.1), (1, 2))
    assert r["starts"] == 2 and r["seeds"] == [1, 2] and list(r["subjects"]) == ["a", "b"]
    e = r["subjects"]["a"]["policy"]["1.05"]
    assert e["rmse_per_start_rad"]["hip"] == [0.02, 0.03]
    assert e["rmse_mean_rad"]["hip"] == pytest.approx(0.025)
    assert e["rmse_sd_rad"]["hip"] == pytest.approx(np.std([0.02, 0.03], ddof=1))
    assert e["change_pct"]["hip"] == pytest.approx(25.0)
    low = r["subjects"]["a"]["policy"]["0.95"]
    assert low["falls"] == 1 and low["no_cycles"] == 1 and low["rmse_per_start_rad"]["hip"] == [0.02, None]
    assert low["rmse_mean_rad"]["hip"] == pytest.approx(0.02) and low["rmse_sd_rad"]["hip"] == 0.0  # over the one start with cycles
    assert low["change_pct"]["hip"] == pytest.approx(0.0)
    # sensitive: sd over starts above 10 % of the mean
    assert r["subjects"]["a"]["policy"]["1.0"]["sensitive"] == {"hip": True, "knee": True}
    assert r["subjects"]["b"]["policy"]["1.05"]["sensitive"] == {"hip": True, "knee": True}
    assert r["subjects"]["b"]["policy"]["0.95"]["sensitive"] == {"hip": False, "knee": False}
    assert r["subjects"]["a"]["policy"]["0.95"]["sensitive"] == {"hip": False, "knee": False}  # one start with cycles
    assert [(x["subject"], x["mass_scale"], x["joints"]) for x in r["sensitive"]] == [
        ("a", 1.0, ["hip", "knee"]), ("a", 1.05, ["hip", "knee"]), ("b", 1.05, ["hip", "knee"])]
    # worst over subjects at the ±5 % scales only (a's +900 % at x1.1 left out)
    assert r["worst_change_pct_within_5pct"]["policy"]["hip"] == pytest.approx(25.0)
    json.dumps(r, allow_nan=False)  # JSON-safe as it is


def test_identical_starts_give_sd_zero_and_no_flag():
    ps = {(s, k, c): [_m(0.012 * k, 0.02)] * 3 for s in ("a",) for k in (0.95, 1.0, 1.05) for c in ("policy", "pd", "pd_ff")}
    r = perturbed_robustness(ps, (0.95, 1.0, 1.05), (1, 2, 3))
    assert list(r["subjects"]["a"]) == ["policy", "pd", "pd_ff"]
    for by_scale in r["subjects"]["a"].values():
        for e in by_scale.values():
            assert e["rmse_sd_rad"] == {"hip": 0.0, "knee": 0.0} and e["sensitive"] == {"hip": False, "knee": False}
            assert e["falls"] == 0 and e["no_cycles"] == 0
        assert by_scale["1.05"]["change_pct"]["hip"] == pytest.approx(5.0) and by_scale["1.05"]["change_pct"]["knee"] == pytest.approx(0.0)
    assert r["sensitive"] == []


def test_starts_without_cycles_have_no_numbers():
    ps = {("a", k, "pd"): [_m(None, fell=True), _m(None)] for k in (0.95, 1.0)}
    r = perturbed_robustness(ps, (0.95, 1.0), (1, 2))
    e = r["subjects"]["a"]["pd"]["0.95"]
    assert e["rmse_mean_rad"]["hip"] is None and e["rmse_sd_rad"]["hip"] is None and e["change_pct"]["hip"] is None
    assert e["falls"] == 1 and e["no_cycles"] == 2 and not e["sensitive"]["hip"]
    assert r["worst_change_pct_within_5pct"]["pd"] == {}


def test_torque_rate_over_starts_and_the_smoothness_summary():
    ps = {
        ("a", 1.0, "policy"): [_m(0.01, rate=700.0), _m(0.01, rate=740.0)],  # mean 720
        ("a", 1.0, "pd"): [_m(0.03, rate=760.0), _m(0.03, rate=800.0)],  # 780: the policy 7.7 % smoother
        ("a", 1.0, "pd_ff"): [_m(0.01, rate=790.0), _m(None, fell=True)],  # one start without cycles: 790 alone
        ("a", 1.05, "policy"): [_m(0.01, rate=1.0), _m(0.01, rate=1.0)],  # not the nominal mass: not in the summary
        ("a", 1.05, "pd"): [_m(0.01, rate=9.0), _m(0.01, rate=9.0)],
    }
    r = perturbed_robustness(ps, (1.0, 1.05), (1, 2))
    e = r["subjects"]["a"]["policy"]["1.0"]
    assert e["torque_rate_rms_per_start"] == [700.0, 740.0]
    assert e["torque_rate_rms_mean"] == pytest.approx(720.0) and e["torque_rate_rms_sd"] == pytest.approx(np.std([700, 740], ddof=1))
    ff = r["subjects"]["a"]["pd_ff"]["1.0"]
    assert ff["torque_rate_rms_per_start"] == [790.0, None] and ff["torque_rate_rms_mean"] == 790.0 and ff["torque_rate_rms_sd"] == 0.0
    h = perturbed_robustness({("h", 1.0, c): [_m(0.01, rate=x), _m(0.01, rate=x + 10)] for c, x in
                              (("policy", 600.0), ("pd", 560.0), ("pd_ff", 550.0))}, (1.0,), (1, 2))
    sm = smoothness_over_starts([("trained", r), ("heldout", h), ("none", None)])
    assert list(sm["subjects"]) == ["a", "h"] and list(sm["groups"]) == ["trained", "heldout"]
    a = sm["subjects"]["a"]
    assert a["group"] == "trained" and a["policy"]["mean"] == pytest.approx(720.0) and a["pd"]["per_start"] == [760.0, 800.0]
    assert a["policy_below_pd"] is True and a["pd_ff_below_pd"] is False
    assert a["policy_reduction_vs_pd_pct"] == pytest.approx(100 * (1 - 720 / 780))
    hh = sm["subjects"]["h"]
    assert hh["policy_below_pd"] is False and hh["pd_ff_below_pd"] is True and hh["policy_reduction_vs_pd_pct"] < 0
    # a: 720 +- 28 against 780 +- 28, 60 apart: outside; h: 605 +- 7 against 565 +- 7: outside
    assert a["policy_vs_pd_within_spread"] is False and hh["policy_vs_pd_within_spread"] is False
    assert sm["groups"]["trained"] == {"subjects": 1, "policy_below_pd": 1, "pd_ff_below_pd": 0, "policy_vs_pd_within_spread": 0, "starts": 2}
    assert sm["groups"]["heldout"] == {"subjects": 1, "policy_below_pd": 0, "pd_ff_below_pd": 1, "policy_vs_pd_within_spread": 0, "starts": 2}
    close = smoothness_over_starts([("trained", perturbed_robustness(
        {("a", 1.0, "policy"): [_m(0.01, rate=760.0), _m(0.01, rate=806.0)], ("a", 1.0, "pd"): [_m(0.01, rate=741.0), _m(0.01, rate=797.0)]},
        (1.0,), (1, 2)))])  # 783 against 769, sds 33 / 40: within
    assert close["subjects"]["a"]["policy_below_pd"] is False and close["subjects"]["a"]["policy_vs_pd_within_spread"] is True
    assert close["groups"]["trained"]["policy_vs_pd_within_spread"] == 1
    # no numbers: neither below nor above
    none = smoothness_over_starts([("trained", perturbed_robustness({("a", 1.0, c): [_m(None)] for c in ("policy", "pd")}, (1.0,), (1,)))])
    assert none["subjects"]["a"]["policy_below_pd"] is None and none["groups"]["trained"]["policy_below_pd"] == 0
    assert none["subjects"]["a"]["policy_vs_pd_within_spread"] is None
    json.dumps(sm, allow_nan=False)


# ------------------------------------------------------------------------------------------------
# the plan


def test_perturbed_plan_of_an_eval_plan():
    a, h = synthetic_reference("a"), synthetic_reference("h", stride_time_s=1.0)
    plan = eval_plan([a, h], ["a"], mass_scales=(0.95, 1.05), n_steps=40, perturbed_starts=3)
    p = perturbed_plan(plan)
    assert [s.subject_id for s in p.subjects] == ["a"] and p.nominal_only == frozenset()  # the held-out one is left out
    assert p.mass_scales == (0.95, 1.0, 1.05) and p.seeds == (1, 2, 3) and p.reset == "training"
    assert p.n_steps == 40 and p.cycles == plan.cycles and p.share_equal == plan.share_equal and p.perturbed_starts == 0
    assert perturbed_plan(dataclasses.replace(plan, perturbed_starts=0)) is None
    assert perturbed_plan(eval_plan([a], ["a"], mass_scales=(1.0,), perturbed_starts=3)) is None  # nothing to compare
    assert perturbed_plan(eval_plan([h], ["a"], mass_scales=(0.95, 1.0), perturbed_starts=3)) is None  # held-out only
    with pytest.raises(EvaluationError, match=r"--perturbed-starts -1"):
        eval_plan([a], ["a"], perturbed_starts=-1)


def test_heldout_perturbed_plan_of_an_eval_plan():
    a, h = synthetic_reference("a"), synthetic_reference("h", stride_time_s=1.0)
    plan = eval_plan([a, h], ["a"], mass_scales=(0.95, 1.05), n_steps=40, perturbed_starts=3)
    p = heldout_perturbed_plan(plan)
    assert [s.subject_id for s in p.subjects] == ["h"] and p.nominal_only == frozenset()  # the held-out one alone
    assert p.mass_scales == (1.0,) and p.seeds == (1, 2, 3) and p.reset == "training" and not p.record_qpos
    assert p.n_steps == 40 and p.cycles == plan.cycles and p.share_equal == plan.share_equal and p.perturbed_starts == 0
    assert heldout_perturbed_plan(dataclasses.replace(plan, perturbed_starts=0)) is None
    assert heldout_perturbed_plan(eval_plan([a, h], [], perturbed_starts=3)) is None  # no held-out subject
    assert heldout_perturbed_plan(eval_plan([a, h], ["a"], mass_scales=(1.0,), perturbed_starts=2)).seeds == (1, 2)


def test_bad_perturbed_starts_flag_is_one_line_naming_it(tmp_path, capsys):
    assert main(["eval", "--run-dir", str(tmp_path / "missing"), "--perturbed-starts", "-1"]) == 2
    err = capsys.readouterr().err
    assert "--perturbed-starts -1" in err and ">= 0" in err and "no such run folder" not in err
    assert len(err.strip().splitlines()) == 1


# ------------------------------------------------------------------------------------------------
# evaluate's wiring and the report, with a stand-in for run_plan (synthetic walkers, known errors)


BUMP = {0.95: 1.04, 1.0: 1.0, 1.05: 1.06}


# the policy's torque swings less than PD's on the trained subject (smoother), more on the held-out one
TORQUE_AMP = {("policy", "a"): 27.0, ("policy", "h"): 33.0}


def _amp(ctrl, k, seed, reset):
    base = 0.02 if ctrl == "policy" else 0.05
    return base * BUMP[k] * ((1.0 + 0.1 * seed) if reset == "training" else 1.0)


def _fake_run_plan(calls):
    def run_plan(policy, plan, log=print, prefix="eval", feedforward=None, feedforward_adapt=None):
        calls.append((plan, feedforward, feedforward_adapt))
        slots, sigs = [], []
        for seed in plan.seeds:
            for ctrl in plan.controllers or ("policy", "pd"):
                for si, s in enumerate(plan.subjects):
                    for k in plan.mass_scales:
                        if k != 1.0 and s.subject_id in plan.nominal_only:
                            continue
                        slots.append({"subject_id": s.subject_id, "subject_index": si, "mass_scale": k, "controller": ctrl,
                                      "gains_index": 0, "seed": seed, "combination": len(slots)})
                        sigs.append(synthetic_walk(s, _amp(ctrl, k, seed, plan.reset), 0.0 if ctrl == "policy" else 0.02,
                                                   torque_amp=TORQUE_AMP.get((ctrl, s.subject_id), 30.0)))
        env = types.SimpleNamespace(combination_sys=lambda c: types.SimpleNamespace(height_coeffs=None),
                                    mj_models=[None] * len(slots), uses_feedforward=True,
                                    feedforward_coeffs={s.subject_id: np.full((4, 9), 1.5) for s in plan.subjects},
                                    feedforward_adapting={s.subject_id: s.subject_id != "h" for s in plan.subjects})
        return [Rollout(dt=DT, slots=slots, signals={k: np.stack([x[k] for x in sigs]) for k in sigs[0]}, env=env)]

    return run_plan


def _without_perturbed(text):
    """The report without the perturbed starts' sections and top-table rows."""
    out, skip = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("## "):
            skip = line.startswith(("## Robustness over perturbed starts", "## Smoothness over perturbed starts"))
        if skip or line.startswith(("| RMSE change under ±5 % link mass over", "| torque-rate RMS over")):
            continue
        out.append(line)
    return "".join(out)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    a, h = synthetic_reference("a"), synthetic_reference("h", height_m=1.6, mass_kg=60.0, stride_time_s=1.0, speed_mps=1.1)
    pol = E.SimplePolicy(act=None, observation_size=None, env_config=default_env_config(), subjects=[a])
    mp = pytest.MonkeyPatch()
    out = {}
    for n in (0, 2):
        calls = []
        mp.setattr(E, "run_plan", _fake_run_plan(calls))
        d = tmp_path_factory.mktemp(f"n{n}")
        res = E.evaluate(pol, [a, h], ["a"], mass_scales=(0.95, 1.0, 1.05), out_dir=d, figures=False, video=0,
                         perturbed_starts=n, log=lambda s: None)
        out[n] = (res, calls, (d / "report.md").read_text(), json.loads((d / "metrics.json").read_text()))
    mp.undo()
    return out


def test_no_perturbed_starts_no_key_no_section(evaluated):
    res, calls, text, doc = evaluated[0]
    assert len(calls) == 1 and "robustness_perturbed" not in res and "robustness_perturbed" not in doc
    assert "perturbed" not in text


def test_perturbed_starts_run_after_the_main_rollouts_with_their_feedforward(evaluated):
    res, calls, text, doc = evaluated[2]
    assert len(calls) == 3  # main, the training subjects' perturbed starts, the held-out ones'
    p, ff, adapt = calls[1]
    assert [s.subject_id for s in p.subjects] == ["a"] and p.seeds == (1, 2) and p.reset == "training"
    assert set(ff) == {"a", "h"} and np.all(ff["a"] == 1.5)  # the main rollouts' envs' feedforward, not learnt again
    assert adapt == {"a": True, "h": False}  # and whether each adapts (a subject kept at plain PD, held, stays so)
    assert calls[0][0].reset == "deterministic" and calls[0][0].seeds == (0,)
    rp = doc["robustness_perturbed"]
    assert rp["starts"] == 2 and rp["seeds"] == [1, 2] and set(rp["subjects"]) == {"a"}
    assert set(rp["subjects"]["a"]) == {"policy", "pd"} and set(rp["subjects"]["a"]["policy"]) == {"0.95", "1.0", "1.05"}
    assert rp["reset"] == {"random_phase": True, "noise_q_rad": 0.02, "noise_dq_radps": 0.1}  # the default config's own
    assert rp["duration_s"] == pytest.approx(15.0) and rp["elapsed_s"] >= 0
    e = rp["subjects"]["a"]["policy"]["1.05"]
    hip = [_amp("policy", 1.05, s, "training") for s in (1, 2)]  # a constant offset: the per-cycle RMSE itself
    assert e["rmse_per_start_rad"]["hip"] == pytest.approx(hip, rel=1e-9)
    assert e["rmse_mean_rad"]["hip"] == pytest.approx(np.mean(hip), rel=1e-9)
    assert e["rmse_sd_rad"]["hip"] == pytest.approx(np.std(hip, ddof=1), rel=1e-6)
    assert e["change_pct"]["hip"] == pytest.approx(6.0, rel=1e-6) and e["falls"] == 0 and e["no_cycles"] == 0
    assert rp["worst_change_pct_within_5pct"]["policy"]["hip"] == pytest.approx(6.0, rel=1e-6)
    # the main rollouts' numbers are the same with and without the perturbed starts
    res0, _, text0, doc0 = evaluated[0]
    for key in ("subjects", "overall", "robustness", "generalisation", "notes", "protocol"):
        assert doc[key] == doc0[key], key
    assert _without_perturbed(text) == text0
    assert text != text0



def test_heldout_perturbed_starts_and_the_smoothness_over_starts(evaluated):
    res, calls, text, doc = evaluated[2]
    p, ff, adapt = calls[2]
    assert [s.subject_id for s in p.subjects] == ["h"] and p.mass_scales == (1.0,) and p.seeds == (1, 2) and p.reset == "training"
    assert set(ff) == {"a", "h"} and adapt == {"a": True, "h": False}  # the main rollouts' feedforward again
    hp = doc["heldout_perturbed"]
    assert set(hp["subjects"]) == {"h"} and set(hp["subjects"]["h"]["policy"]) == {"1.0"} and hp["seeds"] == [1, 2]
    sm = doc["smoothness_perturbed"]
    assert sm["groups"]["trained"] == {"subjects": 1, "policy_below_pd": 1, "pd_ff_below_pd": 0, "policy_vs_pd_within_spread": 0, "starts": 2}
    assert sm["groups"]["heldout"] == {"subjects": 1, "policy_below_pd": 0, "pd_ff_below_pd": 0, "policy_vs_pd_within_spread": 0, "starts": 2}
    a = sm["subjects"]["a"]
    # a sine's rate scales with its amplitude: the policy's 27 against PD's 30, 10 % lower
    assert a["policy_reduction_vs_pd_pct"] == pytest.approx(10.0, abs=0.5) and sm["subjects"]["h"]["policy_reduction_vs_pd_pct"] < 0
    assert a["policy"]["per_start"] == doc["robustness_perturbed"]["subjects"]["a"]["policy"]["1.0"]["torque_rate_rms_per_start"]
    row = [l for l in text.splitlines() if l.startswith("| torque-rate RMS over 2 perturbed starts")]
    assert row == ["| torque-rate RMS over 2 perturbed starts at ×1 mass: subjects whose mean is below PD's | every subject | "
                   "1 of 1 training subjects, 0 of 1 held-out (0 within the spread of the starts) | "
                   "(baseline; PD + ff: 0 of 1 training subjects, 0 of 1 held-out) |"]
    sec = text.split("## Smoothness over perturbed starts")[1].split("\n## ")[0]
    lines = [l for l in sec.splitlines() if l.startswith("| a |") or l.startswith("| h |")]
    assert len(lines) == 2 and lines[0].startswith("| a | yes | ") and lines[1].startswith("| h | **no** | ") and "(rougher)" in lines[1]
    assert f"{a['policy_reduction_vs_pd_pct']:+.1f} %" in lines[0] and "(rougher)" not in lines[0]
    # the section comes right after the training subjects' perturbed starts
    heads = [l for l in text.splitlines() if l.startswith("## ")]
    assert heads[heads.index("## Smoothness over perturbed starts (torque-rate RMS at the nominal mass)") - 1].startswith(
        "## Robustness over perturbed starts")


def test_report_section_row_and_sensitivity_line(evaluated):
    text = evaluated[2][2]
    assert "## Robustness over perturbed starts" in text
    sec = text.split("## Robustness over perturbed starts")[1].split("\n## ")[0]
    assert "seeds 1, 2" in sec and "a random gait phase" in sec and "±0.02 rad" in sec and "±0.1 rad/s" in sec
    hip = [_amp("policy", 1.05, s, "training") for s in (1, 2)]
    assert f"| a | policy | hip | 0.0230 rad (sd {np.std([_amp('policy', 1.0, s, 'training') for s in (1, 2)], ddof=1):.4f} rad) | " \
           f"+4.0 % (sd {np.std([_amp('policy', 0.95, s, 'training') for s in (1, 2)], ddof=1):.4f} rad) | " \
           f"+6.0 % (sd {np.std(hip, ddof=1):.4f} rad) |" in sec
    # the policy's sd 0.0014 of a mean 0.023 (6 %): not sensitive, nor PD's (the same spread of its offset, and a lag)
    assert "No subject x mass x controller is sensitive" in sec
    pd = evaluated[2][3]["robustness_perturbed"]["worst_change_pct_within_5pct"]["pd"]
    row = [l for l in text.splitlines() if l.startswith("| RMSE change under ±5 % link mass over 2 perturbed starts")]
    assert row == ["| RMSE change under ±5 % link mass over 2 perturbed starts (worst subject), hip / knee | "
                   f"< +8 % / < +10 % | +6.0 % / +6.0 % | {pd['hip']:+.1f} % / {pd['knee']:+.1f} % |"]
    # the section comes right after the single-start robustness section
    heads = [l for l in text.splitlines() if l.startswith("## ")]
    assert heads[heads.index("## Robustness over perturbed starts (change of the mean over starts against scale 1.0)") - 1].startswith(
        "## Robustness to link-mass error")


def test_sensitive_walkers_are_flagged_in_the_report():
    rp = perturbed_robustness({("a", k, "pd_ff"): [_m(0.0097), _m(0.0077 if k == 1.0 else 0.0097)] for k in (0.95, 1.0, 1.05)},
                              (0.95, 1.0, 1.05), (1, 2))
    rp.update(reset={"random_phase": False, "noise_q_rad": 0.02, "noise_dq_radps": 0.0}, duration_s=16.73)
    results = {"protocol": {"duration_s": 1.0, "dt": 0.01, "transient_cycles": 2, "keep_cycles": 10, "error_threshold_rad": 0.1},
               "subjects": {}, "robustness_perturbed": rp}
    text = markdown(results, ".")
    assert "> sensitive: its gait depends on the start" in text and "a / pd_ff / ×1 (hip 0.0087 ± 0.0014 rad, knee" in text
    assert "phase 0 (right foot strike), uniform noise of up to ±0.02 rad on the joint angles)" in text


# ------------------------------------------------------------------------------------------------
# real rollouts (one compile for the main rollouts, one for the perturbed starts, per evaluate)


def _rig_policy(reset):
    from gait_mjx.data.reference import default_reference_path, load_references
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.evaluation.rollouts import random_policy
    from gait_mjx.training.config import rehab_env_config

    subs = load_references(default_reference_path(), ["2014004"])
    cfg = rehab_env_config()
    cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, feedforward_iterations=0), reset=reset(cfg.reset))
    env = WalkerEnv(cfg, subs, (1.0,))
    act = random_policy(env.observation_size, env.action_size, seed=0, scale=0.3)
    return E.SimplePolicy(act=act, observation_size=env.observation_size, env_config=cfg, subjects=subs), subs


def _evaluate(pol, subs, n, out_dir=None):
    from gait_mjx.evaluation.metrics import CycleConfig

    return E.evaluate(pol, subs, [subs[0].subject_id], mass_scales=(0.95, 1.0), cycles=CycleConfig(transient_cycles=0, keep_cycles=1),
                      n_steps=250, video=0, figures=False, perturbed_starts=n, out_dir=out_dir, log=lambda s: None)


@pytest.mark.slow
def test_deterministic_reset_gives_sd_zero_and_the_main_start():
    """An env config whose own reset is deterministic: every perturbed start is the main rollouts' start (sd 0,
    the main numbers to rounding: the batch differs)."""
    pol, subs = _rig_policy(lambda r: dataclasses.replace(r, random_phase=False, noise_q_rad=0.0, noise_dq_radps=0.0))
    res = _evaluate(pol, subs, 2)
    rp = res["robustness_perturbed"]
    assert rp["reset"] == {"random_phase": False, "noise_q_rad": 0.0, "noise_dq_radps": 0.0}
    for ctrl in ("policy", "pd"):
        for k in ("0.95", "1.0"):
            e = rp["subjects"]["2014004"][ctrl][k]
            assert e["no_cycles"] == 0 and e["falls"] == 0
            assert e["rmse_sd_rad"] == {"hip": 0.0, "knee": 0.0}
            for j in ("hip", "knee"):
                assert e["rmse_per_start_rad"][j][0] == e["rmse_per_start_rad"][j][1]
                assert e["rmse_mean_rad"][j] == pytest.approx(res["robustness"]["subjects"]["2014004"][ctrl][k]["rmse_rad"][j], rel=1e-3)


@pytest.mark.slow
def test_noisy_starts_differ_and_leave_the_main_report_as_it_is(tmp_path):
    """The config's own reset (random phase, noise): the starts differ; the report without the new section and
    row is the report of --perturbed-starts 0."""
    pol, subs = _rig_policy(lambda r: r)
    res2 = _evaluate(pol, subs, 2, tmp_path / "n2")
    res0 = _evaluate(pol, subs, 0, tmp_path / "n0")
    rp = res2["robustness_perturbed"]
    assert rp["reset"]["random_phase"] is True
    for ctrl in ("policy", "pd"):  # at x0.95 both starts have a stable cycle in 2.5 s (at x1.0 not always)
        per = rp["subjects"]["2014004"][ctrl]["0.95"]["rmse_per_start_rad"]["hip"]
        assert None not in per and per[0] != per[1]
    assert _without_perturbed((tmp_path / "n2" / "report.md").read_text()) == (tmp_path / "n0" / "report.md").read_text()
    for key in ("subjects", "overall", "robustness"):
        assert json.dumps(res2[key], default=str) == json.dumps(res0[key], default=str)
