"""Issue 15, data side: exact TRC/CSV row lengths, atomic outputs, output path checks, clear one-line errors."""

from __future__ import annotations

import contextlib
import json
import resource
import shutil
import signal

import numpy as np
import pytest

from gait_mjx.cli import main
from gait_mjx.data.io import read_trial, write_csv, write_trc
from gait_mjx.data.markers import FormatError, MarkerSet


@pytest.fixture
def small_set(real_trial):
    return MarkerSet(real_trial.names[:6], real_trial.positions[:30, :6], real_trial.rate_hz, source="x")


def _drop_cell(path, line_no: int, sep: str) -> None:
    lines = path.read_text().splitlines()
    parts = lines[line_no - 1].split(sep)
    del parts[5]  # one coordinate cell: every later coordinate of the row would shift
    lines[line_no - 1] = sep.join(parts)
    path.write_text("\n".join(lines) + "\n")


def test_trc_row_missing_a_cell_names_the_line(small_set, tmp_path):
    f = tmp_path / "t.trc"
    write_trc(small_set, f)
    _drop_cell(f, 10, "\t")
    with pytest.raises(FormatError, match=r"t\.trc: line 10: .*19 cells.*expected 20"):
        read_trial(f)


def test_trc_row_with_an_extra_cell_names_the_line(small_set, tmp_path):
    f = tmp_path / "t.trc"
    write_trc(small_set, f)
    lines = f.read_text().splitlines()
    lines[11] += "\t1.0"
    f.write_text("\n".join(lines) + "\n")
    with pytest.raises(FormatError, match=r"line 12: .*21 cells.*expected 20"):
        read_trial(f)


def test_csv_ragged_row_names_the_line(small_set, tmp_path):
    f = tmp_path / "t.csv"
    write_csv(small_set, f)
    _drop_cell(f, 7, ",")
    with pytest.raises(FormatError, match=r"t\.csv: line 7: 18 cells, expected 19"):
        read_trial(f)


@contextlib.contextmanager
def file_size_limit(n_bytes: int):
    """Writes past ``n_bytes`` fail with OSError (EFBIG), as on a full disk, midway through a file."""
    soft, hard = resource.getrlimit(resource.RLIMIT_FSIZE)
    old = signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
    resource.setrlimit(resource.RLIMIT_FSIZE, (n_bytes, hard))
    try:
        yield
    finally:
        resource.setrlimit(resource.RLIMIT_FSIZE, (soft, hard))
        signal.signal(signal.SIGXFSZ, old)


def test_reference_write_failing_midway_keeps_the_old_file(tmp_path):
    from gait_mjx.data.reference import default_reference_path, load_references, save_references

    out = tmp_path / "ref.json"
    shutil.copy(default_reference_path(), out)
    before = out.read_bytes()
    subjects = load_references(out)
    with pytest.raises(OSError), file_size_limit(len(before) // 2):
        save_references(out, subjects + subjects[:1])
    assert out.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["ref.json"]  # no temporary file left


def test_csv_write_failing_midway_keeps_the_old_file(small_set, tmp_path):
    out = tmp_path / "t.csv"
    write_csv(small_set, out)
    before = out.read_bytes()
    big = MarkerSet(small_set.names, np.repeat(small_set.positions, 20, axis=0), small_set.rate_hz, source="x")
    with pytest.raises(OSError), file_size_limit(len(before) + 100):
        write_csv(big, out)
    assert out.read_bytes() == before
    with pytest.raises(OSError), file_size_limit(len(before) + 100):
        write_trc(big, out.with_suffix(".trc"))
    assert not out.with_suffix(".trc").exists()


def test_config_write_failing_midway_keeps_the_old_file(tmp_path):
    from gait_mjx.config import save_config
    from gait_mjx.configs import load_named_config

    out = tmp_path / "config.json"
    save_config(load_named_config("cpu"), out)
    before = out.read_bytes()
    with pytest.raises(OSError), file_size_limit(len(before) // 2):
        save_config(load_named_config("paper"), out)
    assert out.read_bytes() == before


def test_angles_refuses_to_overwrite_its_input(source, tmp_path, capsys):
    trial = tmp_path / "2014001_C4_05.c3d"
    shutil.copy(source / "2014001" / "2014001_C4_05.c3d", trial)
    before = trial.read_bytes()
    assert main(["data", "angles", str(trial), "--out", str(trial)]) == 2
    err = capsys.readouterr().err
    assert "is the input file" in err and err.count("\n") == 1
    assert main(["data", "angles", str(trial), "--static", str(trial), "--out", str(tmp_path / "." / trial.name)]) == 2
    assert trial.read_bytes() == before


def test_build_refuses_an_output_that_is_a_trial(source, tmp_path, capsys):
    trial = tmp_path / "2014004_C4_02.c3d"
    shutil.copy(source / "2014004" / "2014004_C4_02.c3d", trial)
    before = trial.read_bytes()
    assert main(["data", "build", "--source", str(tmp_path), "--files", str(trial), "--subject-id", "2014004",
                 "--height", "1.7", "--mass", "70", "--out", str(trial)]) == 2
    assert "is the input file" in capsys.readouterr().err
    assert trial.read_bytes() == before


def test_fast_trials_only_is_one_clear_line(source, tmp_path, capsys):
    sub = tmp_path / "2014001"
    sub.mkdir()
    shutil.copy(source / "2014001" / "2014001_C5_01.c3d", sub)
    assert main(["data", "build", "--source", str(sub), "--height", "1.7", "--mass", "70", "--out", str(tmp_path / "r.json")]) == 2
    err = capsys.readouterr().err
    assert "only fast" in err and "_C5_" in err and str(sub) in err and "stack" not in err
    assert not (tmp_path / "r.json").exists()


def test_files_need_a_subject_id(source, tmp_path, capsys):
    f = str(source / "2014004" / "2014004_C4_02.c3d")
    assert main(["data", "build", "--source", str(source), "--files", f, "--out", str(tmp_path / "r.json")]) == 2
    assert "--files needs --subject-id" in capsys.readouterr().err


@pytest.mark.parametrize("flag,value,key", [("--max-gap", "-5", "max_gap_frames"), ("--cutoff", "0", "cutoff_hz"),
                                            ("--cutoff", "nan", "cutoff_hz"), ("--order", "0", "order")])
def test_filter_options_are_range_checked(source, tmp_path, capsys, flag, value, key):
    trial = source / "2014001" / "2014001_C4_05.c3d"
    assert main(["data", "angles", str(trial), flag, value, "--out", str(tmp_path / "a.csv")]) == 2
    err = capsys.readouterr().err
    assert key in err and flag in err
    assert not (tmp_path / "a.csv").exists()


def test_os_errors_name_the_path(tmp_path, capsys):
    blocker = tmp_path / "file"
    blocker.write_text("x")
    from gait_mjx.data.reference import default_reference_path

    rc = main(["data", "show", str(default_reference_path()), "--figures", str(blocker / "figs")])
    err = capsys.readouterr().err
    assert rc == 2 and str(blocker) in err and err.count("\n") == 1
