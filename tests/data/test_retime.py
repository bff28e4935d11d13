"""A reference played at another treadmill speed (``retimed``, ``gait-mjx data retime``): the pattern over the phase is
kept, its time scaled; bad scales are refused in one line."""

from __future__ import annotations

import json

import jax.numpy as jnp
import numpy as np
import pytest

from gait_mjx.cli import main
from gait_mjx.data.reference import (GaitReference, ReferenceError, default_reference_path, load_references,
                                     reference_state, retimed, retimed_references)


@pytest.fixture(scope="module")
def shipped():
    return load_references(default_reference_path())


def test_retimed_keeps_the_pattern_and_the_stride_length(shipped):
    r = shipped[0]
    s = retimed(r, 0.65)
    assert s.subject_id == f"{r.subject_id}@0.65x"
    assert s.speed_mps == pytest.approx(0.65 * r.speed_mps) and s.stride_time_s == pytest.approx(r.stride_time_s / 0.65)
    assert s.speed_mps * s.stride_time_s == pytest.approx(r.speed_mps * r.stride_time_s)  # stride length kept
    np.testing.assert_array_equal(s.joint_coeffs, r.joint_coeffs)
    np.testing.assert_array_equal(s.height_coeffs, r.height_coeffs)
    c = s.characteristics
    assert c["retimed"] == {"source_subject_id": r.subject_id, "speed_scale": 0.65,
                            "measured_speed_mps": r.speed_mps, "measured_stride_time_s": r.stride_time_s}
    assert c["cadence_steps_per_min"] == pytest.approx(0.65 * r.characteristics["cadence_steps_per_min"])
    assert c["stride_time_s"] == pytest.approx(s.stride_time_s) and c["speed_mps"] == pytest.approx(s.speed_mps)
    assert c["stride_length_m"] == r.characteristics["stride_length_m"]
    assert "retimed" not in r.characteristics  # the source is not changed


@pytest.mark.parametrize("scale", [0.5, 0.8, 1.3])
def test_retimed_rates_scale_with_the_speed(shipped, scale):
    """At the same phase the angles are the same, their rates scale by k and their accelerations by k^2."""
    r = shipped[1]
    a = reference_state(GaitReference.from_subject(r), jnp.float32(0.37))
    b = reference_state(GaitReference.from_subject(retimed(r, scale)), jnp.float32(0.37))
    np.testing.assert_allclose(b.q, a.q, rtol=1e-6)
    np.testing.assert_allclose(b.dq, scale * a.dq, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(b.ddq, scale**2 * a.ddq, rtol=1e-4, atol=1e-4)


def test_retimed_references_order_and_scale_one(shipped):
    out = retimed_references(shipped[:2], [1.0, 0.65])
    assert [s.subject_id for s in out] == [shipped[0].subject_id, f"{shipped[0].subject_id}@0.65x",
                                           shipped[1].subject_id, f"{shipped[1].subject_id}@0.65x"]
    assert out[0] is shipped[0]


@pytest.mark.parametrize("scale, words", [(0.0, "must be finite and > 0"), (-1.0, "must be finite and > 0"),
                                          (float("nan"), "must be finite and > 0"),
                                          (0.2, "field 'stride_time_s'")])
def test_bad_scale_is_refused(shipped, scale, words):
    with pytest.raises(ReferenceError, match=words):
        retimed(shipped[0], scale)


def test_a_retimed_subject_is_not_retimed_again(shipped):
    with pytest.raises(ReferenceError, match="already retimed"):
        retimed(retimed(shipped[0], 0.8), 0.8)
    with pytest.raises(ReferenceError, match="no speed scales"):
        retimed_references(shipped, [])


def test_cli_retime_writes_a_loadable_file_with_its_attribution(tmp_path, capsys):
    out = tmp_path / "slow.json"
    src = default_reference_path()
    assert main(["data", "retime", str(src), "--speed-scales", "1", "0.7", "--subjects", "2014004", "--out", str(out)]) == 0
    assert "2 subjects" in capsys.readouterr().out
    refs = load_references(out)
    assert [r.subject_id for r in refs] == ["2014004", "2014004@0.7x"]
    doc = json.loads(out.read_text())
    assert doc["attribution"].startswith(json.loads(src.read_text())["attribution"])
    assert "Retimed by gait-mjx data retime (speed scales 1 0.7" in doc["attribution"]
    assert doc["settings"]["speed_scales"] == [1.0, 0.7] and doc["built_by"] == "gait-mjx data retime"


def test_cli_retime_bad_input_is_one_line(tmp_path, capsys):
    src = default_reference_path()
    assert main(["data", "retime", str(src), "--speed-scales", "0", "--out", str(tmp_path / "x.json")]) != 0
    err = capsys.readouterr().err.strip()
    assert "\n" not in err and "speed scale 0.0" in err and "must be finite and > 0" in err
    assert not (tmp_path / "x.json").exists()
    assert main(["data", "retime", str(src), "--speed-scales", "0.8", "--out", str(src)]) != 0
    assert "is the input file" in capsys.readouterr().err
