"""experiments/torque_rate_over_starts.py: bad arguments are refused with what to change (its statistic is the
eval's own, tested in test_perturbed.py)."""

import pytest

from experiments import torque_rate_over_starts as tro


def test_a_run_without_a_name_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="NAME=RUN_DIR"):
        tro.main(["--run", str(tmp_path), "--out", str(tmp_path / "o.json")])
    assert not (tmp_path / "o.json").exists()


def test_no_start_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="--starts 0"):
        tro.main(["--run", f"a={tmp_path}", "--starts", "0", "--out", str(tmp_path / "o.json")])
