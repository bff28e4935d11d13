"""experiments/pd_delay.py: the best plain-PD gain per sensing delay."""

from experiments.pd_delay import best_per_delay


def _r(delay, kp, kd, subject, err, rate, up=True):
    return {"delay_ms": delay, "kp_scale": kp, "kd_scale": kd, "subject": subject, "stayed_up": up,
            "hip_rmse_rad": err / 2 if up else None, "knee_rmse_rad": err / 2 if up else None,
            "torque_rate_rms_nm_per_s": rate if up else None}


def test_the_best_gain_per_delay_skips_falls_and_chatter():
    rows = [_r(0, 1, 1, "a", 0.04, 400), _r(0, 1, 1, "b", 0.04, 400),
            _r(0, 8, 1, "a", 0.01, 800), _r(0, 8, 1, "b", 0.01, 800),
            _r(4, 1, 1, "a", 0.05, 500), _r(4, 1, 1, "b", 0.05, 500),
            _r(4, 8, 1, "a", 0.005, 9000), _r(4, 8, 1, "b", 0.005, 9000),  # chatter: > 5 x 400
            _r(4, 4, 1, "a", 0.02, 600), _r(4, 4, 1, "b", 0.0, 0, up=False)]  # a fall
    best = best_per_delay(rows, 400.0)
    assert best[0]["kp_scale"] == 8 and best[4]["kp_scale"] == 1
