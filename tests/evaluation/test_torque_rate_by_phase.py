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


@pytest.mark.parametrize("hz", ["0", "-5", "60"])
def test_a_phase_locked_band_past_nyquist_is_refused(hz, tmp_path):
    with pytest.raises(SystemExit, match="--locked-max-hz"):
        trp.main(["--locked-max-hz", hz, "--out", str(tmp_path / "o.json")])
    assert not (tmp_path / "o.json").exists()


def test_band_rms_adds_up_and_puts_a_tone_in_its_band():
    dt, t = 0.01, np.arange(2000) * 0.01
    d = np.stack([3.0 * np.sin(2 * np.pi * 2.0 * t), np.sin(2 * np.pi * 30.0 * t) + 0.5], axis=1)  # 2 Hz, 30 Hz + offset
    bands = trp.band_rms(d, dt, trp.RATE_BANDS_HZ)
    whole = float(np.sqrt(np.mean(d ** 2)))
    assert np.sqrt(sum(v ** 2 for v in bands.values())) == pytest.approx(whole, rel=1e-9)  # Parseval, odd and even length
    assert np.sqrt(sum(v ** 2 for v in trp.band_rms(d[:-1], dt, trp.RATE_BANDS_HZ).values())) == pytest.approx(
        float(np.sqrt(np.mean(d[:-1] ** 2))), rel=1e-9)
    # each column's mean square is averaged over the two joints; the 2 Hz tone and the offset in 0-5 Hz, 30 Hz in 20-40
    assert bands["0-5"] == pytest.approx(np.sqrt((4.5 + 0.25) / 2), rel=1e-6)
    assert bands["20-40"] == pytest.approx(np.sqrt(0.5 / 2), rel=1e-6)
    assert bands["5-10"] < 1e-9 and bands["10-20"] < 1e-9 and bands["40-50"] < 1e-9


def test_rate_split_locks_what_repeats_every_stride_and_not_the_rest():
    dt, stride = 0.01, 1.0
    rng = np.random.default_rng(1)
    t = np.arange(1500) * dt
    phase = (t / stride) % 1.0
    gait = np.stack([20 * np.sin(2 * np.pi * phase) + 5 * np.cos(2 * np.pi * 3 * phase)] * 2, axis=1)  # repeats every stride
    noise = rng.normal(0.0, 0.5, gait.shape)  # repeats never
    r = {"last": gait + noise, "last_phase": phase}
    out = trp.rate_split(r, dt, stride, locked_max_hz=10.0)
    assert out["locked_harmonics"] == 10
    rate = lambda x: float(np.sqrt(np.mean((np.diff(x, axis=0) / dt) ** 2)))  # noqa: E731
    assert out["whole"] == pytest.approx(rate(gait + noise))
    assert out["phase_locked"] == pytest.approx(rate(gait), rel=0.05)
    assert out["not_locked"] == pytest.approx(rate(noise), rel=0.05)
    # the two parts' mean squares add up to the whole's with their cross term
    assert out["phase_locked"] ** 2 + out["not_locked"] ** 2 + out["cross_ms"] == pytest.approx(out["whole"] ** 2, rel=1e-9)
    clean = trp.rate_split({"last": gait, "last_phase": phase}, dt, stride, locked_max_hz=10.0)
    assert clean["not_locked"] < 1e-6 * clean["whole"]
