"""experiments/feedforward_candidates_mass.py on one subject and two ILC iterations: every candidate at every
mass scale, the kept one flagged, and its nominal-mass error the one the env's own MJX check kept it for."""

import json

import numpy as np
import pytest

from experiments import feedforward_candidates_mass


@pytest.mark.slow
def test_every_candidate_at_every_mass_scale_and_the_kept_one_agrees_with_the_env(tmp_path):
    out = tmp_path / "cands.json"
    overrides = ["run.subjects=2014019", "run.mass_scales=0.95,1.0", "env.control.feedforward_iterations=2",
                 "env.control.feedforward_window_s=4", "env.control.feedforward_transient_s=1",
                 "env.control.feedforward_check_s=3"]
    assert feedforward_candidates_mass.main(["--config", "cpu", "--out", str(out), *overrides]) == 0
    doc = json.loads(out.read_text())
    rows = doc["rows"]
    assert sorted({(r["mass_scale"], r["iteration"]) for r in rows}) == [(m, k) for m in (0.95, 1.0) for k in range(3)]
    assert all(r["subject"] == "2014019" for r in rows)
    kept = [r for r in rows if r["kept"]]
    assert len(kept) == 2 and len({r["iteration"] for r in kept}) == 1  # one kept iteration, at both scales
    assert all(np.isfinite(r["hip_rmse_rad"]) and 0 < r["hip_rmse_rad"] < 0.1 for r in rows)

    # the env's check ran the same candidates on the nominal walker: the kept one is the best there, and this
    # script's nominal-scale errors are that check's (another batch of the same rollouts)
    from experiments._common import config_and_subjects
    from gait_mjx.training.run import make_env

    _, cfg, subjects = config_and_subjects("cpu", overrides)
    res = make_env(cfg, subjects).feedforward_results["2014019"]
    assert kept[0]["iteration"] == res.best_iteration
    nominal = sorted((r for r in rows if r["mass_scale"] == 1.0), key=lambda r: r["iteration"])
    np.testing.assert_allclose([[r["hip_rmse_rad"], r["knee_rmse_rad"]] for r in nominal], res.check_rmse_rad, rtol=1e-3)
    k95, k1 = (next(r for r in kept if r["mass_scale"] == m) for m in (0.95, 1.0))
    assert doc["kept_change_pct"]["2014019"]["x0.95"]["hip"] == pytest.approx(100 * (k95["hip_rmse_rad"] / k1["hip_rmse_rad"] - 1))
