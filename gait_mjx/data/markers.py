"""``MarkerSet``: one motion-capture trial as every reader returns it, and the data errors.

Positions are in metres, ``[n_frames, n_markers, 3]`` in the lab frame of the file (axes as recorded;
``kinematics`` finds the vertical axis and the walking direction from the data). Missing samples are NaN.
"""

from __future__ import annotations

import dataclasses
import pathlib
from typing import Sequence

import numpy as np


class DataError(ValueError):
    """A trial or data folder that cannot be used; the message names the file, the field and what was expected."""


class MarkerError(DataError):
    """A required marker is missing, or marker names are duplicated."""


class GapError(DataError):
    """A marker gap longer than the configured limit."""


class CycleError(DataError):
    """A trial without a full gait cycle (or without usable gait events)."""


class FormatError(DataError):
    """A file that is not what its extension says, truncated, empty or in unknown units."""


@dataclasses.dataclass(frozen=True)
class GaitEvent:
    """A foot strike or foot off of one side at ``time_s`` (s from the first frame)."""

    kind: str  # "strike" | "off"
    side: str  # "right" | "left"
    time_s: float
    source: str = "labelled"  # "labelled" | "force_plate" | "kinematic"

    def frame(self, rate_hz: float) -> int:
        return int(round(self.time_s * rate_hz))


@dataclasses.dataclass(frozen=True)
class ForcePlate:
    """One force plate: vertical force channel (N, sign as recorded) and its corners (m, lab frame) if known."""

    fz: np.ndarray  # [n_analog]
    corners_m: np.ndarray | None = None  # [4, 3]


@dataclasses.dataclass
class MarkerSet:
    """A trial: marker names, positions (m), rate, labelled events and analog channels."""

    names: list[str]
    positions: np.ndarray  # [T, M, 3] metres, NaN where missing
    rate_hz: float
    events: list[GaitEvent] = dataclasses.field(default_factory=list)
    analog: dict[str, np.ndarray] = dataclasses.field(default_factory=dict)
    analog_rate_hz: float | None = None
    force_plates: list[ForcePlate] = dataclasses.field(default_factory=list)
    source: str = "<memory>"
    units_read: str = "m"  # the units the file held ("mm" or "m"), converted to m here

    def __post_init__(self) -> None:
        self.positions = np.asarray(self.positions, dtype=np.float64)
        self.names = [str(n).strip() for n in self.names]
        if self.positions.ndim != 3 or self.positions.shape[2] != 3:
            raise FormatError(f"{self.source}: marker positions must be [frames, markers, 3], got {self.positions.shape}")
        if self.positions.shape[1] != len(self.names):
            raise FormatError(f"{self.source}: {len(self.names)} marker names for {self.positions.shape[1]} marker columns")
        check_unique(self.names, self.source)
        if not (np.isfinite(self.rate_hz) and self.rate_hz > 0):
            raise FormatError(f"{self.source}: marker rate must be a positive number of Hz, got {self.rate_hz!r}")

    @property
    def n_frames(self) -> int:
        return int(self.positions.shape[0])

    @property
    def time_s(self) -> np.ndarray:
        return np.arange(self.n_frames) / self.rate_hz

    @property
    def duration_s(self) -> float:
        return (self.n_frames - 1) / self.rate_hz

    def has(self, name: str) -> bool:
        return name in self.names

    def marker(self, name: str) -> np.ndarray:
        """[T, 3] positions of one marker (m)."""
        try:
            return self.positions[:, self.names.index(name)]
        except ValueError:
            raise MarkerError(f"{self.source}: marker {name!r} not found; the file has {self.names}") from None

    def require(self, names: Sequence[str], purpose: str = "") -> None:
        missing = [n for n in names if n not in self.names]
        if missing:
            why = f" (needed for {purpose})" if purpose else ""
            raise MarkerError(f"{self.source}: required marker(s) {missing} missing{why}; the file has {self.names}")


def check_unique(names: Sequence[str], source: str) -> None:
    seen: dict[str, int] = {}
    dups = []
    for n in names:
        if n in seen and n not in dups:
            dups.append(n)
        seen[n] = seen.get(n, 0) + 1
    if dups:
        raise MarkerError(
            f"{source}: duplicate marker names {dups}; each marker name must appear once "
            "(rename them in the file, or relabel in your capture software)"
        )


def short(path: str | pathlib.Path) -> str:
    return str(path)
