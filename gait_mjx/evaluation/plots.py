"""Figures of an evaluation (PNG, matplotlib's Agg backend; no display needed).

Every function takes plain NumPy records - a dict of per-step arrays of one walker, as
``rollouts.Rollout.walker(i)`` returns them (``q``, ``dq``, ``q_ref``, ``dq_ref`` [T, 7], ``torque_nm``
[T, n_act], ``foot_contact`` [T, 2], ``hip_height_m`` [T], ``ankle_heights_m`` [T, 2], ``phase`` [T],
``done`` [T]) - and writes one PNG, returning its path.
"""

from __future__ import annotations

import json
import math
import pathlib
from typing import Any, Mapping, Sequence

import numpy as np

from gait_mjx.evaluation.metrics import JOINTS, METHOD, TRACKED

COLORS = {"reference": "0.15", "policy": "tab:blue", "pd": "tab:orange"}
LABELS = {"reference": "reference", "policy": "PD + DDPG residual", "pd": "PD only"}


def _plt():
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def _save(fig, path: pathlib.Path) -> pathlib.Path:
    path = pathlib.Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    _plt().close(fig)
    return path


def _time(rec: Mapping[str, np.ndarray], dt: float) -> np.ndarray:
    return (np.arange(len(rec["q"])) + 1) * dt


def _valid(rec: Mapping[str, np.ndarray]) -> int:
    """Number of samples before the first fall (all when no fall)."""
    d = np.flatnonzero(np.asarray(rec.get("done", np.zeros(len(rec["q"])))) > 0.5)
    return int(d[0]) if d.size else len(rec["q"])


def _ref_len(records: Mapping[str, Mapping[str, np.ndarray]]) -> int:
    """Samples of the reference worth drawing: up to the last fall (a fallen walker is frozen)."""
    return max(_valid(r) for r in records.values())


def _mark_falls(ax, records: Mapping[str, Mapping[str, np.ndarray]], dt: float) -> None:
    for ctrl, rec in records.items():
        n = _valid(rec)
        if n < len(rec["q"]):
            ax.axvline((n + 1) * dt, color=COLORS.get(ctrl), ls=":", lw=1.2)
            ax.annotate("fall", xy=((n + 1) * dt, 1.0), xycoords=("data", "axes fraction"), color=COLORS.get(ctrl),
                        fontsize=7, ha="right", va="top", rotation=90)


def _shade_kept(ax, kept_ranges_s: Sequence[Sequence[float]] | None):
    if kept_ranges_s:
        ax.axvspan(kept_ranges_s[0][0], kept_ranges_s[-1][1], color="tab:green", alpha=0.06, lw=0)


def joint_tracking(
    records: Mapping[str, Mapping[str, np.ndarray]],
    dt: float,
    path: pathlib.Path,
    title: str = "",
    kept_ranges_s: Sequence[Sequence[float]] | None = None,
) -> pathlib.Path:
    """Angles (top row) and angular velocities (bottom row) of hip/knee of both legs against the reference.

    ``records``: {controller: record}; the reference is taken from the first record.
    """
    plt = _plt()
    fig, axes = plt.subplots(2, 4, figsize=(16, 6.5), sharex=True)
    first = next(iter(records.values()))
    t = _time(first, dt)
    for col, name in enumerate(TRACKED):
        j = JOINTS.index(name)
        for row, (key, ref_key, unit) in enumerate((("q", "q_ref", "deg"), ("dq", "dq_ref", "deg/s"))):
            ax = axes[row, col]
            nr = _ref_len(records)
            ax.plot(t[:nr], np.degrees(first[ref_key][:nr, j]), color=COLORS["reference"], lw=1.6, ls="--", label=LABELS["reference"])
            for ctrl, rec in records.items():
                n = _valid(rec)
                ax.plot(t[:n], np.degrees(rec[key][:n, j]), color=COLORS.get(ctrl), lw=1.0, label=LABELS.get(ctrl, ctrl))
            _shade_kept(ax, kept_ranges_s)
            _mark_falls(ax, records, dt)
            ax.set_ylabel(f"{name} {'angle' if row == 0 else 'velocity'} ({unit})")
            ax.grid(alpha=0.3)
            if row == 1:
                ax.set_xlabel("time (s)")
    axes[0, 0].legend(loc="upper right", fontsize=8)
    fig.suptitle(f"{title} joint tracking (shaded: the kept stable cycles)".strip())
    fig.tight_layout()
    return _save(fig, path)


def tracking_error(
    records: Mapping[str, Mapping[str, np.ndarray]],
    dt: float,
    path: pathlib.Path,
    title: str = "",
    threshold_rad: float = METHOD["error_threshold_rad"],
) -> pathlib.Path:
    """|q - q_ref| of each tracked joint over time, with the method's 0.1 rad threshold."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.4), sharey=True)
    for col, name in enumerate(TRACKED):
        j = JOINTS.index(name)
        ax = axes[col]
        for ctrl, rec in records.items():
            n = _valid(rec)
            t = _time(rec, dt)[:n]
            ax.plot(t, np.abs(rec["q"][:n, j] - rec["q_ref"][:n, j]), color=COLORS.get(ctrl), lw=0.9, label=LABELS.get(ctrl, ctrl))
        ax.axhline(threshold_rad, color="tab:red", ls=":", lw=1.2, label=f"{threshold_rad} rad")
        _mark_falls(ax, records, dt)
        ax.set_title(name)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("|tracking error| (rad)")
    axes[0].legend(fontsize=8)
    fig.suptitle(f"{title} absolute tracking error".strip())
    fig.tight_layout()
    return _save(fig, path)


def torques(
    records: Mapping[str, Mapping[str, np.ndarray]],
    dt: float,
    path: pathlib.Path,
    title: str = "",
    kept_ranges_s: Sequence[Sequence[float]] | None = None,
) -> pathlib.Path:
    """Joint torques of each controller; the method's reported ranges (hip 0..50, knee -10..60 N*m) shaded."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.6), sharex=True)
    for col, name in enumerate(TRACKED):
        ax = axes[col]
        lo, hi = METHOD["torque_range_nm"][name.split("_")[0]]
        ax.axhspan(lo, hi, color="0.5", alpha=0.15, lw=0, label=f"method's range {lo:g}..{hi:g} N·m")
        for ctrl, rec in records.items():
            n = _valid(rec)
            t = _time(rec, dt)[:n]
            ax.plot(t, rec["torque_nm"][:n, col], color=COLORS.get(ctrl), lw=0.9, label=LABELS.get(ctrl, ctrl))
        _shade_kept(ax, kept_ranges_s)
        _mark_falls(ax, records, dt)
        ax.set_title(name)
        ax.set_xlabel("time (s)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("torque (N·m)")
    axes[0].legend(fontsize=7, loc="lower left")
    fig.suptitle(f"{title} joint torques".strip())
    fig.tight_layout()
    return _save(fig, path)


def limit_cycles(
    records: Mapping[str, Mapping[str, np.ndarray]],
    dt: float,
    path: pathlib.Path,
    kept_ranges_s: Sequence[Sequence[float]] | None,
    title: str = "",
    joints: Sequence[str] = ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l", "trunk"),
) -> pathlib.Path:
    """Phase portraits q against dq over the kept cycles: a closed loop means a periodic gait."""
    plt = _plt()
    ncol = 3
    nrow = math.ceil(len(joints) / ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(4.6 * ncol, 4.0 * nrow), squeeze=False)
    first = next(iter(records.values()))
    if kept_ranges_s:
        a = int(round(kept_ranges_s[0][0] / dt))
        b = int(round(kept_ranges_s[-1][1] / dt))
        window = "over the kept stable cycles"
    else:  # no stable cycles: everything before the falls
        a, b = 0, _ref_len(records)
        window = "over the whole record before the fall (no stable cycles)"
    for k, name in enumerate(joints):
        ax = axes[k // ncol, k % ncol]
        j = JOINTS.index(name)
        ax.plot(np.degrees(first["q_ref"][a:b, j]), np.degrees(first["dq_ref"][a:b, j]), color=COLORS["reference"], ls="--", lw=1.6, label="reference")
        for ctrl, rec in records.items():
            n = min(b, _valid(rec))
            if n > a:
                ax.plot(np.degrees(rec["q"][a:n, j]), np.degrees(rec["dq"][a:n, j]), color=COLORS.get(ctrl), lw=0.8, alpha=0.8, label=LABELS.get(ctrl, ctrl))
        ax.set_xlabel(f"{name} angle (deg)")
        ax.set_ylabel(f"{name} velocity (deg/s)")
        ax.grid(alpha=0.3)
    for k in range(len(joints), nrow * ncol):
        axes[k // ncol, k % ncol].axis("off")
    axes[0, 0].legend(fontsize=8)
    fig.suptitle(f"{title} limit cycles {window}".strip())
    fig.tight_layout()
    return _save(fig, path)


def _normalise_cycles(x: np.ndarray, ranges_s, dt: float, n: int = 101) -> np.ndarray:
    """Each cycle [a, b) of ``x`` [T] resampled to ``n`` points over 0..100 % -> [n_cycles, n]."""
    out = []
    for a_s, b_s in ranges_s:
        a, b = int(round(a_s / dt)), int(round(b_s / dt))
        if b - a < 3:
            continue
        seg = x[a : b + 1] if b < len(x) else x[a:b]
        u = np.linspace(0.0, 1.0, len(seg))
        out.append(np.interp(np.linspace(0.0, 1.0, n), u, seg))
    return np.asarray(out)


def _reference_cycle(rec: Mapping[str, np.ndarray], j: int, n: int = 101) -> np.ndarray:
    """The reference angle of joint ``j`` (deg) over its own gait cycle (phase 0..1 = 0..100 %), read off
    the recorded (q_ref, phase) pairs: q_ref is a function of the phase alone."""
    n_ok = _valid(rec)
    ph = np.asarray(rec["phase"][:n_ok], np.float64)
    y = np.degrees(np.asarray(rec["q_ref"][:n_ok, j], np.float64))
    order = np.argsort(ph)
    ph, y = ph[order], y[order]
    return np.interp(np.linspace(0.0, 1.0, n), np.r_[ph[-1] - 1.0, ph, ph[0] + 1.0], np.r_[y[-1], y, y[0]])


def cycle_overlay(
    records: Mapping[str, Mapping[str, np.ndarray]],
    dt: float,
    path: pathlib.Path,
    kept_ranges_s: Mapping[str, Sequence[Sequence[float]]],
    title: str = "",
) -> pathlib.Path:
    """Angles over the gait cycle (0..100 % from right foot strike): mean +- sd of each controller's kept
    cycles (between its own simulated strikes), the reference over the same time windows (what the RMSE
    compares) and the reference over its own phase 0..1 (the gap between the two reference curves is the
    offset of the simulated foot strike from the reference's)."""
    plt = _plt()
    fig, axes = plt.subplots(1, 4, figsize=(16, 3.6))
    pct = np.linspace(0, 100, 101)
    for col, name in enumerate(TRACKED):
        j = JOINTS.index(name)
        ax = axes[col]
        drew_ref = False
        for ctrl, rec in records.items():
            rng = kept_ranges_s.get(ctrl) or []
            cyc = _normalise_cycles(np.degrees(rec["q"][:, j]), rng, dt)
            if cyc.size == 0:
                continue
            if not drew_ref:
                ref = _normalise_cycles(np.degrees(rec["q_ref"][:, j]), rng, dt)
                ax.plot(pct, ref.mean(0), color=COLORS["reference"], ls="--", lw=1.6, label="reference, same cycles (what RMSE compares)")
                ax.plot(pct, _reference_cycle(rec, j), color="0.55", ls=":", lw=1.4, label="reference over its own phase")
                drew_ref = True
            m, sd = cyc.mean(0), cyc.std(0)
            ax.plot(pct, m, color=COLORS.get(ctrl), lw=1.2, label=f"{LABELS.get(ctrl, ctrl)} ({len(cyc)} cycles)")
            ax.fill_between(pct, m - sd, m + sd, color=COLORS.get(ctrl), alpha=0.2, lw=0)
        ax.set_title(name)
        ax.set_xlabel("gait cycle (%, from right foot strike)")
        ax.grid(alpha=0.3)
        ax.set_xlim(0, 100)
        if not drew_ref:
            ax.text(0.5, 0.5, "no stable cycles", transform=ax.transAxes, ha="center", va="center", color="0.4")
            ax.set_yticks([])
    axes[0].set_ylabel("angle (deg)")
    if axes[0].get_legend_handles_labels()[1]:
        axes[0].legend(fontsize=7)
    fig.suptitle(f"{title} joint angles over the kept gait cycles (mean ± sd)".strip())
    fig.tight_layout()
    return _save(fig, path)


def heights(
    records: Mapping[str, Mapping[str, np.ndarray]],
    dt: float,
    path: pathlib.Path,
    ref_heights: np.ndarray | None = None,
    title: str = "",
    measured_heights: np.ndarray | None = None,
) -> pathlib.Path:
    """Hip height and both ankle heights over time; ``ref_heights`` [T, 3] (hip_z, ankle_r_z, ankle_l_z) dashed:
    the heights the reward compares with; ``measured_heights`` (the reference file's, from markers) dotted
    when they are not the same."""
    plt = _plt()
    fig, axes = plt.subplots(1, 3, figsize=(16, 3.6), sharex=True)
    names = ("hip", "right ankle", "left ankle")
    for col in range(3):
        ax = axes[col]
        first = next(iter(records.values()))
        t = _time(first, dt)
        if ref_heights is not None:
            nr = _ref_len(records)
            ax.plot(t[:nr], ref_heights[:nr, col], color=COLORS["reference"], ls="--", lw=1.4,
                    label="reference" if measured_heights is None else "reference (the reward's)")
        if measured_heights is not None:
            nr = _ref_len(records)
            ax.plot(t[:nr], measured_heights[:nr, col], color="0.55", ls=":", lw=1.3, label="measured (reference file)")
        for ctrl, rec in records.items():
            n = _valid(rec)
            y = rec["hip_height_m"] if col == 0 else rec["ankle_heights_m"][:, col - 1]
            ax.plot(t[:n], y[:n], color=COLORS.get(ctrl), lw=0.9, label=LABELS.get(ctrl, ctrl))
        _mark_falls(ax, records, dt)
        ax.set_title(f"{names[col]} height")
        ax.set_xlabel("time (s)")
        ax.set_ylabel("height above floor (m)")
        ax.grid(alpha=0.3)
    h, l = axes[0].get_legend_handles_labels()
    fig.legend(h, l, loc="lower center", ncol=len(l), fontsize=8, bbox_to_anchor=(0.5, -0.03))
    fig.suptitle(f"{title} hip and foot (ankle) heights".strip())
    fig.tight_layout(rect=(0, 0.06, 1, 1))
    return _save(fig, path)


def rmse_comparison(summary: Mapping[str, Any], path: pathlib.Path) -> pathlib.Path:
    """Bar chart: per-subject hip and knee RMSE (mean +- sd over cycles), policy vs PD, method's value as a line.

    ``summary``: {subject_id: {controller: metrics}} with ``rmse_rad`` {"hip": [m, s], ...} over the kept
    cycles; a walker without stable cycles gets its whole-record RMSE (``record.rmse_rad``), hatched.
    """
    plt = _plt()
    sids = list(summary)
    fig, axes = plt.subplots(1, 2, figsize=(max(8, 1.6 * len(sids) + 4), 4.0), sharey=True)
    x = np.arange(len(sids))
    w = 0.38
    any_record = False
    top = 0.0
    for ax, joint in zip(axes, ("hip", "knee")):
        for k, ctrl in enumerate(("policy", "pd")):
            for i, sid in enumerate(sids):
                m = summary[sid].get(ctrl) or {}
                v = (m.get("rmse_rad") or {}).get(joint)
                hatch = None
                if v is None:
                    rv = ((m.get("record") or {}).get("rmse_rad") or {}).get(joint)
                    if rv is None:
                        continue
                    v, hatch = [rv, 0.0], "//"
                    any_record = True
                top = max(top, v[0] + v[1])
                ax.bar(x[i] + (k - 0.5) * w, v[0], w, yerr=v[1] if v[1] else None, capsize=3, color=COLORS[ctrl],
                       alpha=0.45 if hatch else 1.0, hatch=hatch, edgecolor="0.2" if hatch else None,
                       label=LABELS[ctrl] if i == 0 else None)
                if m.get("fell"):
                    ax.annotate("fell", (x[i] + (k - 0.5) * w, v[0]), ha="center", va="bottom", fontsize=7, color="tab:red")
        mm, ms = METHOD["rmse_rad"][joint]
        ax.axhspan(mm - ms, mm + ms, color="tab:red", alpha=0.15, lw=0)
        ax.axhline(mm, color="tab:red", lw=1.2, label=f"method {mm}±{ms} rad")
        ax.set_xticks(x, sids, rotation=30, ha="right")
        ax.set_xlim(-0.7, len(sids) - 0.3)
        ax.set_title(f"{joint} RMSE (legs averaged)")
        ax.grid(axis="y", alpha=0.3)
    top = max(top, max(m + s_ for m, s_ in METHOD["rmse_rad"].values()))
    axes[0].set_ylim(0, 1.12 * top)
    axes[0].set_ylabel("RMSE over the stable cycles (rad)")
    from matplotlib.lines import Line2D
    from matplotlib.patches import Patch

    proxies = [Patch(color=COLORS["policy"], label=LABELS["policy"]), Patch(color=COLORS["pd"], label=LABELS["pd"]),
               Line2D([], [], color="tab:red", lw=1.2, label="method (article): mean, band ± sd")]
    fig.legend(handles=proxies, loc="lower center", ncol=3, fontsize=8, bbox_to_anchor=(0.5, -0.02))
    fig.tight_layout(rect=(0, 0.08, 1, 1))
    if any_record:
        fig.text(0.5, -0.06, "hatched: no stable cycles (a fall) - RMSE over the whole record before the fall", ha="center", fontsize=8)
    return _save(fig, path)


def robustness(rob: Mapping[str, Any], path: pathlib.Path) -> pathlib.Path:
    """RMSE change (%) against the nominal mass for each mass scale; the method's +8 % / +10 % bounds.
    One colour per subject; solid = policy, dotted = PD.

    ``rob``: {subject_id: {controller: {str(scale): {"change_pct": {"hip": x, "knee": y}, "fell": bool}}}}.
    """
    plt = _plt()
    fig, axes = plt.subplots(1, 2, figsize=(11, 3.8), sharey=True)
    cmap = plt.get_cmap("tab10")
    for ax, joint in zip(axes, ("hip", "knee")):
        for n_s, (sid, by_ctrl) in enumerate(rob.items()):
            for ctrl, by_scale in by_ctrl.items():
                sc = sorted(by_scale, key=float)
                y = [(by_scale[s].get("change_pct") or {}).get(joint) for s in sc]
                y = [np.nan if v is None else v for v in y]
                ax.plot([float(s) for s in sc], y, marker="o" if ctrl == "policy" else "s", ms=3, lw=1.2 if ctrl == "policy" else 1.0,
                        color=cmap(n_s % 10), alpha=0.85, ls="-" if ctrl == "policy" else ":", label=f"{sid} {ctrl}")
                fell = [float(s) for s in sc if by_scale[s].get("fell")]
                if fell:
                    ax.plot(fell, [0] * len(fell), "x", color="tab:red", ms=8, label="fell (no RMSE change)")
        lim = METHOD["mass_robustness_max_increase_pct"][joint]
        ax.axhline(lim, color="tab:red", lw=1.2, ls="--", label="method's bound at ±5 % mass")
        ax.annotate(f"method: < +{lim:g} %", xy=(0.01, lim), xycoords=("axes fraction", "data"), va="bottom", fontsize=8, color="tab:red")
        ax.axvspan(0.95, 1.05, color="0.5", alpha=0.1, lw=0)
        ax.set_title(f"{joint} RMSE change vs link-mass scale")
        ax.set_xlabel("link-mass scale")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("RMSE change against scale 1.0 (%)")
    h, l = axes[0].get_legend_handles_labels()
    seen = {}
    for hh, ll in zip(h, l):
        seen.setdefault(ll, hh)
    if len(seen) <= 16:
        fig.legend(list(seen.values()), list(seen), loc="center left", bbox_to_anchor=(1.0, 0.5), fontsize=7)
    fig.tight_layout()
    return _save(fig, path)


def read_metrics_jsonl(path: pathlib.Path) -> list[dict[str, Any]]:
    """Rows of a metrics.jsonl (one JSON object per line; bad lines are skipped)."""
    rows = []
    for line in pathlib.Path(path).read_text().splitlines():
        line = line.strip()
        if not line:
            continue
        try:
            d = json.loads(line)
        except json.JSONDecodeError:
            continue
        if isinstance(d, dict):
            rows.append(d)
    return rows


_STEP_KEYS = ("env_steps", "total_env_steps", "step", "steps", "episode", "episodes", "epoch", "iteration")


def _pick(row: Mapping[str, Any], keys: Sequence[str]):
    for k in keys:
        if k in row and isinstance(row[k], (int, float)):
            return k
    return None


def training_curve(metrics_jsonl: pathlib.Path, path: pathlib.Path) -> pathlib.Path | None:
    """Training return against training progress, from the run's metrics.jsonl; None when nothing to plot.

    Every numeric key whose name contains ``return`` (e.g. ``train/episode_return``, ``eval/episode_return``)
    gets a line; the x axis is the first of env_steps/step/episode/epoch found in the rows.
    """
    p = pathlib.Path(metrics_jsonl)
    if not p.is_file():
        return None
    rows = read_metrics_jsonl(p)
    if not rows:
        return None
    series: dict[str, tuple[list[float], list[float]]] = {}
    for i, r in enumerate(rows):
        xk = _pick(r, _STEP_KEYS)
        x = float(r[xk]) if xk else float(i)
        for k, v in _flatten(r).items():
            if "return" in k.lower() and isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v):
                series.setdefault(k, ([], []))
                series[k][0].append(x)
                series[k][1].append(float(v))
    if not series:
        return None
    xlabel = next((k for k in _STEP_KEYS if any(k in r for r in rows)), "row")
    plt = _plt()
    fig, ax = plt.subplots(figsize=(8, 4))
    for k, (xs, ys) in sorted(series.items()):
        ax.plot(xs, ys, lw=1.2, marker="." if len(xs) < 50 else None, label=k)
    ax.set_xlabel(xlabel)
    ax.set_ylabel("episode return")
    ax.set_title("training return")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    return _save(fig, path)


def _flatten(d: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    out = {}
    for k, v in d.items():
        key = f"{prefix}{k}"
        if isinstance(v, Mapping):
            out.update(_flatten(v, key + "/"))
        else:
            out[key] = v
    return out
