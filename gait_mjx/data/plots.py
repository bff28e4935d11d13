"""Figures of reference files (matplotlib, Agg backend): angle curves with +-1 sd bands, heights, Eq. 1-3."""

from __future__ import annotations

import pathlib
from typing import Sequence

import numpy as np

from gait_mjx.data.fourier import design_matrix
from gait_mjx.data.reference import HEIGHTS, JOINTS, SubjectReference
from gait_mjx.io_atomic import atomic_path


def _save(fig, path: pathlib.Path, dpi: int) -> None:
    """savefig through a temporary file in the same folder (atomic: never half a PNG)."""
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=dpi)

PANELS = (("hip_r", "hip flexion"), ("knee_r", "knee flexion"), ("ankle_r", "ankle dorsiflexion"), ("trunk", "trunk lean"),
          ("hip_l", "left hip flexion"), ("knee_l", "left knee flexion"), ("ankle_l", "left ankle dorsiflexion"))


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _band(ax, x, mc, scale, color, label=None):
    m = np.asarray(mc["mean"]) * scale
    s = np.asarray(mc["sd"]) * scale
    ax.fill_between(x, m - s, m + s, color=color, alpha=0.2, lw=0)
    ax.plot(x, m, color=color, lw=1.2, label=label)


def write_figures(refs: Sequence[SubjectReference], out_dir: str | pathlib.Path, dpi: int = 110) -> list[pathlib.Path]:
    plt = _plt()
    out = pathlib.Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    x = np.linspace(0, 100, 101)
    colors = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    files = []

    fig, axes = plt.subplots(2, 4, figsize=(16, 7), sharex=True)
    for ax, (name, title) in zip(axes.ravel(), PANELS):
        for i, r in enumerate(refs):
            if name in r.mean_cycles:
                _band(ax, x, r.mean_cycles[name], 180 / np.pi, colors[i % len(colors)], r.subject_id)
        ax.set_title(f"{title} ({name}) [deg]")
        ax.grid(alpha=0.3)
    ax = axes.ravel()[-1]
    for i, r in enumerate(refs):  # Fourier fit against the mean cycle (right knee)
        a = design_matrix(x / 100, r.harmonics)
        ax.plot(x, np.degrees(a @ r.joint_coeffs[JOINTS.index("knee_r")]), color=colors[i % len(colors)], lw=1)
        ax.plot(x[::5], np.degrees(np.asarray(r.mean_cycles["knee_r"]["mean"]))[::5], ".", color=colors[i % len(colors)], ms=3)
    ax.set_title("knee_r: Fourier fit (line) vs mean (dots)")
    ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7)
    for ax in axes[1]:
        ax.set_xlabel("gait cycle [%] (0 = right foot strike)")
    fig.suptitle("Reference joint angles, mean +- 1 sd over the cycles used")
    fig.tight_layout()
    files.append(out / "angles.png")
    _save(fig, files[-1], dpi)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4), sharex=True)
    for ax, h in zip(axes, HEIGHTS):
        for i, r in enumerate(refs):
            if h in r.mean_cycles:
                _band(ax, x, r.mean_cycles[h], 1.0, colors[i % len(colors)], r.subject_id)
        ax.set_title(f"{h} [m]")
        ax.set_xlabel("gait cycle [%]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.suptitle("Hip and ankle heights over the gait cycle (cf. the article's Fig. 2)")
    fig.tight_layout()
    files.append(out / "heights.png")
    _save(fig, files[-1], dpi)
    plt.close(fig)

    fig, axes = plt.subplots(1, 3, figsize=(15, 4), sharex=True)
    for ax, e in zip(axes, ("eq1_q1", "eq2_q2", "eq3_q3")):
        for i, r in enumerate(refs):
            if e in r.mean_cycles:
                _band(ax, x, r.mean_cycles[e], 1.0, colors[i % len(colors)], r.subject_id)
        ax.set_title(f"{e} [rad] (article's Eq. {e[2]})")
        ax.set_xlabel("gait cycle [%]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    files.append(out / "eq_angles.png")
    _save(fig, files[-1], dpi)
    plt.close(fig)
    return files
