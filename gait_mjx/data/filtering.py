"""Gap filling and zero-lag Butterworth low-pass of marker trajectories (SciPy).

* ``fill_gaps``: runs of missing samples (NaN; readers turn all-zero samples into NaN) of at most
  ``max_gap_frames`` are filled by a cubic spline through the valid samples (a gap touching the start
  or end of the trial by the nearest valid sample); a longer gap raises ``GapError`` naming the file,
  the marker and the frames (1-based, as capture software shows them).
* ``lowpass``: ``scipy.signal.butter(order, cutoff)`` run forward and backward (``filtfilt``), so no
  phase lag; the effective order is twice ``order``. Default 4th order at 6 Hz.
"""

from __future__ import annotations

import dataclasses
from typing import Sequence

import numpy as np
from scipy.interpolate import CubicSpline
from scipy.signal import butter, filtfilt

from gait_mjx.config import Range, check_numbers
from gait_mjx.data.markers import DataError, GapError, MarkerSet


@dataclasses.dataclass(frozen=True)
class FilterConfig:
    cutoff_hz: float = 6.0
    order: int = 4
    max_gap_frames: int = 10

    RANGES = {"cutoff_hz": Range(0.0, lo_open=True), "order": Range(1.0, 20.0), "max_gap_frames": Range(0.0)}

    def validate(self, where: str = "filter", label=None) -> "FilterConfig":
        """DataError naming the field of a non-finite or out-of-range value; returns self."""
        check_numbers(self, where, self.RANGES, DataError, label=label)
        return self


def gap_runs(valid: np.ndarray) -> list[tuple[int, int]]:
    """[(start, stop)) index runs where ``valid`` is False."""
    runs = []
    n = valid.size
    i = 0
    while i < n:
        if not valid[i]:
            j = i
            while j < n and not valid[j]:
                j += 1
            runs.append((i, j))
            i = j
        else:
            i += 1
    return runs


def fill_gaps(ms: MarkerSet, max_gap_frames: int, markers: Sequence[str] | None = None) -> MarkerSet:
    """A copy of ``ms`` with the gaps of ``markers`` (default: all) filled; GapError for a gap too long."""
    pos = ms.positions.copy()
    names = list(markers) if markers is not None else ms.names
    t = np.arange(ms.n_frames)
    for name in names:
        j = ms.names.index(name)
        valid = np.isfinite(pos[:, j]).all(axis=1)
        if valid.all():
            continue
        if valid.sum() < 4:
            raise GapError(f"{ms.source}: marker {name!r} has only {int(valid.sum())} valid frames of {ms.n_frames}")
        runs = gap_runs(valid)
        for a, b in runs:
            if b - a > max_gap_frames:
                raise GapError(
                    f"{ms.source}: marker {name!r} is missing for {b - a} frames (frames {a + 1}-{b}, "
                    f"{a / ms.rate_hz:.2f}-{(b - 1) / ms.rate_hz:.2f} s); the gap limit is {max_gap_frames} frames "
                    "(raise --max-gap or repair the trajectory)"
                )
        cs = CubicSpline(t[valid], pos[valid, j], axis=0)
        first, last = int(np.argmax(valid)), int(ms.n_frames - 1 - np.argmax(valid[::-1]))
        for a, b in runs:
            if a == 0:
                pos[a:b, j] = pos[first, j]
            elif b == ms.n_frames:
                pos[a:b, j] = pos[last, j]
            else:
                pos[a:b, j] = cs(t[a:b])
    return dataclasses.replace(ms, positions=pos)


def lowpass(x: np.ndarray, rate_hz: float, cutoff_hz: float = 6.0, order: int = 4) -> np.ndarray:
    """Zero-lag Butterworth low-pass along axis 0."""
    if not 0 < cutoff_hz < rate_hz / 2:
        raise DataError(f"filter cutoff {cutoff_hz} Hz must be between 0 and the Nyquist frequency {rate_hz / 2} Hz")
    b, a = butter(order, cutoff_hz / (rate_hz / 2.0))
    padlen = min(3 * max(len(a), len(b)), x.shape[0] - 1)
    return filtfilt(b, a, x, axis=0, padlen=padlen)


def preprocess(ms: MarkerSet, cfg: FilterConfig, markers: Sequence[str]) -> MarkerSet:
    """Fill gaps of ``markers`` then low-pass them (other markers are left as read)."""
    ms = fill_gaps(ms, cfg.max_gap_frames, markers)
    pos = ms.positions.copy()
    idx = [ms.names.index(n) for n in markers]
    if ms.n_frames < 10:
        raise DataError(f"{ms.source}: {ms.n_frames} frames are too few to filter (need >= 10)")
    pos[:, idx] = lowpass(pos[:, idx], ms.rate_hz, cfg.cutoff_hz, cfg.order)
    return dataclasses.replace(ms, positions=pos)
