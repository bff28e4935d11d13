"""The walking-characteristics table (the article's Table 1) of a set of SubjectReference."""

from __future__ import annotations

from typing import Sequence

import numpy as np

from gait_mjx.data.reference import HEIGHTS, JOINTS, SubjectReference

ROWS = (
    # label, getter, format
    ("height [m]", lambda r: r.height_m, "{:.2f}"),
    ("mass [kg]", lambda r: r.mass_kg, "{:.1f}"),
    ("speed [m/s]", lambda r: r.speed_mps, "{:.2f}"),
    ("stride length [m]", lambda r: r.characteristics.get("stride_length_m"), "{:.2f}"),
    ("stride time [s]", lambda r: r.stride_time_s, "{:.2f}"),
    ("cadence [steps/min]", lambda r: r.characteristics.get("cadence_steps_per_min"), "{:.1f}"),
    ("stance [%]", lambda r: r.characteristics.get("stance_pct"), "{:.1f}"),
    ("swing [%]", lambda r: r.characteristics.get("swing_pct"), "{:.1f}"),
    ("double support [%]", lambda r: r.characteristics.get("double_support_pct"), "{:.1f}"),
    *[(f"ROM {j} [deg]", (lambda j: lambda r: r.characteristics["rom_deg"][j]["range_deg"])(j), "{:.1f}") for j in JOINTS],
    ("peak knee flex. swing [deg]", lambda r: r.characteristics.get("peak_knee_flexion_swing_deg"), "{:.1f}"),
    ("hip flexion max [deg]", lambda r: r.characteristics["rom_deg"]["hip_r"]["max_deg"], "{:.1f}"),
    ("hip extension max [deg]", lambda r: -r.characteristics["rom_deg"]["hip_r"]["min_deg"], "{:.1f}"),
    ("ankle dorsiflex. max [deg]", lambda r: r.characteristics["rom_deg"]["ankle_r"]["max_deg"], "{:.1f}"),
    ("ankle plantarfl. max [deg]", lambda r: -r.characteristics["rom_deg"]["ankle_r"]["min_deg"], "{:.1f}"),
    ("trunk lean mean [deg]", lambda r: float(np.degrees(np.mean(r.mean_cycles["trunk"]["mean"]))), "{:.1f}"),
    ("hip height min [m]", lambda r: r.characteristics.get("hip_z_min_m"), "{:.3f}"),
    ("hip height max [m]", lambda r: r.characteristics.get("hip_z_max_m"), "{:.3f}"),
    ("ankle height min [m]", lambda r: r.characteristics.get("ankle_r_z_min_m"), "{:.3f}"),
    ("ankle height max [m]", lambda r: r.characteristics.get("ankle_r_z_max_m"), "{:.3f}"),
    ("fast: speed [m/s]", lambda r: r.characteristics.get("fast", {}).get("speed_mps"), "{:.2f}"),
    ("fast: cadence [steps/min]", lambda r: r.characteristics.get("fast", {}).get("cadence_steps_per_min"), "{:.1f}"),
    ("cycles used (R+L)", lambda r: sum(r.characteristics.get("n_cycles", {}).values()) or None, "{:.0f}"),
    ("harmonics", lambda r: r.harmonics, "{:.0f}"),
    ("fit RMS worst joint [deg]", lambda r: max(r.fit_rms_deg.get(j, np.nan) for j in JOINTS), "{:.2f}"),
    ("fit RMS worst height [mm]", lambda r: max(r.fit_rms_deg.get(f"{h}_mm", np.nan) for h in HEIGHTS), "{:.2f}"),
)


def table_rows(refs: Sequence[SubjectReference]) -> list[tuple[str, list[float | None]]]:
    out = []
    for label, get, _ in ROWS:
        vals = []
        for r in refs:
            try:
                v = get(r)
            except (KeyError, TypeError):
                v = None
            vals.append(None if v is None or not np.isfinite(v) else float(v))
        out.append((label, vals))
    return out


def table(refs: Sequence[SubjectReference]) -> str:
    """Plain-text table: one row per characteristic, one column per subject, then mean +- sd."""
    ids = [r.subject_id for r in refs]
    lw = max(len(l) for l, *_ in ROWS)
    cw = max(9, *(len(i) for i in ids))
    lines = [f"{'subject':<{lw}} " + " ".join(f"{i:>{cw}}" for i in ids) + f" {'mean +- sd':>16}"]
    lines.append("-" * len(lines[0]))
    for (label, vals), (_, _, fmt) in zip(table_rows(refs), ROWS):
        cells = [f"{fmt.format(v):>{cw}}" if v is not None else f"{'-':>{cw}}" for v in vals]
        ok = [v for v in vals if v is not None]
        if len(ok) > 1:
            summ = f"{fmt.format(np.mean(ok))} +- {fmt.format(np.std(ok, ddof=1))}"
        elif ok:
            summ = fmt.format(ok[0])
        else:
            summ = "-"
        lines.append(f"{label:<{lw}} " + " ".join(cells) + f" {summ:>16}")
    return "\n".join(lines)
