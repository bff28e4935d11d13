"""experiments/perturbed_start_cycles.py: its summary is the eval's "over perturbed starts" statistic."""

import pytest

from experiments import perturbed_start_cycles as psc


def _row(subject, mass, seed, hip, knee):
    return {"subject": subject, "mass_scale": mass, "seed": seed, "hip_rad": hip, "knee_rad": knee}


def test_the_worst_change_is_of_the_means_over_starts_within_five_percent():
    rows = [_row("a", 1.0, 1, 0.002, 0.002), _row("a", 1.0, 2, 0.002, 0.002),
            _row("a", 1.05, 1, 0.0021, 0.002), _row("a", 1.05, 2, 0.0027, 0.002),  # one bad start: mean +20 %
            _row("a", 0.95, 1, 0.002, 0.0023), _row("a", 0.95, 2, 0.002, 0.0023),
            _row("a", 1.1, 1, 0.01, 0.01), _row("a", 1.1, 2, 0.01, 0.01),  # outside +-5 %: not counted
            _row("b", 1.0, 1, 0.001, 0.001), _row("b", 1.0, 2, 0.001, 0.001),
            _row("b", 1.05, 1, 0.0011, 0.001), _row("b", 1.05, 2, 0.0011, 0.001)]
    out = psc.worst_change(rows, (1, 2))
    assert out["hip"]["change_pct"] == pytest.approx(20.0) and out["hip"]["where"] == "a x1.05"
    assert out["knee"]["change_pct"] == pytest.approx(15.0) and out["knee"]["where"] == "a x0.95"
    assert out["x1_mean_over_subjects_rad"]["hip"] == pytest.approx(0.0015)


def test_a_variant_without_a_setting_is_refused(tmp_path):
    with pytest.raises(SystemExit, match="NAME=KEY=VALUE"):
        psc.main(["--run-dir", str(tmp_path), "--variant", "x", "--out", str(tmp_path / "o.json")])
