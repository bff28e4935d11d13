"""`gait-mjx data build|show|angles` end to end, and one-line errors for bad input."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from gait_mjx.cli import main
from gait_mjx.data.reference import load_references


def test_build_show_angles(source, tmp_path, capsys):
    out = tmp_path / "ref.json"
    assert main(["data", "build", "--source", str(source), "--subjects", "2014001", "--out", str(out)]) == 0
    (r,) = load_references(out)
    assert r.subject_id == "2014001" and r.harmonics == 6 and r.sources == ["2014001_C4_05.c3d"]
    assert max(r.fit_rms_deg[j] for j in ("hip_r", "knee_r", "ankle_r", "trunk")) < 1.0

    figs = tmp_path / "figs"
    assert main(["data", "show", str(out), "--figures", str(figs)]) == 0
    text = capsys.readouterr().out
    assert "peak knee flex. swing [deg]" in text and "2014001" in text and "double support [%]" in text
    assert sorted(p.name for p in figs.glob("*.png")) == ["angles.png", "eq_angles.png", "heights.png"]
    assert all(p.stat().st_size > 10_000 for p in figs.glob("*.png"))

    csv_out = tmp_path / "angles.csv"
    trial = source / "2014001" / "2014001_C4_05.c3d"
    assert main(["data", "angles", str(trial), "--static", str(source / "2014001" / "2014001_ST.c3d"), "--out", str(csv_out)]) == 0
    rows = list(csv.reader(csv_out.open()))
    assert rows[0][:8] == ["time_s", "hip_r_deg", "knee_r_deg", "ankle_r_deg", "hip_l_deg", "knee_l_deg", "ankle_l_deg", "trunk_deg"]
    data = np.array(rows[1:], dtype=float)
    assert data.shape[0] == 156 and data[1, 0] == pytest.approx(0.01)
    assert 50 < data[:, 2].max() < 75  # right knee peak in swing, degrees


def test_build_from_files_with_user_marker_map(source, tmp_path, capsys):
    mp = tmp_path / "map.json"
    mp.write_text('{"trunk_top": ["R_SAE", "L_SAE"]}')
    out = tmp_path / "one.json"
    files = [str(source / "2014004" / f) for f in ("2014004_C4_02.c3d", "2014004_ST.c3d")]
    assert main(["data", "build", "--source", str(source), "--files", *files, "--subject-id", "2014004",
                 "--marker-map", str(mp), "--out", str(out)]) == 0
    (r,) = load_references(out)
    assert r.subject_id == "2014004" and r.mass_kg == 72.5 and "fast" not in r.characteristics


def test_bad_input_is_one_line(tmp_path, capsys):
    bad = tmp_path / "bad.c3d"
    bad.write_text("not a c3d")
    assert main(["data", "angles", str(bad), "--out", str(tmp_path / "x.csv")]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "bad.c3d: not a C3D file" in err and "Traceback" not in err
    empty = tmp_path / "e"
    empty.mkdir()
    assert main(["data", "build", "--source", str(empty), "--out", str(tmp_path / "r.json")]) == 2
    assert "no subject folders" in capsys.readouterr().err
    assert main(["data", "show", str(tmp_path / "missing.json")]) == 2
    assert "no such reference file" in capsys.readouterr().err


def test_build_from_one_subject_folder(source, tmp_path):
    import shutil

    sub = tmp_path / "2014019"
    shutil.copytree(source / "2014019", sub)
    out = tmp_path / "r.json"
    assert main(["data", "build", "--source", str(sub), "--height", "1.76", "--mass", "73.8", "--out", str(out)]) == 0
    (r,) = load_references(out)
    assert r.subject_id == "2014019" and r.height_m == 1.76 and "fast" in r.characteristics
