"""experiments/torque_rate_by_phase.py: the phase binning adds up, and bad arguments are refused before any ILC."""

import numpy as np
import pytest

from experiments import torque_rate_by_phase as trp


def test_bins_hold_each_samples_square_once():
    rng = np.random.default_rng(0)
    phase = rng.uniform(0.0, 1.0, 2000)
    sq = np.where(phase > 0.9, 100.0, 1.0)  # all the roughness in the last tenth of the cycle
    ms, share = trp.by_phase({"sq": sq, "phase": phase}, 10)
    assert share.sum() == pytest.approx(1.0)
    np.testing.assert_allclose(ms, [1.0] * 9 + [100.0])
    assert share[-1] == pytest.approx(100.0 * np.sum(phase > 0.9) / np.sum(sq))
    ms1, share1 = trp.by_phase({"sq": sq, "phase": np.full(2000, 0.9999)}, 4)  # the top edge stays in the last bin
    assert share1.tolist() == [0.0, 0.0, 0.0, 1.0] and ms1[-1] == pytest.approx(sq.mean())


@pytest.mark.parametrize("argv", [["--bins", "0"], ["--seconds", "2", "--transient-s", "3"], ["--transient-s", "-1"]])
def test_bad_arguments_are_refused(argv, tmp_path):
    with pytest.raises(SystemExit, match="--bins must be >= 1"):
        trp.main(argv + ["--out", str(tmp_path / "o.json")])
    assert not (tmp_path / "o.json").exists()
