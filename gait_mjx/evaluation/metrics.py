"""Tracking, torque and gait metrics of one recorded walker (pure NumPy; no JAX, no MuJoCo).

Everything here works on plain arrays sampled at a fixed control period ``dt`` (s):

* gait cycles from the right foot's contact signal: a *strike* is a rising edge of contact, debounced
  (off-gaps shorter than ``min_off_s`` inside a stance are bounces and filled, contacts shorter than
  ``min_on_s`` are brief touches and dropped, strikes closer than ``min_interval_s`` to the previous one
  are ignored);
  a cycle runs from one strike to the next. The first ``transient_cycles`` are dropped, the next
  ``keep_cycles`` (10, the method's protocol) are kept; a fall ends the usable record.
* per-cycle RMSE of each tracked joint (rad and deg) -> mean +- sd over the kept cycles (sample sd, ddof=1),
  maximum absolute error, time after which the error stays below a threshold (0.1 rad, the method's),
* torque minimum / maximum, RMS of the torque derivative (smoothness; finite differences over ``dt``; also of
  the control step's mean torque and at the physics rate, ``torque_rate_by_sampling``, where the record has them),
  effort (mean over time of sum_i tau_i^2, the quantity Eq. 28 penalises), walking speed.

Joint names follow ``gait_mjx.data.reference.JOINTS``; the tracked (actuated) joints are
``TRACKED = (hip_r, knee_r, hip_l, knee_l)`` and torques arrive in that order (ankles, when driven, after).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Mapping, Sequence

import numpy as np

# Same order as gait_mjx.data.reference.JOINTS (kept literal so this module imports nothing heavy).
JOINTS = ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l", "trunk")
TRACKED = ("hip_r", "knee_r", "hip_l", "knee_l")
ACTUATED = ("hip_r", "knee_r", "hip_l", "knee_l", "ankle_r", "ankle_l")  # torque column order
LEG_GROUPS = {"hip": ("hip_r", "hip_l"), "knee": ("knee_r", "knee_l")}

# The method's reported numbers (METHOD.md, "Results to reproduce").
METHOD = {
    "rmse_rad": {"hip": (0.028, 0.003), "knee": (0.035, 0.004)},
    "torque_range_nm": {"hip": (0.0, 50.0), "knee": (-10.0, 60.0)},
    "error_threshold_rad": 0.1,
    "reduction_vs_pd_pct": 60.0,
    "mass_robustness_max_increase_pct": {"hip": 8.0, "knee": 10.0},
    "mass_scales": (0.95, 1.05),
    "stable_cycles": 10,
}


class MetricsError(ValueError):
    """Signals that cannot be evaluated (wrong shapes, too few cycles); the message says what is wrong."""


@dataclasses.dataclass(frozen=True)
class CycleConfig:
    """How gait cycles are found and which are kept (all times in s)."""

    transient_cycles: int = 2  # dropped at the start (the method's "fast transient")
    keep_cycles: int = 10  # the method's 10 stable cycles
    min_off_s: float = 0.05  # off-gaps shorter than this inside a stance are bounces (filled)
    min_on_s: float = 0.03  # contacts shorter than this are brief touches (dropped)
    min_interval_s: float = 0.4  # strikes closer together than this are chatter (stride >= 0.4 s)
    min_interval_stride_frac: float = 0.5  # ... or closer than this fraction of the subject's stride time
    # a cycle is a stride only if strike-to-strike lies within this fraction of the subject's stride time;
    # other cycles (strikes of a dragging foot, stumbles) are flagged and not kept as stable cycles
    stride_tolerance_frac: float = 0.15
    error_threshold_rad: float = 0.1

    def __post_init__(self):
        if self.transient_cycles < 0 or self.keep_cycles < 1:
            raise MetricsError(f"cycles: transient_cycles must be >= 0 and keep_cycles >= 1, got {self.transient_cycles}, {self.keep_cycles}")
        for name in ("min_off_s", "min_on_s", "min_interval_s"):
            if getattr(self, name) < 0:
                raise MetricsError(f"cycles: {name} must be >= 0, got {getattr(self, name)}")

    @property
    def cycles_needed(self) -> int:
        return self.transient_cycles + self.keep_cycles


# --------------------------------------------------------------------------------------------------
# basic signal metrics


def rmse(err: np.ndarray, axis: int = 0) -> np.ndarray:
    """Root mean square of ``err`` along ``axis``."""
    err = np.asarray(err, dtype=np.float64)
    return np.sqrt(np.mean(err**2, axis=axis))


def mean_sd(values: np.ndarray, axis: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Mean and sample standard deviation (ddof=1; 0 for a single value) along ``axis``."""
    v = np.asarray(values, dtype=np.float64)
    n = v.shape[axis]
    if n == 0:
        nan = np.full(np.delete(v.shape, axis), np.nan)
        return nan, nan
    sd = np.std(v, axis=axis, ddof=1) if n > 1 else np.zeros_like(np.take(v, 0, axis=axis))
    return np.mean(v, axis=axis), sd


def time_below(err: np.ndarray, dt: float, threshold: float = 0.1) -> np.ndarray:
    """Time (s) from the first sample after which ``|err|`` stays below ``threshold`` to the end.

    ``err`` [T] or [T, J]. 0 if it is below all along; ``inf`` if the last sample is not below (never settles).
    The time of sample ``t`` is ``t * dt``.
    """
    a = np.abs(np.asarray(err, dtype=np.float64))
    squeeze = a.ndim == 1
    if squeeze:
        a = a[:, None]
    T = a.shape[0]
    above = ~(a < threshold)  # NaN counts as above
    out = np.empty(a.shape[1])
    for j in range(a.shape[1]):
        idx = np.flatnonzero(above[:, j])
        if idx.size == 0:
            out[j] = 0.0
        elif idx[-1] == T - 1:
            out[j] = math.inf
        else:
            out[j] = (idx[-1] + 1) * dt
    return out[0] if squeeze else out


def derivative_rms(x: np.ndarray, dt: float) -> np.ndarray:
    """RMS of the finite-difference derivative ``diff(x) / dt`` along time (axis 0); 0 for a constant."""
    x = np.asarray(x, dtype=np.float64)
    if x.shape[0] < 2:
        return np.zeros(x.shape[1:])
    return rmse(np.diff(x, axis=0) / dt, axis=0)


# the torque-rate RMS (all actuated joints, over the kept cycles) of the applied torque sampled three ways
SAMPLINGS = ("control_last", "control_mean", "physics")


def torque_rate_by_sampling(signals: Mapping[str, np.ndarray], T: int, a0: int, b1: int, dt: float,
                            control_last: float) -> dict[str, float | None]:
    """The torque-rate RMS (N*m/s, all joints: the RMS over joints of each joint's RMS) of the steps ``a0..b1``,
    three ways: ``control_last`` the evaluation's own (``torque_rate_rms.all``: the last physics step's torque of
    each control step, differenced at the control rate), ``control_mean`` the same of each control step's mean
    torque (signal ``torque_mean_nm``: the 100 Hz signal without the aliasing of what changes within a step), and
    ``physics`` at the physics rate (signal ``torque_rate_sq_physics``, each control step's mean squared rate over
    its physics steps: everything, a physics-rate oscillation included). None where the signal is absent. Where the
    torque oscillates faster than half the control rate, ``control_last`` aliases it and depends on where the samples
    fall (docs/evaluation.md, "Torque rate by sampling")."""
    out: dict[str, float | None] = {"control_last": control_last, "control_mean": None, "physics": None}
    if "torque_mean_nm" in signals:
        m = np.asarray(signals["torque_mean_nm"], dtype=np.float64).reshape(T, -1)[a0:b1]
        out["control_mean"] = float(np.sqrt(np.mean(derivative_rms(m, dt) ** 2)))
    if "torque_rate_sq_physics" in signals:  # the steps whose rates the control-rate differences of a0..b1 span
        sq = np.asarray(signals["torque_rate_sq_physics"], dtype=np.float64).reshape(T, -1)[a0 + 1:b1]
        out["physics"] = float(np.sqrt(np.mean(np.mean(sq, axis=0)))) if sq.size else None
    return out


def effort(torque: np.ndarray) -> float:
    """Mean over time of sum_i tau_i^2 (N^2 m^2): the quantity the method's Eq. 28 penalises."""
    t = np.asarray(torque, dtype=np.float64)
    return float(np.mean(np.sum(t.reshape(t.shape[0], -1) ** 2, axis=1)))


# --------------------------------------------------------------------------------------------------
# gait cycles


def _runs(c: np.ndarray) -> list[tuple[int, int, bool]]:
    """Runs of equal values in a 1-D bool array as (start, stop, value)."""
    if c.size == 0:
        return []
    cut = np.flatnonzero(c[1:] != c[:-1]) + 1
    starts = np.r_[0, cut]
    stops = np.r_[cut, c.size]
    return [(int(a), int(b), bool(c[a])) for a, b in zip(starts, stops)]


def debounce_contact(contact: np.ndarray, dt: float, cfg: CycleConfig = CycleConfig()) -> np.ndarray:
    """Clean a contact signal [T]: off-gaps shorter than ``min_off_s`` between contacts are filled
    (bounces within a stance), then contacts shorter than ``min_on_s`` are removed (brief touches)."""
    c = np.asarray(contact)
    if c.ndim != 1:
        raise MetricsError(f"contact signal must be 1-D [T], got shape {c.shape}")
    c = (c > 0.5) if c.dtype != bool else c.copy()
    n_off = max(1, int(round(cfg.min_off_s / dt)))
    n_on = max(1, int(round(cfg.min_on_s / dt)))
    for a, b, v in _runs(c):
        if not v and a > 0 and b < c.size and b - a < n_off:
            c[a:b] = True
    for a, b, v in _runs(c):
        if v and b - a < n_on:
            c[a:b] = False
    return c


def find_strikes(contact: np.ndarray, dt: float, cfg: CycleConfig = CycleConfig()) -> np.ndarray:
    """Indices of foot strikes: rising edges of the debounced contact signal [T] (bool, 0/1, or > 0.5).

    Debouncing (``debounce_contact``) fills off-gaps shorter than ``min_off_s`` and drops contacts shorter
    than ``min_on_s``; a strike is then the first sample of a contact, and a strike closer than
    ``min_interval_s`` to the previous one is ignored. Contact already on at ``t = 0`` is no strike.
    """
    c = debounce_contact(contact, dt, cfg)
    if c.size < 2:
        return np.zeros(0, dtype=np.int64)
    n_gap = int(round(cfg.min_interval_s / dt))
    out: list[int] = []
    for t in np.flatnonzero(~c[:-1] & c[1:]) + 1:
        if out and t - out[-1] < n_gap:
            continue
        out.append(int(t))
    return np.asarray(out, dtype=np.int64)


def segment_cycles(strikes: Sequence[int], end: int | None = None, cfg: CycleConfig = CycleConfig(),
                   stride_steps: float | None = None) -> dict[str, Any]:
    """Split a record at ``strikes`` into cycles [start, stop) and choose the stable ones.

    Cycles ending after ``end`` (the first fallen sample, or None) are not usable. Returns
    ``{"all": [(s, e), ...], "kept": [...], "transient": [...], "not_strides": [...], "enough": bool}`` where
    ``kept`` holds up to ``keep_cycles`` cycles after ``transient_cycles`` dropped ones; ``enough`` says
    whether all were found. With ``stride_steps`` (the subject's stride time in samples), a cycle whose
    length is off it by more than ``cfg.stride_tolerance_frac`` is no stride: it goes to ``not_strides``
    (those met before the last kept cycle, or all if fewer were kept) instead of ``kept``.
    """
    s = [int(x) for x in strikes]
    cycles = [(a, b) for a, b in zip(s[:-1], s[1:]) if end is None or b <= end]
    transient = cycles[: cfg.transient_cycles]
    rest = cycles[cfg.transient_cycles :]
    kept, not_strides = [], []
    for a, b in rest:
        if len(kept) == cfg.keep_cycles:
            break
        if stride_steps is not None and abs((b - a) - stride_steps) > cfg.stride_tolerance_frac * stride_steps:
            not_strides.append((a, b))
        else:
            kept.append((a, b))
    return {"all": cycles, "transient": transient, "kept": kept, "not_strides": not_strides,
            "enough": len(kept) == cfg.keep_cycles}


def per_cycle_rmse(err: np.ndarray, cycles: Sequence[tuple[int, int]]) -> np.ndarray:
    """RMSE of ``err`` [T, J] over each cycle [start, stop) -> [n_cycles, J]."""
    err = np.asarray(err, dtype=np.float64)
    if not cycles:
        return np.zeros((0,) + err.shape[1:])
    return np.stack([rmse(err[a:b], axis=0) for a, b in cycles])


# --------------------------------------------------------------------------------------------------
# one walker's record -> metrics dict


def _first_fall(done: np.ndarray | None, T: int) -> int | None:
    if done is None:
        return None
    d = np.flatnonzero(np.asarray(done).reshape(T) > 0.5)
    return int(d[0]) if d.size else None


def _ms(values: np.ndarray) -> list[float]:
    m, s = mean_sd(values)
    return [float(m), float(s)]


def torque_rate_all(m: Mapping[str, Any]) -> float | None:
    """The all-joint torque-rate RMS (N*m/s, the tables' sampling) of a ``walker_metrics`` dict, None without
    kept cycles (or in a metrics dict that has none)."""
    v = (m.get("torque_rate_rms") or {}).get("all")
    return None if v is None else float(v)


def mean_rmse(m: Mapping[str, Any] | None, joint: str) -> float | None:
    """The mean per-cycle RMSE (rad) of ``joint`` ("hip", "knee" or a TRACKED joint) of a ``walker_metrics`` dict (or
    a row that holds its ``rmse_rad``), None without kept cycles."""
    v = ((m or {}).get("rmse_rad") or {}).get(joint)
    return None if v is None else v[0]


def walker_metrics(
    signals: Mapping[str, np.ndarray],
    dt: float,
    cfg: CycleConfig = CycleConfig(),
    subject_speed_mps: float | None = None,
    subject_stride_s: float | None = None,
) -> dict[str, Any]:
    """All metrics of one walker's record.

    ``signals``: ``q``, ``q_ref`` [T, 7] (JOINTS order, rad); ``torque_nm`` [T, n_act] (ACTUATED order);
    ``foot_contact`` [T, 2] (right, left); optional ``forward_velocity_mps`` [T], ``done`` [T] (fall flag
    per step; samples from the first fall on are not used), ``dq``, ``dq_ref``.

    Tracking metrics are over the kept cycles (or, when fewer cycles than asked for exist, over the ones
    found after the transient; ``cycles.enough`` is then False). JSON-able output; joint keys are TRACKED
    plus ``hip``/``knee`` = mean of the two legs' per-cycle RMSE.
    """
    q = np.asarray(signals["q"], dtype=np.float64)
    q_ref = np.asarray(signals["q_ref"], dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != len(JOINTS) or q_ref.shape != q.shape:
        raise MetricsError(f"signals 'q' and 'q_ref' must be [T, {len(JOINTS)}] (joints {JOINTS}), got {q.shape} and {q_ref.shape}")
    T = q.shape[0]
    tau = np.asarray(signals["torque_nm"], dtype=np.float64).reshape(T, -1)
    contact = np.asarray(signals["foot_contact"]).reshape(T, -1)
    fall = _first_fall(signals.get("done"), T)
    usable = T if fall is None else fall
    # a non-finite state is a failure too
    bad = np.flatnonzero(~np.all(np.isfinite(q), axis=1))
    if bad.size and bad[0] < usable:
        usable = int(bad[0])
        fall = usable if fall is None else min(fall, usable)

    if subject_stride_s is not None:  # a strike sooner than half a stride after the last one is no new cycle
        cfg = dataclasses.replace(cfg, min_interval_s=max(cfg.min_interval_s, cfg.min_interval_stride_frac * float(subject_stride_s)))
    strikes = find_strikes(contact[:usable, 0], dt, cfg)
    seg = segment_cycles(strikes, end=usable, cfg=cfg,
                         stride_steps=None if subject_stride_s is None else float(subject_stride_s) / dt)
    kept = seg["kept"]
    cols = [JOINTS.index(j) for j in TRACKED]
    err = q[:, cols] - q_ref[:, cols]  # [T, 4]

    out: dict[str, Any] = {
        "fell": fall is not None,
        "fall_time_s": None if fall is None else float(fall * dt),
        "duration_s": float(T * dt),
        "cycles": {
            "found": len(seg["all"]),
            "transient": len(seg["transient"]),
            "kept": len(kept),
            "enough": bool(seg["enough"]),
            "kept_ranges_s": [[a * dt, b * dt] for a, b in kept],
            "not_strides": len(seg["not_strides"]),
            "not_stride_durations_s": [float((b - a) * dt) for a, b in seg["not_strides"]],
            "strike_times_s": [float(s * dt) for s in strikes],
        },
    }
    if kept:
        a0, b1 = kept[0][0], kept[-1][1]
        pc = per_cycle_rmse(err, kept)  # [n, 4]
        groups = {j: pc[:, i] for i, j in enumerate(TRACKED)}
        for g, legs in LEG_GROUPS.items():
            groups[g] = np.mean([groups[l] for l in legs], axis=0)
        out["rmse_rad"] = {k: _ms(v) for k, v in groups.items()}
        out["rmse_deg"] = {k: [math.degrees(x) for x in v] for k, v in out["rmse_rad"].items()}
        out["rmse_per_cycle_rad"] = {k: v.tolist() for k, v in groups.items()}
        win_err = np.abs(err[a0:b1])
        mx = {j: float(np.max(win_err[:, i])) for i, j in enumerate(TRACKED)}
        for g, legs in LEG_GROUPS.items():
            mx[g] = max(mx[l] for l in legs)
        out["max_error_rad"] = mx
        win_tau = tau[a0:b1]
        n_act = tau.shape[1]
        names = ACTUATED[:n_act]
        out["torque_range_nm"] = {n: [float(win_tau[:, i].min()), float(win_tau[:, i].max())] for i, n in enumerate(names)}
        for g, legs in LEG_GROUPS.items():
            idx = [names.index(l) for l in legs if l in names]
            if idx:
                out["torque_range_nm"][g] = [float(win_tau[:, idx].min()), float(win_tau[:, idx].max())]
        rate = derivative_rms(win_tau, dt)
        out["torque_rate_rms"] = {n: float(rate[i]) for i, n in enumerate(names)}
        for g, legs in LEG_GROUPS.items():
            idx = [names.index(l) for l in legs if l in names]
            if idx:
                out["torque_rate_rms"][g] = float(np.mean(rate[idx]))
        out["torque_rate_rms"]["all"] = float(np.sqrt(np.mean(rate**2)))
        out["torque_rate_by_sampling"] = torque_rate_by_sampling(signals, T, a0, b1, dt, out["torque_rate_rms"]["all"])
        out["effort_nm2"] = effort(win_tau)
        # share of samples inside the method's torque ranges
        within = {}
        for g, (lo, hi) in METHOD["torque_range_nm"].items():
            idx = [names.index(l) for l in LEG_GROUPS[g] if l in names]
            if idx:
                v = win_tau[:, idx]
                within[g] = float(np.mean((v >= lo) & (v <= hi)))
        out["torque_within_method_range"] = within
        if "forward_velocity_mps" in signals:
            v = np.asarray(signals["forward_velocity_mps"], dtype=np.float64).reshape(T)
            out["speed_mps"] = float(np.mean(v[a0:b1]))
        if "carriage_force_n" in signals:  # the treadmill's pelvis hold: ~0 when the walker walks by itself
            f = np.asarray(signals["carriage_force_n"], dtype=np.float64).reshape(T)
            out["carriage_force_n"] = _ms(f[a0:b1])
        out["stride_time_s"] = _ms(np.array([(b - a) * dt for a, b in kept]))
    else:  # no stable cycle: the same keys, without values (null in JSON)
        keys = tuple(LEG_GROUPS) + TRACKED
        names = ACTUATED[: tau.shape[1]]
        out["rmse_rad"] = {k: None for k in keys}
        out["rmse_deg"] = {k: None for k in keys}
        out["max_error_rad"] = {k: None for k in keys}
        out["torque_range_nm"] = {k: None for k in names + tuple(LEG_GROUPS)}
        out["torque_rate_rms"] = {k: None for k in names + tuple(LEG_GROUPS) + ("all",)}
        out["torque_rate_by_sampling"] = {k: None for k in SAMPLINGS}
        out["effort_nm2"] = None
        out["speed_mps"] = None
        out["stride_time_s"] = None
    # the whole usable record (transient included; up to a fall): comparable even without stable cycles
    rec: dict[str, Any] = {"duration_s": float(usable * dt)}
    if usable > 1:
        r_all = rmse(err[:usable], axis=0)
        rec["rmse_rad"] = {j: float(r_all[i]) for i, j in enumerate(TRACKED)}
        for g, legs in LEG_GROUPS.items():
            rec["rmse_rad"][g] = float(np.mean([rec["rmse_rad"][l] for l in legs]))
        names = ACTUATED[: tau.shape[1]]
        rec["torque_range_nm"] = {n: [float(tau[:usable, i].min()), float(tau[:usable, i].max())] for i, n in enumerate(names)}
        rec["torque_rate_rms"] = float(np.sqrt(np.mean(derivative_rms(tau[:usable], dt) ** 2)))
    out["record"] = rec
    # settling: over the whole usable record (the transient included)
    ts = time_below(err[:usable], dt, cfg.error_threshold_rad) if usable > 0 else np.full(len(TRACKED), math.inf)
    settle = {j: _finite_or_none(ts[i]) for i, j in enumerate(TRACKED)}
    for g, legs in LEG_GROUPS.items():
        vals = [ts[TRACKED.index(l)] for l in legs]
        settle[g] = _finite_or_none(max(vals))
    out["time_to_below_threshold_s"] = settle
    out["error_threshold_rad"] = cfg.error_threshold_rad
    out["min_strike_interval_s"] = cfg.min_interval_s
    if subject_stride_s is not None:
        out["subject_stride_time_s"] = float(subject_stride_s)
    if subject_speed_mps is not None:
        out["subject_speed_mps"] = float(subject_speed_mps)
        if out.get("speed_mps") is not None:
            out["speed_ratio"] = out["speed_mps"] / float(subject_speed_mps)
    return out


def _finite_or_none(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


# --------------------------------------------------------------------------------------------------
# comparisons


def reduction_pct(policy: float, baseline: float) -> float | None:
    """100 * (1 - policy / baseline): how much lower the policy's value is than the baseline's (%)."""
    if policy is None or baseline is None or not np.isfinite(baseline) or baseline == 0:
        return None
    return float(100.0 * (1.0 - policy / baseline))


# the method's robustness claim: link masses within +-5 % of the nominal ones (METHOD["mass_scales"])
MASS_CLAIM_HALF_RANGE = max(abs(k - 1.0) for k in METHOD["mass_scales"])


def in_mass_claim(scale: float) -> bool:
    """Whether link-mass scale ``scale`` is one the method's +-5 % robustness claim covers (the nominal 1.0 excluded)."""
    return abs(float(scale) - 1.0) <= MASS_CLAIM_HALF_RANGE + 1e-9 and float(scale) != 1.0


def track_worst_mass_change(worst: dict[str, float | None], scale: float, change: dict[str, float | None]) -> None:
    """Raise ``worst[joint]`` to ``change[joint]`` where link-mass scale ``scale`` is one the method's +-5 % claim
    covers (``in_mass_claim``) and the change is known (None: unknown, left out)."""
    if not in_mass_claim(scale):
        return
    for j, c in change.items():
        if c is not None:
            worst[j] = c if worst.get(j) is None else max(worst[j], c)


def change_pct(value: float, nominal: float) -> float | None:
    """100 * (value / nominal - 1): change against the nominal value (%)."""
    if value is None or nominal is None or not np.isfinite(nominal) or nominal == 0:
        return None
    return float(100.0 * (value / nominal - 1.0))


def pooled_mean_sd(per_subject: Sequence[Sequence[float] | None]) -> list[float] | None:
    """Mean and sd over subjects of per-subject means (each [mean, sd]); None entries are skipped."""
    vals = [v[0] for v in per_subject if v is not None]
    if not vals:
        return None
    return _ms(np.asarray(vals))
