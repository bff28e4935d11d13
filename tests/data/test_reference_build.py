"""Cycles, mean cycles, Fourier references, Table 1 and the shipped reference files."""

from __future__ import annotations

import dataclasses
import json
import shutil

import numpy as np
import pytest

from gait_mjx.data import build
from gait_mjx.data.cycles import N_POINTS, periodise, shift_periodic
from gait_mjx.data.fourier import design_matrix
from gait_mjx.data.markers import CycleError, DataError
from gait_mjx.data.reference import (DATA_ATTRIBUTION, HEIGHTS, JOINTS, default_reference_path, load_references,
                                     reference_state, save_references, stack_references)


def test_cycles_per_leg_and_time_normalised(subjects_data):
    for sid, sd in subjects_data.items():
        cyc = sd.reference_cycles
        assert {c.side for c in cyc} == {"right", "left"}, sid
        for c in cyc:
            assert 0.8 <= c.stride_time_s <= 1.6 and 0.55 <= c.stance_frac <= 0.72, (sid, c.stride_time_s, c.stance_frac)
            assert 0.45 <= c.contra_strike_frac <= 0.55
            assert all(v.shape == (N_POINTS,) for v in c.curves.values())
        assert sd.cycles("fast"), sid


def test_fourier_reproduces_every_mean_cycle_within_1_deg(references):
    worst = {}
    for sid, r in references.items():
        a = design_matrix(np.linspace(0, 1, N_POINTS), r.harmonics)
        for i, j in enumerate(JOINTS):
            m = np.asarray(r.mean_cycles[j]["mean"])
            rms = np.degrees(np.sqrt(np.mean((a @ r.joint_coeffs[i] - m) ** 2)))
            assert rms == pytest.approx(r.fit_rms_deg[j], abs=1e-3)
            worst[sid] = max(worst.get(sid, 0.0), rms)
            assert rms < 1.0, (sid, j, rms)
        for i, h in enumerate(HEIGHTS):
            m = np.asarray(r.mean_cycles[h]["mean"])
            assert np.sqrt(np.mean((a @ r.height_coeffs[i] - m) ** 2)) < 0.002, (sid, h)  # < 2 mm
    print("\nworst joint fit RMS [deg] per subject:", {k: round(v, 3) for k, v in sorted(worst.items())})
    assert {r.harmonics for r in references.values()} == {build.DEFAULT_HARMONICS}


def test_left_leg_follows_right_half_a_cycle_later(references):
    for sid, r in references.items():
        d = r.characteristics["contralateral_strike_phase"]
        for q in ("hip", "knee", "ankle"):
            right = np.asarray(r.mean_cycles[f"{q}_r"]["mean"])
            left = np.asarray(r.mean_cycles[f"{q}_l"]["mean"])
            np.testing.assert_allclose(left, shift_periodic(right, d), atol=1e-5)
        assert 0.45 < d < 0.55


def test_reference_state_derivatives_match_finite_differences(references):
    import jax
    import jax.numpy as jnp

    refs = [references[s] for s in build.DEFAULT_SUBJECTS]
    g = stack_references(refs, dtype=jnp.float64) if jax.config.jax_enable_x64 else stack_references(refs)
    one = jax.tree.map(lambda x: x[0], g)
    h = 1e-3
    st0 = reference_state(one, jnp.float32(0.3 - h))
    st1 = reference_state(one, jnp.float32(0.3 + h))
    st = reference_state(one, jnp.float32(0.3))
    t = float(one.stride_time_s)
    fd = (np.asarray(st1.q) - np.asarray(st0.q)) / (2 * h * t)
    np.testing.assert_allclose(np.asarray(st.dq), fd, rtol=2e-2, atol=2e-2)
    # the reference at phase p reproduces the mean cycle
    mc = np.array([refs[0].mean_cycles[j]["mean"][30] for j in JOINTS])
    np.testing.assert_allclose(np.asarray(st.q), mc, atol=np.radians(2.0))
    batched = jax.vmap(reference_state, in_axes=(0, None))(g, jnp.float32(0.5))
    assert batched.q.shape == (5, 7) and batched.heights.shape == (5, 3)


def test_table1_characteristics_plausible(references):
    for sid, r in references.items():
        c = r.characteristics
        assert 0.6 <= c["speed_mps"] <= 1.6 and 0.9 <= c["stride_length_m"] <= 1.6, sid
        assert 75 <= c["cadence_steps_per_min"] <= 135 and 58 <= c["stance_pct"] <= 70, sid
        assert c["stance_pct"] + c["swing_pct"] == pytest.approx(100.0)
        assert 18 <= c["double_support_pct"] <= 38, sid
        assert c["fast"]["speed_mps"] > c["speed_mps"], sid  # C5 is the fast trial
        assert len(c["fast"]["mean_cycles"]["knee_r"]["mean"]) == N_POINTS
        assert c["fast"]["cadence_steps_per_min"] > c["cadence_steps_per_min"], sid
        assert 0.7 <= c["hip_z_min_m"] < c["hip_z_max_m"] <= 0.95
        assert 0.04 <= c["ankle_r_z_min_m"] <= 0.09 and 0.17 <= c["ankle_r_z_max_m"] <= 0.27
        for k in ("mean", "sd"):
            assert all(len(r.mean_cycles[n][k]) == N_POINTS for n in JOINTS + HEIGHTS)
        assert max(np.max(r.mean_cycles[j]["sd"]) for j in JOINTS) > 0  # two cycles: a band exists


def test_shipped_references_are_the_pipeline_output(references):
    default = load_references(default_reference_path())
    held = load_references(default_reference_path().with_name("heldout.json"))
    assert [r.subject_id for r in default] == list(build.DEFAULT_SUBJECTS)
    assert len(held) == 7 and not {r.subject_id for r in held} & set(build.DEFAULT_SUBJECTS)
    for r in default + held:  # the files round floats to 7 significant digits
        np.testing.assert_allclose(r.joint_coeffs, references[r.subject_id].joint_coeffs, rtol=5.1e-7, atol=1e-12)
        np.testing.assert_allclose(r.height_coeffs, references[r.subject_id].height_coeffs, rtol=5.1e-7, atol=1e-12)
    for name in ("default.json", "heldout.json"):
        text = default_reference_path().with_name(name).read_text()
        doc = json.loads(text)
        assert text == json.dumps(doc, separators=(",", ":")) and len(text) < 300_000, (name, len(text))  # compact
        assert doc["attribution"] == DATA_ATTRIBUTION and "CC BY 4.0" in doc["attribution"]


def test_save_references_compact_and_rounded(references, tmp_path):
    refs = [references["2014001"], references["2014004"]]
    out = tmp_path / "r.json"
    save_references(out, refs, harmonics=refs[0].harmonics, note="x")
    text = out.read_text()
    doc = json.loads(text)
    assert text == json.dumps(doc, separators=(",", ":"))  # compact: no indentation, no spaces between items
    assert [d["subject_id"] for d in doc["subjects"]] == ["2014001", "2014004"] and doc["note"] == "x"
    assert set(doc["subjects"][0]) == set(refs[0].to_json())  # same fields as before
    coeffs = [c for d in doc["subjects"] for row in d["joint_coeffs"] for c in row]
    assert all(float(f"{c:.7g}") == c for c in coeffs)  # 7 significant digits
    assert any(float(f"{c:.6g}") != c for c in coeffs)  # ... and not fewer
    back = load_references(out)
    for a, b in zip(back, refs):
        np.testing.assert_allclose(a.joint_coeffs, b.joint_coeffs, rtol=5.1e-7, atol=1e-12)
        np.testing.assert_allclose(a.height_coeffs, b.height_coeffs, rtol=5.1e-7, atol=1e-12)
        assert a.characteristics["stride_time_s"] == pytest.approx(b.characteristics["stride_time_s"], rel=1e-6)
    att = default_reference_path().with_name("ATTRIBUTION.md").read_text()
    assert "CC BY 4.0" in att and "10.1038/s41597-019-0124-4" in att


def test_periodise_and_shift():
    x = np.linspace(0, 1, N_POINTS)
    c = np.sin(2 * np.pi * x) + 0.3 * x
    p = periodise(c)
    assert p[0] == pytest.approx(p[-1])
    np.testing.assert_allclose(shift_periodic(np.sin(2 * np.pi * x), 0.25), np.sin(2 * np.pi * (x - 0.25)), atol=2e-3)


def test_trial_without_full_cycle(source, marker_map, tmp_path):
    from gait_mjx.data.io import read_trial

    ms = read_trial(source / "2014001" / "2014001_C4_05.c3d")
    short = dataclasses.replace(ms, positions=ms.positions[:80], events=[e for e in ms.events if e.time_s < 0.8])
    with pytest.raises(CycleError, match=r"2014001_C4_05\.c3d: no full gait cycle \(need two foot strikes"):
        build.process_trial(source / "2014001" / "2014001_C4_05.c3d", marker_map, ms=short)


def test_subject_folder_without_trials(tmp_path, source):
    (tmp_path / "S1").mkdir()
    (tmp_path / "S1" / "notes.txt").write_text("x")
    shutil.copy(source / "2014001" / "2014001_ST.c3d", tmp_path / "S1" / "S1_ST.c3d")
    with pytest.raises(DataError, match=r"S1: subject folder has no walking trials .*found \['S1_ST\.c3d'\]"):
        build.build_references(tmp_path)
    # --source may be one subject's folder (docs/data.md): S1 itself is then the subject, still without trials
    with pytest.raises(DataError, match=r"S1: subject folder has no walking trials"):
        build.build_references(tmp_path / "S1")
    (tmp_path / "empty").mkdir()
    with pytest.raises(DataError, match="no subject folders"):
        build.build_references(tmp_path / "empty")
    with pytest.raises(DataError, match=r"subject folder\(s\) \['X9'\] not found"):
        build.build_references(tmp_path, ["X9"])
