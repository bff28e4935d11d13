"""Gait cycles (foot strike to the next foot strike of the same leg) and time normalisation to 0..100 %."""

from __future__ import annotations

import dataclasses

import numpy as np

from gait_mjx.data.kinematics import ANGLE_NAMES, EQ_NAMES, HEIGHT_NAMES, Kinematics
from gait_mjx.data.markers import CycleError, GaitEvent

N_POINTS = 101  # 0, 1, ..., 100 % of the cycle
MIN_STRIDE_S, MAX_STRIDE_S = 0.5, 3.0


@dataclasses.dataclass
class Cycle:
    side: str  # leg whose strikes bound the cycle
    t0: float
    t1: float
    foot_off: float | None  # ipsilateral foot off inside the cycle (s)
    contra_off: float | None  # first contralateral foot off after t0
    contra_strike: float | None  # contralateral strike inside the cycle
    curves: dict[str, np.ndarray]  # name -> [N_POINTS] (rad for angles, m for heights)
    stride_length_m: float
    source: str

    @property
    def stride_time_s(self) -> float:
        return self.t1 - self.t0

    @property
    def speed_mps(self) -> float:
        return self.stride_length_m / self.stride_time_s

    @property
    def stance_frac(self) -> float:
        return np.nan if self.foot_off is None else (self.foot_off - self.t0) / self.stride_time_s

    @property
    def contra_strike_frac(self) -> float:
        return np.nan if self.contra_strike is None else (self.contra_strike - self.t0) / self.stride_time_s

    @property
    def double_support_frac(self) -> float:
        if None in (self.foot_off, self.contra_off, self.contra_strike):
            return np.nan
        first = self.contra_off - self.t0
        second = self.foot_off - self.contra_strike
        if first < 0 or second < 0:
            return np.nan
        return (first + second) / self.stride_time_s


def normalise(t: np.ndarray, x: np.ndarray, t0: float, t1: float, n: int = N_POINTS) -> np.ndarray:
    return np.interp(np.linspace(t0, t1, n), t, x)


def cut_cycles(kin: Kinematics, events: list[GaitEvent], sides=("right", "left")) -> list[Cycle]:
    """All full cycles per side; strikes closer than MIN_STRIDE_S or further than MAX_STRIDE_S are not paired."""
    t = kin.time_s
    out = []
    for side in sides:
        other = "left" if side == "right" else "right"
        k = side[0]
        strikes = sorted(e.time_s for e in events if e.kind == "strike" and e.side == side)
        for t0, t1 in zip(strikes[:-1], strikes[1:]):
            if not (MIN_STRIDE_S <= t1 - t0 <= MAX_STRIDE_S) or t0 < 0 or t1 > t[-1] + 1e-9:
                continue
            def first(kind, sd, lo=t0, hi=t1):
                c = [e.time_s for e in events if e.kind == kind and e.side == sd and lo < e.time_s < hi]
                return min(c) if c else None
            curves = {n: normalise(t, kin.angles[n], t0, t1) for n in ANGLE_NAMES + EQ_NAMES}
            curves.update({n: normalise(t, kin.heights[n], t0, t1) for n in HEIGHT_NAMES})
            heel = kin.fwd[f"heel_{k}"]
            sl = float(np.interp(t1, t, heel) - np.interp(t0, t, heel))
            out.append(Cycle(side, t0, t1, first("off", side), first("off", other), first("strike", other), curves, sl, kin.source))
    return out


def require_cycles(cycles: list[Cycle], source: str, events: list[GaitEvent] | None = None) -> None:
    """CycleError unless the trial holds at least one full cycle (of either leg)."""
    if not cycles:
        found = ""
        if events is not None:
            st = {s: [round(float(e.time_s), 2) for e in events if e.kind == "strike" and e.side == s] for s in ("right", "left")}
            srcs = sorted({e.source for e in events}) or ["none"]
            found = f"; foot strikes found ({'/'.join(srcs)} events): right {st['right']} s, left {st['left']} s"
        raise CycleError(
            f"{source}: no full gait cycle (need two foot strikes of one leg {MIN_STRIDE_S}-{MAX_STRIDE_S} s apart "
            f"inside the recording){found}; record a longer trial or choose another event source (--events)"
        )


def shift_periodic(curve: np.ndarray, delta: float) -> np.ndarray:
    """curve(phase - delta) on the same 0..1 grid, treating the cycle as periodic (points 0..N-2 + wrap)."""
    n = curve.shape[-1]
    base = np.asarray(curve)[..., : n - 1]
    grid = np.linspace(0.0, 1.0, n)
    src = (grid - delta) % 1.0
    xp = np.linspace(0.0, 1.0, n)  # base[i] at i/(n-1); wrap: value at 1 = base[0]
    ext = np.concatenate([base, base[..., :1]], axis=-1)
    return np.interp(src, xp, ext) if ext.ndim == 1 else np.stack([np.interp(src, xp, e) for e in ext])


def periodise(curve: np.ndarray) -> np.ndarray:
    """Remove the linear drift that makes the end of a cycle differ from its start (end - start spread
    linearly over the cycle), so that curve[0] == curve[-1]; both become the mean of the two."""
    c = np.asarray(curve, dtype=np.float64)
    d = c[..., -1:] - c[..., :1]
    x = np.linspace(0.0, 1.0, c.shape[-1])
    return c - d * (x - 0.5)
