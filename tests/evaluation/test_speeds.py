"""`gait-mjx eval --speed-scales K ...`: the flag's bad values, the retimed walkers and their plan, the results group
kept out of every other section (evaluate's wiring with a stand-in for run_plan: no simulation), and the report
section."""

import dataclasses
import json
import types

import numpy as np
import pytest

from gait_mjx.cli import main
from gait_mjx.data.reference import retimed, save_references
from gait_mjx.envs.synthetic import synthetic_reference
from gait_mjx.envs.walker_env import default_env_config
from gait_mjx.evaluation import evaluate as E
from gait_mjx.evaluation.plan import EvalPlan, EvaluationError, eval_plan, heldout_perturbed_plan, perturbed_plan, speeds_plan
from gait_mjx.evaluation.report import markdown
from gait_mjx.evaluation.report_speeds import speeds_row, speeds_section, speeds_summary
from gait_mjx.evaluation.rollouts import Rollout
from gait_mjx.evaluation.speeds import check_speed_scales, retimed_walkers, speed_scales_error, speeds_results
from tests.evaluation.walks import DT, synthetic_walk

A = synthetic_reference("a")  # stride 1.1 s, 1.2 m/s
H = synthetic_reference("h", height_m=1.6, mass_kg=60.0, stride_time_s=1.0, speed_mps=1.1)


def _one_line_error(argv, capsys):
    rc = main(argv)
    err = capsys.readouterr().err
    assert rc == 2 and len(err.strip().splitlines()) == 1 and "Traceback" not in err, err
    return err


# ------------------------------------------------------------------------------------------------
# the flag


@pytest.mark.parametrize("values, says", [
    (["0.8", "0"], "--speed-scales 0.0: a speed scale must be a finite number > 0"),
    (["-0.65"], "--speed-scales -0.65: a speed scale must be a finite number > 0"),
    (["nan"], "--speed-scales nan:"),
    (["inf"], "--speed-scales inf:"),
    (["1"], "--speed-scales 1: no scale other than 1"),
])
def test_bad_speed_scales_are_one_line_before_anything_is_loaded(tmp_path, capsys, values, says):
    out = tmp_path / "out"
    err = _one_line_error(["eval", "--run-dir", str(tmp_path / "missing"), "--out", str(out), "--speed-scales", *values], capsys)
    assert says in err and "no such run folder" not in err  # refused before the run is looked at
    assert not out.exists()


def test_speed_scales_error_and_check():
    assert speed_scales_error(None) is None and speed_scales_error([0.65]) is None and speed_scales_error([1, 0.8]) is None
    assert "at least one" in speed_scales_error([])
    assert check_speed_scales([0.8, 1.0, 0.65, 0.8]) == (0.8, 0.65)  # 1 skipped, each once, in the order given
    with pytest.raises(EvaluationError, match=r"--speed-scales 1: no scale other than 1"):
        check_speed_scales([1.0, 1])


def _fake_cli(monkeypatch, policy):
    """``gait-mjx eval`` on ``policy`` (no checkpoint): run_plan records its calls and must not be reached."""
    monkeypatch.setattr(E, "load_run", lambda run_dir: policy)

    def no_rollouts(*a, **k):
        raise AssertionError("run_plan reached")

    monkeypatch.setattr(E, "run_plan", no_rollouts)


def _policy(subjects, per_subject=False):
    pol = E.SimplePolicy(act=None, observation_size=None, env_config=default_env_config(), subjects=list(subjects))
    pol.per_subject = per_subject
    return pol


@pytest.mark.parametrize("scale, field", [("0.1", "stride_time_s"), ("3", "speed_mps")])
def test_a_scale_out_of_the_references_ranges_is_one_line_before_any_rollout(tmp_path, capsys, monkeypatch, scale, field):
    _fake_cli(monkeypatch, _policy([A]))
    out = tmp_path / "out"
    err = _one_line_error(["eval", "--run-dir", str(tmp_path), "--no-heldout", "--out", str(out), "--speed-scales", "0.8", scale], capsys)
    assert f"--speed-scales (speed scale {float(scale):g}): subject 'a@{float(scale):g}x': field '{field}'" in err and "outside the expected range" in err
    assert not out.exists()


def test_a_run_already_retimed_and_a_per_subject_run_are_refused(tmp_path, capsys, monkeypatch):
    out = tmp_path / "out"
    _fake_cli(monkeypatch, _policy([A, retimed(A, 0.65)]))
    err = _one_line_error(["eval", "--run-dir", str(tmp_path), "--no-heldout", "--out", str(out), "--speed-scales", "0.8"], capsys)
    assert "--speed-scales: subjects a@0.65x are already retimed" in err and "evaluate it without --speed-scales" in err
    _fake_cli(monkeypatch, _policy([A], per_subject=True))
    err = _one_line_error(["eval", "--run-dir", str(tmp_path), "--no-heldout", "--out", str(out), "--speed-scales", "0.8"], capsys)
    assert "--speed-scales:" in err and "one actor per subject" in err and "not supported" in err
    # a held-out file of retimed subjects: the message points at the held-out subjects, not at the run
    held = tmp_path / "slow.json"
    save_references(held, [retimed(H, 0.65)])
    _fake_cli(monkeypatch, _policy([A]))
    err = _one_line_error(["eval", "--run-dir", str(tmp_path), "--heldout", str(held), "--out", str(out), "--speed-scales", "0.8"], capsys)
    assert "h@0.65x are already retimed" in err and "--no-heldout" in err
    assert not out.exists()


# ------------------------------------------------------------------------------------------------
# the walkers and their plan


def test_retimed_walkers_every_subject_at_every_scale_but_1():
    w = retimed_walkers([A, H], [0.8, 1.0, 0.65, 0.8], ["a"])
    assert [x.subject_id for x in w] == ["a@0.8x", "h@0.8x", "a@0.65x", "h@0.65x"]
    assert w[2].stride_time_s == pytest.approx(1.1 / 0.65) and w[2].speed_mps == pytest.approx(1.2 * 0.65)
    rt = w[3].characteristics["retimed"]
    assert rt == {"source_subject_id": "h", "speed_scale": 0.65, "measured_speed_mps": 1.1, "measured_stride_time_s": 1.0}
    np.testing.assert_array_equal(w[0].joint_coeffs, A.joint_coeffs)  # the same pattern over the phase


def test_the_plan_runs_the_retimed_walkers_apart_at_the_nominal_mass():
    w = retimed_walkers([A, H], [0.65], ["a"])
    plan = eval_plan([A, H], ["a"], mass_scales=(0.95, 1.05), n_steps=40, perturbed_starts=2, retimed=w)
    assert [s.subject_id for s in plan.subjects] == ["a", "h"] and plan.nominal_only == frozenset({"h"})  # the main plan as it was
    assert dataclasses.replace(plan, retimed=()) == eval_plan([A, H], ["a"], mass_scales=(0.95, 1.05), n_steps=40, perturbed_starts=2)
    sp = speeds_plan(plan)
    assert [s.subject_id for s in sp.subjects] == ["a@0.65x", "h@0.65x"] and sp.mass_scales == (1.0,)
    assert sp.seeds == (0,) and sp.reset == "deterministic" and sp.n_steps == 40 and sp.cycles == plan.cycles
    assert sp.perturbed_starts == 0 and sp.retimed == () and sp.nominal_only == frozenset() and not sp.record_qpos
    # not in the perturbed starts, of the training subjects nor of the held-out ones
    assert [s.subject_id for s in perturbed_plan(plan).subjects] == ["a"] and perturbed_plan(plan).retimed == ()
    assert [s.subject_id for s in heldout_perturbed_plan(plan).subjects] == ["h"] and heldout_perturbed_plan(plan).retimed == ()
    assert speeds_plan(eval_plan([A, H], ["a"])) is None
    with pytest.raises(EvaluationError, match=r"given twice"):
        EvalPlan((A,), retimed=(w[0], w[0]))


# ------------------------------------------------------------------------------------------------
# evaluate's wiring, with a stand-in for run_plan (synthetic walkers, known errors)


BUMP = {0.95: 1.04, 1.0: 1.0, 1.05: 1.06}
# (controller, subject) -> (offset in rad, torque amplitude in N*m); a sine's torque rate scales with its amplitude
WALK = {("policy", "a"): (0.02, 27.0), ("pd", "a"): (0.05, 30.0), ("pd_ff", "a"): (0.03, 29.0),
        ("policy", "h"): (0.02, 33.0), ("pd", "h"): (0.05, 30.0), ("pd_ff", "h"): (0.03, 31.0),
        ("policy", "a@0.65x"): (0.01, 20.0), ("pd", "a@0.65x"): (0.04, 25.0), ("pd_ff", "a@0.65x"): (0.02, 26.0),
        ("policy", "h@0.65x"): (0.03, 30.0), ("pd", "h@0.65x"): (0.04, 24.0), ("pd_ff", "h@0.65x"): (0.02, 23.0)}
CTRLS = ("policy", "pd", "pd_ff")


def _fake_run_plan(calls):
    def run_plan(policy, plan, log=print, prefix="eval", feedforward=None, feedforward_adapt=None):
        calls.append((plan, feedforward, prefix))
        slots, sigs = [], []
        for seed in plan.seeds:
            for ctrl in plan.controllers or CTRLS:
                for si, s in enumerate(plan.subjects):
                    for k in plan.mass_scales:
                        if k != 1.0 and s.subject_id in plan.nominal_only:
                            continue
                        amp, tq = WALK[(ctrl, s.subject_id)]
                        slots.append({"subject_id": s.subject_id, "subject_index": si, "mass_scale": k, "controller": ctrl,
                                      "gains_index": 0, "seed": seed, "combination": len(slots)})
                        sigs.append(synthetic_walk(s, amp * BUMP[k] * (1 + 0.1 * seed), 0.0 if ctrl == "policy" else 0.02,
                                                   T=2200, torque_amp=tq))
        env = types.SimpleNamespace(combination_sys=lambda c: types.SimpleNamespace(height_coeffs=None),
                                    mj_models=[None] * len(slots), uses_feedforward=True,
                                    feedforward_coeffs={s.subject_id: np.full((4, 9), 1.5) for s in plan.subjects},
                                    feedforward_adapting={s.subject_id: True for s in plan.subjects})
        return [Rollout(dt=DT, slots=slots, signals={k: np.stack([x[k] for x in sigs]) for k in sigs[0]}, env=env)]

    return run_plan


def _without(doc, key="elapsed_s"):
    """``doc`` without ``key`` at any depth (the times differ between two evaluations)."""
    if isinstance(doc, dict):
        return {k: _without(v, key) for k, v in doc.items() if k != key}
    return [_without(v, key) for v in doc] if isinstance(doc, list) else doc


def _without_speeds(text):
    """The report without its section "At other treadmill speeds"."""
    out, skip = [], False
    for line in text.splitlines(keepends=True):
        if line.startswith("## "):
            skip = line.startswith("## At other treadmill speeds")
        if not skip:
            out.append(line)
    return "".join(out)


@pytest.fixture(scope="module")
def evaluated(tmp_path_factory):
    pol = _policy([A])
    mp = pytest.MonkeyPatch()
    out = {}
    for name, scales in (("plain", None), ("slow", (0.65,))):
        calls = []
        mp.setattr(E, "run_plan", _fake_run_plan(calls))
        d = tmp_path_factory.mktemp(name)
        walkers = () if scales is None else retimed_walkers([A, H], scales, ["a"])
        res = E.evaluate(pol, [A, H], ["a"], mass_scales=(0.95, 1.0, 1.05), out_dir=d, figures=False, video=0,
                         perturbed_starts=2, retimed=walkers, log=lambda s: None)
        out[name] = (res, calls, (d / "report.md").read_text(), json.loads((d / "metrics.json").read_text()))
    mp.undo()
    return out


def test_the_retimed_walkers_run_last_in_rollouts_of_their_own(evaluated):
    _, calls, _, _ = evaluated["plain"]
    assert [c[2] for c in calls] == ["eval", "eval, perturbed starts", "eval, held-out perturbed starts"]
    _, calls, _, doc = evaluated["slow"]
    assert [c[2] for c in calls][:3] == ["eval", "eval, perturbed starts", "eval, held-out perturbed starts"]
    plan, ff, prefix = calls[3]
    assert prefix == "eval, other speeds" and ff is None  # their feedforward learnt for their own stride
    assert [s.subject_id for s in plan.subjects] == ["a@0.65x", "h@0.65x"] and plan.mass_scales == (1.0,)
    for c in calls[:3]:  # and in none of the others
        assert not any("@" in s.subject_id for s in c[0].subjects)
    g = doc["retimed"]
    assert list(g["subjects"]) == ["a@0.65x", "h@0.65x"] and g["speed_scales"] == [0.65] and g["mass_scale"] == 1.0
    e = g["subjects"]["a@0.65x"]
    assert e["source_subject_id"] == "a" and e["source_group"] == "trained" and e["speed_scale"] == 0.65
    assert g["subjects"]["h@0.65x"]["source_group"] == "heldout"
    assert e["reference"]["stride_time_s"] == pytest.approx(1.1 / 0.65) and e["reference"]["measured_stride_time_s"] == 1.1
    assert e["policy"]["rmse_rad"]["hip_r"][0] == pytest.approx(0.01, rel=1e-9)  # the walker's own offset: its own record
    assert e["pd_ff"]["cycles"]["kept"] == 10 and "comparison_pd_ff" in e
    assert g["duration_s"] == pytest.approx(22.0) and g["elapsed_s"] >= 0


def test_the_retimed_walkers_are_in_no_other_number(evaluated):
    res0, _, text0, doc0 = evaluated["plain"]
    res, _, text, doc = evaluated["slow"]
    assert "retimed" not in doc0 and "other treadmill speeds" not in text0
    assert set(doc) - set(doc0) == {"retimed"}
    for key in doc0:
        if key not in ("created_utc", "elapsed_s"):
            assert _without(doc[key]) == _without(doc0[key]), key
    # what a leak would look like
    assert list(doc["subjects"]) == ["a", "h"] and doc["overall"]["subjects"] == ["a"]
    assert doc["generalisation"]["heldout_subjects"] == ["h"] and doc["generalisation"]["heldout_overall"]["policy"]["n"] == 1
    assert set(doc["robustness_perturbed"]["subjects"]) == {"a"} and set(doc["heldout_perturbed"]["subjects"]) == {"h"}
    assert set(doc["smoothness_perturbed"]["subjects"]) == {"a", "h"}
    assert all(g["subjects"] == 1 for g in doc["smoothness_perturbed"]["groups"].values())
    # the report without the new section is the report without the flag, line for line
    assert _without_speeds(text) == text0 and text != text0
    heads = [line for line in text.splitlines() if line.startswith("## ")]
    assert heads[heads.index("## At other treadmill speeds (the subjects above, retimed; nominal mass)") - 1].startswith(
        "## Smoothness over perturbed starts")


def test_the_report_section_of_an_evaluation(evaluated):
    res, _, text, doc = evaluated["slow"]
    sec = text.split("## At other treadmill speeds")[1].split("\n## ")[0]
    assert "**not new people**" in sec and "the training subjects and the held-out ones" in sec
    assert "At the nominal link mass only" in sec and "22.0 s each" in sec
    e = doc["retimed"]["subjects"]["a@0.65x"]
    rates = [e[c]["torque_rate_rms"]["all"] for c in CTRLS]
    assert rates[0] < rates[1] < rates[2]  # amplitudes 20 < 25 < 26
    row = [line for line in sec.splitlines() if line.startswith("| a |")]
    assert row == [f"| a | 0.65 | 0.78 | 1.69 | 0.0100 / 0.0100 | {e['pd']['rmse_rad']['hip'][0]:.4f} / "
                   f"{e['pd']['rmse_rad']['knee'][0]:.4f} | {e['comparison']['rmse_reduction_pct']['hip']:+.1f} % / "
                   f"{e['comparison']['rmse_reduction_pct']['knee']:+.1f} % | {rates[0]:.0f} / {rates[1]:.0f} / {rates[2]:.0f} | yes | no |"]
    assert [line for line in sec.splitlines() if line.startswith("| h (held out) |")][0].endswith("| **no** | no |")
    assert ("- ×0.65: the policy below plain PD on both joints in 1 of 1 training subjects and 1 of 1 held-out; smoother "
            "than plain PD in 1 of 1 training subjects and 0 of 1 held-out (PD + ff smoother than plain PD: 0 of 1 "
            "training subjects and 1 of 1 held-out).") in sec


# ------------------------------------------------------------------------------------------------
# the results group and the section, from hand-made inputs


def test_speeds_results_counts_per_scale_and_group():
    walkers = retimed_walkers([A, H], [0.8, 0.65], ["a"])
    # (policy offset, PD offset, policy torque amplitude, PD's) per walker; h@0.65x falls under the policy
    spec = {"a@0.8x": (0.01, 0.04, 20.0, 25.0), "h@0.8x": (0.05, 0.04, 20.0, 25.0),
            "a@0.65x": (0.01, 0.04, 30.0, 25.0), "h@0.65x": (0.01, 0.04, 20.0, 25.0)}
    recs = {}
    for w in walkers:
        p, d, tp, td = spec[w.subject_id]
        fall = 300 if w.subject_id == "h@0.65x" else None
        recs[(w.subject_id, 1.0, "policy")] = E.Record(synthetic_walk(w, p, 0.0, T=2200, torque_amp=tp, fall_at=fall), DT)
        recs[(w.subject_id, 1.0, "pd")] = E.Record(synthetic_walk(w, d, 0.02, T=2200, torque_amp=td), DT)
    g = speeds_results(recs, walkers, ["a"])
    assert list(g["subjects"]) == ["a@0.8x", "h@0.8x", "a@0.65x", "h@0.65x"] and g["speed_scales"] == [0.8, 0.65]
    ap = {k: v["against_pd"] for k, v in g["subjects"].items()}
    assert ap["a@0.8x"] == {"policy_below_pd": {"hip": True, "knee": True}, "policy_below_pd_both": True, "policy_smoother": True}
    assert ap["h@0.8x"]["policy_below_pd_both"] is False and ap["h@0.8x"]["policy_smoother"] is True
    assert ap["a@0.65x"]["policy_below_pd_both"] is True and ap["a@0.65x"]["policy_smoother"] is False
    assert ap["h@0.65x"]["policy_below_pd_both"] is None and ap["h@0.65x"]["policy_smoother"] is None  # fell: no cycles
    by = g["by_scale"]
    assert by["0.8"]["all"] == {"walkers": 2, "policy_below_pd_both": 1, "policy_below_pd_both_of": 2, "policy_smoother": 2, "policy_smoother_of": 2}
    assert by["0.65"]["trained"] == {"walkers": 1, "policy_below_pd_both": 1, "policy_below_pd_both_of": 1, "policy_smoother": 0, "policy_smoother_of": 1}
    assert by["0.65"]["heldout"] == {"walkers": 1, "policy_below_pd_both": 0, "policy_below_pd_both_of": 0, "policy_smoother": 0, "policy_smoother_of": 0}
    assert "fell before a stable cycle (no tracking numbers; see the fell column): h@0.65x policy (3.00 s)" in g["notes"]
    json.dumps(g, allow_nan=False)
    # its summary line names the walker without numbers
    assert speeds_summary("0.65", by["0.65"]) == (
        "- ×0.65: the policy below plain PD on both joints in 1 of 1 training subjects and 0 of 0 held-out (1 without the "
        "numbers); smoother than plain PD in 0 of 1 training subjects and 0 of 0 held-out (1 without the numbers).")


def _m(hip, knee, rate, fell=False):
    return {"rmse_rad": {"hip": [hip, 0.0001], "knee": [knee, 0.0001]}, "torque_rate_rms": {"all": rate}, "fell": fell,
            "fall_time_s": 4.5 if fell else None}


def test_speeds_section_rows_and_summary_from_hand_made_results():
    group = {
        "speed_scales": [0.65], "mass_scale": 1.0, "duration_s": 25.74, "notes": ["h@0.65x / pd: too few foot strikes"],
        "subjects": {
            "2014001@0.65x": {"source_subject_id": "2014001", "source_group": "trained", "speed_scale": 0.65,
                              "reference": {"speed_mps": 0.9243, "stride_time_s": 1.4769},
                              "policy": _m(0.00163, 0.00121, 455.0), "pd": _m(0.00398, 0.00437, 390.1),
                              "comparison": {"rmse_reduction_pct": {"hip": 58.9, "knee": 72.3}},
                              "against_pd": {"policy_smoother": False}},
            "2014101@0.65x": {"source_subject_id": "2014101", "source_group": "heldout", "speed_scale": 0.65,
                              "reference": {"speed_mps": 0.8, "stride_time_s": 1.6},
                              "policy": _m(0.002, 0.003, 300.4), "pd": _m(0.004, 0.002, 310.0, fell=True),
                              "comparison": {"rmse_reduction_pct": {"hip": 50.0, "knee": -50.0}},
                              "against_pd": {"policy_smoother": True}},
        },
        "by_scale": {"0.65": {"all": {}, "trained": {"walkers": 1, "policy_below_pd_both": 1, "policy_below_pd_both_of": 1,
                                                     "policy_smoother": 0, "policy_smoother_of": 1},
                              "heldout": {"walkers": 1, "policy_below_pd_both": 0, "policy_below_pd_both_of": 1,
                                          "policy_smoother": 1, "policy_smoother_of": 1}}},
    }
    L = speeds_section(group)
    assert L[0] == "## At other treadmill speeds (the subjects above, retimed; nominal mass)"
    assert "25.7 s each" in L[2] and "played at ×0.65 their own speed" in L[2] and "(PD + ff" not in L[2]
    assert L[4].endswith("| torque-rate RMS (N·m/s) policy / PD | policy smoother than PD | fell |")
    assert L[6] == "| 2014001 | 0.65 | 0.92 | 1.48 | 0.0016 / 0.0012 | 0.0040 / 0.0044 | +58.9 % / +72.3 % | 455 / 390 | **no** | no |"
    assert L[7] == "| 2014101 (held out) | 0.65 | 0.80 | 1.60 | 0.0020 / 0.0030 | 0.0040 / 0.0020 | +50.0 % / -50.0 % | 300 / 310 | yes | pd at 4.50 s |"
    assert ("- ×0.65: the policy below plain PD on both joints in 1 of 1 training subjects and 0 of 1 held-out; smoother "
            "than plain PD in 0 of 1 training subjects and 1 of 1 held-out.") in L
    assert L[-2:] == ["> h@0.65x / pd: too few foot strikes", ""]
    assert speeds_row("x", group["subjects"]["2014001@0.65x"], with_ff=False) == L[6]
    assert speeds_section({}) == [] and speeds_section({"subjects": {}}) == []
    # markdown places it only when the group has walkers
    base = {"protocol": {"duration_s": 1.0, "dt": 0.01, "transient_cycles": 2, "keep_cycles": 10, "error_threshold_rad": 0.1},
            "subjects": {}}
    assert "## At other treadmill speeds" in markdown({**base, "retimed": group}, ".")
    assert markdown({**base, "retimed": {"subjects": {}}}, ".") == markdown(base, ".")
