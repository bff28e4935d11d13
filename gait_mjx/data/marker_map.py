"""Which markers stand for hip, knee, ankle, heel, toe (per side), trunk top and pelvis.

Each role is a list of marker names; the role's point is the mean of those markers (so ``hip`` may be a
single trochanter marker or a pair). Built-in map: ``SCHREIBER_MOISSENET_2019`` for the shared data set
(greater trochanter, lateral femoral epicondyle, lateral malleolus, calcaneus, 2nd metatarsal head, C7).

A user map is a JSON file with the same keys (any key left out keeps the built-in value), e.g.::

    {"hip_r": ["RGT"], "knee_r": ["RKNE"], "ankle_r": ["RANK"], "heel_r": ["RHEE"], "toe_r": ["RTOE"],
     "hip_l": ["LGT"], "knee_l": ["LKNE"], "ankle_l": ["LANK"], "heel_l": ["LHEE"], "toe_l": ["LTOE"],
     "trunk_top": ["C7"], "pelvis": ["LASI", "RASI", "LPSI", "RPSI"]}

or CLI options ``--marker ROLE=NAME[,NAME...]`` (repeatable), applied on top of the file.
"""

from __future__ import annotations

import json
import pathlib
from typing import Mapping, Sequence

import numpy as np

from gait_mjx.data.markers import DataError, MarkerError, MarkerSet

ROLES = (
    "hip_r", "knee_r", "ankle_r", "heel_r", "toe_r",
    "hip_l", "knee_l", "ankle_l", "heel_l", "toe_l",
    "trunk_top", "pelvis",
)

SCHREIBER_MOISSENET_2019: dict[str, tuple[str, ...]] = {
    "hip_r": ("R_FTC",), "knee_r": ("R_FLE",), "ankle_r": ("R_FAL",), "heel_r": ("R_FCC",), "toe_r": ("R_FM2",),
    "hip_l": ("L_FTC",), "knee_l": ("L_FLE",), "ankle_l": ("L_FAL",), "heel_l": ("L_FCC",), "toe_l": ("L_FM2",),
    "trunk_top": ("CV7",),
    "pelvis": ("R_IAS", "L_IAS", "R_IPS", "L_IPS"),
}
BUILTIN = {"schreiber-moissenet-2019": SCHREIBER_MOISSENET_2019}


class MarkerMap(dict):
    """role -> tuple of marker names."""

    def point(self, ms: MarkerSet, role: str) -> np.ndarray:
        """[T, 3] position of a role (mean of its markers), m."""
        names = self[role]
        ms.require(names, purpose=f"marker-map role {role!r}")
        return np.mean([ms.marker(n) for n in names], axis=0)

    def check(self, ms: MarkerSet, roles: Sequence[str] = ROLES) -> None:
        missing = {r: [n for n in self[r] if not ms.has(n)] for r in roles}
        missing = {r: v for r, v in missing.items() if v}
        if missing:
            desc = "; ".join(f"role {r!r} needs {v}" for r, v in missing.items())
            raise MarkerError(
                f"{ms.source}: required marker(s) missing: {desc}. Give your own marker map "
                f"(--marker-map FILE.json or --marker ROLE=NAME); the file has {ms.names}"
            )

    def required_markers(self) -> list[str]:
        return sorted({n for r in ROLES for n in self[r]})


def load_marker_map(path: str | pathlib.Path | None = None, overrides: Sequence[str] | Mapping[str, Sequence[str]] = (),
                    base: str = "schreiber-moissenet-2019") -> MarkerMap:
    """Built-in map ``base``, updated by the JSON file ``path`` and then by ``overrides`` ('role=A,B')."""
    if base not in BUILTIN:
        raise DataError(f"marker map: unknown built-in {base!r}; known: {sorted(BUILTIN)}")
    mm = MarkerMap({k: tuple(v) for k, v in BUILTIN[base].items()})
    if path is not None:
        path = pathlib.Path(path)
        try:
            doc = json.loads(path.read_text())
        except FileNotFoundError:
            raise DataError(f"{path}: no such marker-map file") from None
        except (UnicodeDecodeError, json.JSONDecodeError) as e:
            raise DataError(f"{path}: a marker map must be a JSON object {{role: [marker names]}}: {e}") from None
        if not isinstance(doc, dict):
            raise DataError(f"{path}: a marker map must be a JSON object {{role: [marker names]}}, got {type(doc).__name__}")
        _update(mm, doc, str(path))
    if isinstance(overrides, Mapping):
        _update(mm, dict(overrides), "marker map overrides")
    else:
        d = {}
        for o in overrides:
            if "=" not in o:
                raise DataError(f"--marker {o!r}: expected ROLE=NAME[,NAME...] with ROLE one of {list(ROLES)}")
            k, v = o.split("=", 1)
            d[k.strip()] = [s.strip() for s in v.split(",") if s.strip()]
        _update(mm, d, "--marker")
    return mm


def _update(mm: MarkerMap, doc: dict, where: str) -> None:
    for k, v in doc.items():
        if k not in ROLES:
            raise DataError(f"{where}: unknown marker-map role {k!r}; roles are {list(ROLES)}")
        if isinstance(v, str):
            v = [v]
        if not isinstance(v, (list, tuple)) or not v or not all(isinstance(s, str) and s for s in v):
            raise DataError(f"{where}: role {k!r} must be a marker name or a non-empty list of names, got {v!r}")
        mm[k] = tuple(v)
