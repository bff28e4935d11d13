"""The table cells of an evaluation's report: numbers, ``[mean, sd]`` pairs and signed percentages as text
(``report``'s sections, ``report_starts``' and ``gait-mjx eval``'s summary print them alike)."""

from __future__ import annotations

import math
from typing import Any


def fmt_num(x: Any, nd: int = 3) -> str:
    """A number with ``nd`` decimals for a table; None / NaN -> "–", +inf -> "∞"."""
    if x is None:
        return "–"
    if isinstance(x, float) and not math.isfinite(x):
        return "∞" if x > 0 else "–"
    return f"{x:.{nd}f}"


def fmt_mean_sd(v: Any, nd: int = 3) -> str:
    """A ``[mean, sd]`` pair as "mean ± sd"; empty / None -> "–"."""
    if not v:
        return "–"
    return f"{fmt_num(v[0], nd)} ± {fmt_num(v[1], nd)}"


def fmt_pct(x: Any) -> str:
    """A signed percentage ("+12.3 %"); None -> "–"."""
    return "–" if x is None else f"{x:+.1f} %"
