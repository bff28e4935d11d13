"""Reading a run's metrics.jsonl (gait_mjx.training.logging.read_records): bad lines name the file and line; a
torn last line, as in a copy taken while the run writes, is left out only when asked."""

import pytest

from gait_mjx.training.logging import read_records


def test_a_torn_last_line_is_an_error_unless_allowed_and_a_torn_middle_line_always_is(tmp_path):
    (tmp_path / "metrics.jsonl").write_text('{"epoch": 1}\n\n{"epoch": 2}\n{"epoch": 3, "wa')
    with pytest.raises(ValueError, match=r"metrics.jsonl:4: not a JSON record"):
        read_records(tmp_path)
    assert [r["epoch"] for r in read_records(tmp_path, torn_last_ok=True)] == [1, 2]
    (tmp_path / "metrics.jsonl").write_text('{"epoch": 1}\n{"epo\n{"epoch": 3}\n')
    with pytest.raises(ValueError, match=r"metrics.jsonl:2: not a JSON record"):
        read_records(tmp_path, torn_last_ok=True)
    (tmp_path / "metrics.jsonl").unlink()
    with pytest.raises(FileNotFoundError, match="no metrics.jsonl"):
        read_records(tmp_path)
