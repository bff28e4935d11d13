"""The reference gait of a subject: what the robot tracks.

Two forms of one thing:

* ``SubjectReference`` - plain Python/NumPy, read from and written to a reference file (JSON), with the
  subject's anthropometrics, walking characteristics and mean cycles for reports.
* ``GaitReference`` - a ``flax.struct`` pytree of JAX arrays, evaluated inside jit/vmap by the environment.
  ``stack_references`` gives one with a leading subject axis; ``jax.tree.map(lambda x: x[i], ref)`` one subject.

Conventions (see README "Angles and signs")
--------------------------------------------
* phase in [0, 1): 0 at right foot strike, advancing at 1 / stride_time_s per second. Left-leg joints
  are expressed on the same (right-leg) phase, so left foot strike is near phase 0.5.
* ``JOINTS`` angles in rad, flexion positive: hip = thigh against trunk (0 standing), knee = thigh
  against shank (0 straight, positive flexed), ankle = dorsiflexion positive (0 with the foot at right
  angles to the shank), trunk = pitch of the trunk from vertical, forward lean positive.
* ``HEIGHTS`` in m above the floor: the hip joint (mean of both sides) and each ankle joint centre.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
from typing import Any, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from gait_mjx.data.fourier import fourier_eval, n_harmonics

JOINTS = ("hip_r", "knee_r", "ankle_r", "hip_l", "knee_l", "ankle_l", "trunk")
HEIGHTS = ("hip_z", "ankle_r_z", "ankle_l_z")
FORMAT = "gait_mjx.reference/1"

DATA_ATTRIBUTION = (
    "Derived from: Schreiber C & Moissenet F (2019). A multimodal dataset of human gait at different "
    "walking speeds established on injury-free adult participants. Scientific Data 6, 111. "
    "doi:10.1038/s41597-019-0124-4; data doi:10.6084/m9.figshare.7734767. Licensed CC BY 4.0 "
    "(https://creativecommons.org/licenses/by/4.0/). Changes: joint angles, gait events and cycles "
    "computed from the marker trajectories, time-normalised and fitted with Fourier series by gait_mjx."
)


class ReferenceError(ValueError):
    """A reference file or subject that cannot be used; the message names the file and field."""


@dataclasses.dataclass
class SubjectReference:
    """One subject's reference gait and characteristics (NumPy; units in field names)."""

    subject_id: str
    height_m: float
    mass_kg: float
    speed_mps: float
    stride_time_s: float
    joint_coeffs: np.ndarray  # [len(JOINTS), 2H+1], rad
    height_coeffs: np.ndarray  # [len(HEIGHTS), 2H+1], m
    characteristics: dict[str, Any] = dataclasses.field(default_factory=dict)  # Table 1 values
    mean_cycles: dict[str, Any] = dataclasses.field(default_factory=dict)  # {name: {"mean": [101], "sd": [101]}}
    fit_rms_deg: dict[str, float] = dataclasses.field(default_factory=dict)  # Fourier fit error per joint
    sources: list[str] = dataclasses.field(default_factory=list)  # trial files used

    @property
    def harmonics(self) -> int:
        return n_harmonics(self.joint_coeffs.shape[-1])

    def validate(self, where: str = "reference") -> None:
        """Refuse shapes, NaNs and impossible values with a message naming ``where`` and the field."""
        w = f"{where}: subject {self.subject_id!r}"
        jc = np.asarray(self.joint_coeffs)
        hc = np.asarray(self.height_coeffs)
        if jc.ndim != 2 or jc.shape[0] != len(JOINTS):
            raise ReferenceError(f"{w}: field 'joint_coeffs' must be [{len(JOINTS)}, 2H+1] for joints {JOINTS}, got {jc.shape}")
        if jc.shape[1] < 3 or jc.shape[1] % 2 != 1:
            raise ReferenceError(f"{w}: field 'joint_coeffs' needs 2H+1 >= 3 coefficients (H >= 1 harmonics), got {jc.shape[1]}")
        if hc.shape != (len(HEIGHTS), jc.shape[1]):
            raise ReferenceError(f"{w}: field 'height_coeffs' must be [{len(HEIGHTS)}, {jc.shape[1]}] for {HEIGHTS}, got {hc.shape}")
        for name, arr in (("joint_coeffs", jc), ("height_coeffs", hc)):
            if not np.all(np.isfinite(arr)):
                raise ReferenceError(f"{w}: field '{name}' holds NaN or infinite coefficients")
        for name, lo, hi in (("height_m", 1.0, 2.3), ("mass_kg", 25.0, 250.0), ("speed_mps", 0.05, 3.0), ("stride_time_s", 0.4, 3.0)):
            v = float(getattr(self, name))
            if not (math.isfinite(v) and lo <= v <= hi):
                raise ReferenceError(f"{w}: field '{name}' = {v!r} is outside the expected range {lo}..{hi}")

    def to_json(self) -> dict[str, Any]:
        return {
            "subject_id": self.subject_id,
            "height_m": float(self.height_m),
            "mass_kg": float(self.mass_kg),
            "speed_mps": float(self.speed_mps),
            "stride_time_s": float(self.stride_time_s),
            "harmonics": self.harmonics,
            "joints": list(JOINTS),
            "joint_coeffs": np.asarray(self.joint_coeffs).tolist(),
            "heights": list(HEIGHTS),
            "height_coeffs": np.asarray(self.height_coeffs).tolist(),
            "characteristics": _plain(self.characteristics),
            "mean_cycles": _plain(self.mean_cycles),
            "fit_rms_deg": _plain(self.fit_rms_deg),
            "sources": list(self.sources),
        }

    @classmethod
    def from_json(cls, d: dict[str, Any], where: str = "reference") -> "SubjectReference":
        sid = d.get("subject_id", "?")
        for key in ("subject_id", "height_m", "mass_kg", "speed_mps", "stride_time_s", "joint_coeffs", "height_coeffs"):
            if key not in d:
                raise ReferenceError(f"{where}: subject {sid!r} lacks field '{key}'")
        if list(d.get("joints", JOINTS)) != list(JOINTS):
            raise ReferenceError(f"{where}: subject {sid!r} field 'joints' must be {list(JOINTS)}, got {d.get('joints')}")
        try:
            ref = cls(
                subject_id=str(d["subject_id"]),
                height_m=float(d["height_m"]),
                mass_kg=float(d["mass_kg"]),
                speed_mps=float(d["speed_mps"]),
                stride_time_s=float(d["stride_time_s"]),
                joint_coeffs=np.asarray(d["joint_coeffs"], dtype=np.float64),
                height_coeffs=np.asarray(d["height_coeffs"], dtype=np.float64),
                characteristics=dict(d.get("characteristics", {})),
                mean_cycles=dict(d.get("mean_cycles", {})),
                fit_rms_deg=dict(d.get("fit_rms_deg", {})),
                sources=list(d.get("sources", [])),
            )
        except (TypeError, ValueError) as e:
            raise ReferenceError(f"{where}: subject {sid!r} has a field of the wrong type: {e}") from e
        ref.validate(where)
        return ref


def _plain(x: Any) -> Any:
    """NumPy scalars/arrays -> JSON-able Python values, recursively."""
    if isinstance(x, dict):
        return {str(k): _plain(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_plain(v) for v in x]
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, np.generic):
        return x.item()
    return x


SAVE_SIGNIFICANT_DIGITS = 7  # floats in written reference files (relative rounding error <= 5e-7)


def _rounded(x: Any, digits: int = SAVE_SIGNIFICANT_DIGITS) -> Any:
    """``x`` (JSON-able) with every float rounded to ``digits`` significant digits; NaN/inf kept."""
    if isinstance(x, float):
        return float(f"{x:.{digits}g}") if math.isfinite(x) else x
    if isinstance(x, dict):
        return {k: _rounded(v, digits) for k, v in x.items()}
    if isinstance(x, list):
        return [_rounded(v, digits) for v in x]
    return x


def save_references(path: str | pathlib.Path, subjects: Sequence[SubjectReference], attribution: str = DATA_ATTRIBUTION, **meta: Any) -> None:
    """Write a reference file (JSON) holding ``subjects``: compact (no indentation), floats rounded to
    ``SAVE_SIGNIFICANT_DIGITS`` significant digits; fields as ``SubjectReference.to_json``."""
    from gait_mjx.io_atomic import write_text

    doc = {"format": FORMAT, "attribution": attribution, **_plain(meta), "subjects": [s.to_json() for s in subjects]}
    write_text(path, json.dumps(_rounded(doc), separators=(",", ":")))


def load_references(path: str | pathlib.Path, subject_ids: Sequence[str] | None = None) -> list[SubjectReference]:
    """Read a reference file; ``subject_ids`` selects and orders subjects (error if one is missing)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ReferenceError(f"{path}: no such reference file")
    try:
        doc = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as e:
        raise ReferenceError(f"{path}: not a gait_mjx reference file (expected JSON of format {FORMAT!r}): {e}") from e
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        got = doc.get("format") if isinstance(doc, dict) else type(doc).__name__
        raise ReferenceError(f"{path}: field 'format' must be {FORMAT!r}, got {got!r}")
    subjects = [SubjectReference.from_json(d, where=str(path)) for d in doc.get("subjects", [])]
    if not subjects:
        raise ReferenceError(f"{path}: field 'subjects' is empty")
    if subject_ids is None:
        return subjects
    by_id = {s.subject_id: s for s in subjects}
    missing = [str(i) for i in subject_ids if str(i) not in by_id]
    if missing:
        raise ReferenceError(f"{path}: subjects {missing} not found; the file holds {sorted(by_id)}")
    return [by_id[str(i)] for i in subject_ids]


RETIMED_SEPARATOR = "@"  # a retimed copy's id: "<subject>@<speed scale>x", e.g. "2014001@0.65x"


def retimed(ref: SubjectReference, speed_scale: float, where: str = "retime") -> SubjectReference:
    """``ref`` walked at ``speed_scale`` x its speed, as a treadmill gait trainer plays a recorded pattern at the
    belt speed a therapist sets: the joint and height patterns over the gait phase are kept, the stride time is
    divided by ``speed_scale`` and the speed multiplied by it (so the stride length stays the subject's). A time
    scaling of the measured gait, not a measured slow gait: a person walking slower also changes the pattern. The id
    becomes ``"<id>@<scale>x"``; in ``characteristics`` the speed, stride time and cadence are the retimed ones, and
    ``retimed`` holds the source id, the scale and the measured speed and stride time. Refuses a scale that is not
    finite and positive, or one that takes the stride time or speed out of ``SubjectReference.validate``'s ranges,
    naming ``where``, the subject and the field."""
    s = float(speed_scale)
    if not (math.isfinite(s) and s > 0.0):
        raise ReferenceError(f"{where}: speed scale {speed_scale!r} for subject {ref.subject_id!r} must be finite and > 0")
    if RETIMED_SEPARATOR in ref.subject_id:
        raise ReferenceError(f"{where}: subject {ref.subject_id!r} is already retimed; retime its source instead")
    speed, stride = ref.speed_mps * s, ref.stride_time_s / s
    c = dict(ref.characteristics)
    c.update(speed_mps=speed, stride_time_s=stride,
             retimed={"source_subject_id": ref.subject_id, "speed_scale": s,
                      "measured_speed_mps": ref.speed_mps, "measured_stride_time_s": ref.stride_time_s})
    if "cadence_steps_per_min" in c:
        c["cadence_steps_per_min"] = float(c["cadence_steps_per_min"]) * s
    out = dataclasses.replace(ref, subject_id=f"{ref.subject_id}{RETIMED_SEPARATOR}{s:g}x", speed_mps=speed,
                              stride_time_s=stride, characteristics=c)
    out.validate(f"{where} (speed scale {s:g})")
    return out


def retimed_references(subjects: Sequence[SubjectReference], speed_scales: Sequence[float],
                       where: str = "retime") -> list[SubjectReference]:
    """Every subject at every scale of ``speed_scales`` (1 keeps the subject as it is, under its own id), subject by
    subject in the order given."""
    if not speed_scales:
        raise ReferenceError(f"{where}: no speed scales given")
    return [s if float(k) == 1.0 else retimed(s, k, where) for s in subjects for k in speed_scales]


def default_reference_path() -> pathlib.Path:
    """The shipped default reference file (five subjects of the shared data set)."""
    return pathlib.Path(__file__).resolve().parents[2] / "assets" / "references" / "default.json"


@struct.dataclass
class GaitReference:
    """Reference gait as JAX arrays (optionally with a leading subject axis on every leaf).

    joint_coeffs [..., 7, 2H+1] rad; height_coeffs [..., 3, 2H+1] m; stride_time_s, speed_mps,
    height_m, mass_kg [...].
    """

    joint_coeffs: jax.Array
    height_coeffs: jax.Array
    stride_time_s: jax.Array
    speed_mps: jax.Array
    height_m: jax.Array
    mass_kg: jax.Array

    @classmethod
    def from_subject(cls, s: SubjectReference, dtype=jnp.float32) -> "GaitReference":
        s.validate()
        return cls(
            joint_coeffs=jnp.asarray(s.joint_coeffs, dtype),
            height_coeffs=jnp.asarray(s.height_coeffs, dtype),
            stride_time_s=jnp.asarray(s.stride_time_s, dtype),
            speed_mps=jnp.asarray(s.speed_mps, dtype),
            height_m=jnp.asarray(s.height_m, dtype),
            mass_kg=jnp.asarray(s.mass_kg, dtype),
        )


def stack_references(subjects: Sequence[SubjectReference], dtype=jnp.float32) -> GaitReference:
    """One GaitReference with a leading subject axis. All subjects must share the harmonic count."""
    if not subjects:
        raise ReferenceError("stack_references: no subjects given")
    hs = {s.subject_id: s.harmonics for s in subjects}
    if len(set(hs.values())) != 1:
        raise ReferenceError(f"subjects have different harmonic counts {hs}; rebuild them with one --harmonics value")
    refs = [GaitReference.from_subject(s, dtype) for s in subjects]
    return jax.tree.map(lambda *xs: jnp.stack(xs), *refs)


@struct.dataclass
class ReferenceState:
    """The reference at one phase: angles (rad), rates (rad/s), accelerations (rad/s^2), heights (m)."""

    q: jax.Array  # [..., 7]
    dq: jax.Array
    ddq: jax.Array
    heights: jax.Array  # [..., 3]
    dheights: jax.Array  # m/s


def reference_state(ref: GaitReference, phase: jax.Array) -> ReferenceState:
    """Evaluate an unbatched ``ref`` at ``phase`` (scalar in [0, 1)); vmap for batches."""
    t = ref.stride_time_s
    q, dq_dp, ddq_dp = fourier_eval(ref.joint_coeffs, phase)
    z, dz_dp, _ = fourier_eval(ref.height_coeffs, phase)
    return ReferenceState(q=q, dq=dq_dp / t, ddq=ddq_dp / t**2, heights=z, dheights=dz_dp / t)
