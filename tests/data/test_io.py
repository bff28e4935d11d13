"""Readers (C3D, TRC, CSV), units, and bad input files."""

from __future__ import annotations

import numpy as np
import pytest

from gait_mjx.data.io import detect_units, read_trial, write_csv, write_trc
from gait_mjx.data.markers import FormatError, MarkerError, MarkerSet


def test_c3d_reads_markers_events_and_force_plates(real_trial):
    ms = real_trial
    assert ms.units_read == "mm" and ms.rate_hz == 100.0
    assert len(ms.names) == 52 and "R_FTC" in ms.names
    # metres: the trochanter is 0.7-1.0 m above the floor
    z = np.nanmean(ms.marker("R_FTC")[:, 2])
    assert 0.6 < z < 1.1, z
    kinds = {(e.kind, e.side) for e in ms.events}
    assert kinds == {("strike", "right"), ("strike", "left"), ("off", "right"), ("off", "left")}
    assert ms.analog_rate_hz == 1500.0 and len(ms.force_plates) == 2
    assert ms.force_plates[0].corners_m.shape == (4, 3)
    assert np.abs(ms.force_plates[0].fz).max() > 500  # body weight on the plate, N


@pytest.mark.parametrize("fmt,units", [("trc", "mm"), ("trc", "m"), ("csv", "mm"), ("csv", "m")])
def test_trc_and_csv_round_trip_a_real_trial(real_trial, tmp_path, fmt, units):
    ms = MarkerSet(real_trial.names[:12], real_trial.positions[:, :12], real_trial.rate_hz, source="x")
    f = tmp_path / f"t.{fmt}"
    (write_trc if fmt == "trc" else write_csv)(ms, f, units=units)
    back = read_trial(f)
    assert back.names == ms.names and back.units_read == units
    assert back.rate_hz == pytest.approx(100.0, rel=1e-6)
    np.testing.assert_allclose(back.positions, ms.positions, atol=2e-5)


def test_units_detected_when_not_declared(real_trial, tmp_path):
    ms = MarkerSet(real_trial.names[:4], real_trial.positions[:, :4], 100.0, source="x")
    for units, scale in (("mm", 1e3), ("m", 1.0)):
        f = tmp_path / f"u_{units}.csv"
        cols = [f"{n}_{a}" for n in ms.names for a in "XYZ"]
        data = ms.positions.reshape(ms.n_frames, -1) * scale
        np.savetxt(f, data, delimiter=",", header="# rate_hz=100\n" + ",".join(cols), comments="")
        back = read_trial(f)
        assert back.units_read == units
        np.testing.assert_allclose(back.positions, ms.positions, atol=1e-6)
    assert detect_units(ms.positions * 1e3) == "mm" and detect_units(ms.positions) == "m"


def test_declared_units_contradicting_the_data_are_refused(real_trial, tmp_path):
    ms = MarkerSet(real_trial.names[:4], real_trial.positions[:, :4], 100.0, source="x")
    f = tmp_path / "wrong.csv"
    write_csv(ms, f, units="m")  # values in metres ...
    f.write_text(f.read_text().replace("[m]", "[mm]"))  # ... but labelled mm
    with pytest.raises(FormatError, match=r"wrong\.csv.*says 'mm'.*looks like 'm'"):
        read_trial(f)


def test_zero_samples_become_missing(real_trial, tmp_path):
    ms = MarkerSet(real_trial.names[:3], real_trial.positions[:, :3].copy(), 100.0, source="x")
    f = tmp_path / "z.trc"
    ms.positions[10:13, 0] = 0.0
    write_trc(ms, f)
    back = read_trial(f)
    assert np.isnan(back.positions[10:13, 0]).all() and np.isfinite(back.positions[:10, 0]).all()


def test_text_file_named_c3d(tmp_path):
    f = tmp_path / "fake.c3d"
    f.write_text("frame,x,y,z\n1,2,3,4\n" * 100)
    with pytest.raises(FormatError, match=r"fake\.c3d: not a C3D file"):
        read_trial(f)


def test_binary_file_named_csv_and_trc(tmp_path, source):
    for ext in ("csv", "trc"):
        f = tmp_path / f"bin.{ext}"
        f.write_bytes((source / "2014001" / "2014001_ST.c3d").read_bytes())
        with pytest.raises(FormatError, match=rf"bin\.{ext}: not a"):
            read_trial(f)


def test_truncated_c3d(tmp_path, source):
    raw = (source / "2014001" / "2014001_C4_05.c3d").read_bytes()
    f = tmp_path / "cut.c3d"
    f.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(FormatError, match=r"cut\.c3d: truncated C3D: the header announces 322112 bytes"):
        read_trial(f)
    f.write_bytes(b"")
    with pytest.raises(FormatError, match="empty file"):
        read_trial(f)


def test_empty_csv_and_header_only(tmp_path):
    f = tmp_path / "empty.csv"
    f.write_text("")
    with pytest.raises(FormatError, match=r"empty\.csv: empty CSV; expected a header row"):
        read_trial(f)
    f.write_text("time,A_X,A_Y,A_Z\n")
    with pytest.raises(FormatError, match="header but no data rows"):
        read_trial(f)


def test_duplicate_marker_names(tmp_path, real_trial):
    f = tmp_path / "dup.csv"
    f.write_text("time,A_X,A_Y,A_Z,A_X,A_Y,A_Z\n0,1,2,3,4,5,6\n0.01,1,2,3,4,5,6\n")
    with pytest.raises(FormatError, match=r"dup\.csv: duplicate marker names.*'A'"):
        read_trial(f)
    ms = MarkerSet(["A", "B"], real_trial.positions[:, :2], 100.0, source="x")
    g = tmp_path / "dup.trc"
    write_trc(ms, g)
    g.write_text(g.read_text().replace("\tB\t", "\tA\t"))
    with pytest.raises(MarkerError, match=r"dup\.trc: duplicate marker names \['A'\]"):
        read_trial(g)


def test_unknown_extension_and_missing_file(tmp_path):
    f = tmp_path / "a.xlsx"
    f.write_text("x")
    with pytest.raises(FormatError, match=r"unknown trial extension '\.xlsx'"):
        read_trial(f)
    with pytest.raises(FormatError, match="no such file"):
        read_trial(tmp_path / "nope.c3d")


def test_duplicate_marker_names_in_c3d(tmp_path, source):
    raw = (source / "2014001" / "2014001_C4_05.c3d").read_bytes()
    assert raw.count(b"L_IPS") >= 1
    f = tmp_path / "dup.c3d"
    f.write_bytes(raw.replace(b"L_IPS", b"L_IAS", 1))  # two markers now called L_IAS
    with pytest.raises(MarkerError, match=r"dup\.c3d: duplicate marker names \['L_IAS'\]"):
        read_trial(f)
