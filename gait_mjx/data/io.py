"""Readers: C3D (through ezc3d), OpenSim TRC and CSV, all returning one ``MarkerSet`` in metres.

Why ezc3d for C3D: it is maintained (pyomeco / S2M lab, regular releases and wheels for Linux, macOS and
Windows), written in C++ so a trial loads in milliseconds, reads every processor format (Intel, DEC,
MIPS) and both integer and float data, and exposes the parameter groups we need (POINT:UNITS, EVENT,
ANALOG scale/offset already applied, FORCE_PLATFORM corners). The pure-Python ``c3d`` package would work
too but is slower and leaves analog scaling and events to the caller. ezc3d silently returns fewer frames
for a truncated file, so ``read_c3d`` first checks the file size against the header.

Units: C3D ``POINT:UNITS``, the TRC ``Units`` header field, or for CSV a ``[mm]``/``[m]`` suffix in the
column names or a ``# units=mm`` comment line. If the file declares no units they are detected from the
data (``detect_units``: the vertical spread of the markers of a standing or walking person is ~0.1-2 m,
i.e. 100-2000 mm). A declared unit that contradicts the data is refused.

Missing samples: NaN, and the all-zero samples some systems write for a lost marker, become NaN.
"""

from __future__ import annotations

import csv
import itertools
import math
import pathlib
import re
import struct
from typing import Sequence

import numpy as np

from gait_mjx.io_atomic import write_lines, write_text
from gait_mjx.data.markers import DataError, ForcePlate, FormatError, GaitEvent, MarkerSet, check_unique

UNIT_SCALE = {"mm": 1e-3, "cm": 1e-2, "m": 1.0}
SUPPORTED = (".c3d", ".trc", ".csv")


def read_trial(path: str | pathlib.Path, units: str | None = None, rate_hz: float | None = None) -> MarkerSet:
    """Read a trial by extension (.c3d, .trc, .csv). ``units``/``rate_hz`` override what the file says."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise FormatError(f"{path}: no such file")
    ext = path.suffix.lower()
    if ext == ".c3d":
        return read_c3d(path, units=units)
    if ext == ".trc":
        return read_trc(path, units=units, rate_hz=rate_hz)
    if ext == ".csv":
        return read_csv(path, units=units, rate_hz=rate_hz)
    raise FormatError(f"{path}: unknown trial extension {ext!r}; expected one of {SUPPORTED}")


# --------------------------------------------------------------------------------------------- units
def detect_units(positions: np.ndarray) -> str:
    """'mm' or 'm' from the spread of the markers (markers of a person span ~0.3..15 m of lab: > 50 units means mm)."""
    p = positions[np.isfinite(positions).all(axis=-1)]
    if p.size == 0:
        raise FormatError("no valid marker sample to detect units from")
    spread = float(np.max(np.ptp(p.reshape(-1, 3), axis=0)))
    return "mm" if spread > 50.0 else "m"


def _unit_scale(declared: str | None, positions: np.ndarray, where: str) -> tuple[float, str]:
    detected = detect_units(positions) if np.isfinite(positions).any() else None
    if declared is None or declared.strip() == "":
        if detected is None:
            raise FormatError(f"{where}: no valid marker sample, cannot detect units")
        return UNIT_SCALE[detected], detected
    d = declared.strip().lower()
    if d not in UNIT_SCALE:
        raise FormatError(f"{where}: field 'units' = {declared!r}; expected one of {sorted(UNIT_SCALE)}")
    if detected is not None and (UNIT_SCALE[d] <= 1e-2) != (detected == "mm"):
        raise FormatError(
            f"{where}: field 'units' says {declared!r} but the marker coordinates span "
            f"{np.nanmax(np.ptp(positions.reshape(-1, 3), axis=0)):.3g} units, which looks like {detected!r}; "
            "fix the units in the file or pass --units explicitly"
        )
    return UNIT_SCALE[d], d


def _zeros_to_nan(pos: np.ndarray) -> np.ndarray:
    pos = np.array(pos, dtype=np.float64)
    lost = np.all(pos == 0.0, axis=-1)
    pos[lost] = np.nan
    return pos


# ----------------------------------------------------------------------------------------------- C3D
def _c3d_expected_size(path: pathlib.Path) -> tuple[int, int]:
    """(expected bytes, actual bytes) from the C3D header; FormatError if it is not a C3D header."""
    raw = path.read_bytes()[:512]
    if len(raw) < 512 or raw[1] != 0x50:
        raise FormatError(f"{path}: not a C3D file (a C3D header starts with a block number and byte 0x50)")
    for endian in ("<", ">"):
        w = struct.unpack(endian + "256H", raw)
        n_points, n_analog, first, last = w[1], w[2], w[3], w[4]
        data_start = w[8]
        scale = struct.unpack(endian + "f", raw[12:16])[0]
        n_frames = last - first + 1
        if 0 < n_frames < 10_000_000 and 0 < data_start < 1_000_000 and math.isfinite(scale):
            break
    else:  # pragma: no cover
        raise FormatError(f"{path}: C3D header is unreadable")
    word = 4 if scale < 0 else 2
    expected = (data_start - 1) * 512 + n_frames * (4 * n_points + n_analog) * word
    return expected, path.stat().st_size


def read_c3d(path: str | pathlib.Path, units: str | None = None) -> MarkerSet:
    path = pathlib.Path(path)
    if path.stat().st_size == 0:
        raise FormatError(f"{path}: empty file; expected a C3D trial")
    expected, actual = _c3d_expected_size(path)
    if actual < expected:
        raise FormatError(
            f"{path}: truncated C3D: the header announces {expected} bytes of data, the file has {actual}"
        )
    import ezc3d

    try:
        c = ezc3d.c3d(str(path), extract_forceplat_data=False)
    except (OSError, RuntimeError, ValueError) as e:
        raise FormatError(f"{path}: ezc3d cannot read this C3D file: {e}") from e
    p = c["parameters"]
    names = [str(s).strip() for s in p["POINT"]["LABELS"]["value"]]
    if "LABELS2" in p["POINT"]:
        names += [str(s).strip() for s in p["POINT"]["LABELS2"]["value"]]
    pts = np.asarray(c["data"]["points"])[:3]  # [3, M, T]
    names = names[: pts.shape[1]]
    check_unique(names, str(path))
    pos = _zeros_to_nan(np.transpose(pts, (2, 1, 0)))
    declared = None
    if "UNITS" in p["POINT"] and len(p["POINT"]["UNITS"]["value"]):
        declared = str(p["POINT"]["UNITS"]["value"][0])
    scale, unit = _unit_scale(declared if units is None else units, pos, f"{path} (POINT:UNITS)")
    rate = float(np.asarray(p["POINT"]["RATE"]["value"]).ravel()[0])

    events = []
    if "EVENT" in p and "LABELS" in p["EVENT"]:
        labels = list(p["EVENT"]["LABELS"]["value"])
        contexts = list(p["EVENT"].get("CONTEXTS", {}).get("value", [""] * len(labels)))
        times = np.asarray(p["EVENT"]["TIMES"]["value"], dtype=np.float64).reshape(2, -1)
        t = times[0] * 60.0 + times[1]  # row 0 minutes, row 1 seconds
        start = 0.0
        if "TRIAL" in p and "ACTUAL_START_FIELD" in p["TRIAL"]:
            sf = np.asarray(p["TRIAL"]["ACTUAL_START_FIELD"]["value"]).ravel()
            start = (float(sf[0]) + 65536.0 * float(sf[1] if sf.size > 1 else 0) - 1.0) / rate
        else:
            start = (c["header"]["points"]["first_frame"]) / rate
        for lab, ctx, ti in zip(labels, contexts, t):
            ev = _parse_event(str(lab), str(ctx), float(ti) - start, "labelled")
            if ev is not None:
                events.append(ev)

    analog: dict[str, np.ndarray] = {}
    arate = None
    plates: list[ForcePlate] = []
    if "ANALOG" in p and len(p["ANALOG"]["LABELS"]["value"]):
        alabels = [str(s).strip() for s in p["ANALOG"]["LABELS"]["value"]]
        adata = np.asarray(c["data"]["analogs"])[0]
        arate = float(np.asarray(p["ANALOG"]["RATE"]["value"]).ravel()[0])
        for i, lab in enumerate(alabels[: adata.shape[0]]):
            analog[lab] = adata[i]
        corners = None
        if "FORCE_PLATFORM" in p and "CORNERS" in p["FORCE_PLATFORM"]:
            cv = np.asarray(p["FORCE_PLATFORM"]["CORNERS"]["value"], dtype=np.float64)
            if cv.ndim == 3 and cv.shape[:2] == (3, 4):
                corners = np.transpose(cv, (2, 1, 0)) * scale  # [plates, 4, 3] in m
        k = 1
        while f"Fz{k}" in analog:
            cn = corners[k - 1] if corners is not None and k - 1 < corners.shape[0] else None
            plates.append(ForcePlate(fz=analog[f"Fz{k}"], corners_m=cn))
            k += 1
    return MarkerSet(names, pos * scale, rate, events, analog, arate, plates, source=str(path), units_read=unit)


def _parse_event(label: str, context: str, time_s: float, source: str) -> GaitEvent | None:
    lab = re.sub(r"[\d_\-\s]+", " ", label).strip().lower()
    side = context.strip().lower()
    kind = {"foot strike": "strike", "foot off": "off", "heel strike": "strike", "toe off": "off"}.get(lab)
    if kind is None or side not in ("right", "left"):
        return None
    return GaitEvent(kind, side, time_s, source)


# ----------------------------------------------------------------------------------------------- TRC
def _exact_cells(parts: list[str], n: int, where: str, what: str) -> list[str]:
    """``parts`` if it holds exactly ``n`` cells (trailing empty cells beyond ``n`` are dropped), else a
    FormatError naming ``where``: a short row would shift every later coordinate."""
    while len(parts) > n and parts[-1].strip() == "":
        parts = parts[:-1]
    if len(parts) != n:
        raise FormatError(f"{where}: {len(parts)} cells, expected {n} ({what}); the row is missing or has extra values")
    return parts


def read_trc(path: str | pathlib.Path, units: str | None = None, rate_hz: float | None = None) -> MarkerSet:
    """OpenSim TRC: 'PathFileType' line, header names + values (DataRate ... Units ...), marker names, X1 Y1 Z1."""
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        raise FormatError(f"{path}: not a TRC text file (binary content): {e}") from e
    lines = text.splitlines()
    if not lines or not text.strip():
        raise FormatError(f"{path}: empty file; expected an OpenSim TRC trial")
    if not lines[0].startswith("PathFileType"):
        raise FormatError(f"{path}: not a TRC file: the first line must start with 'PathFileType', got {lines[0][:40]!r}")
    if len(lines) < 6:
        raise FormatError(f"{path}: TRC header incomplete (expected 5 header lines and data)")
    keys = lines[1].split("\t")
    vals = lines[2].split("\t")
    hdr = {k.strip(): v.strip() for k, v in zip(keys, vals)}
    rate = rate_hz or float(hdr.get("DataRate", hdr.get("CameraRate", "nan")))
    declared = units or hdr.get("Units")
    name_row = lines[3].split("\t")
    names = [n.strip() for n in name_row[2:] if n.strip() != ""]
    check_unique(names, str(path))
    rows = []
    n_cells = 2 + 3 * len(names)  # Frame#, Time, X/Y/Z per marker
    for i, ln in enumerate(lines[5:], start=6):
        if not ln.strip():
            continue
        parts = _exact_cells(ln.split("\t"), n_cells, f"{path}: line {i}", "Frame#, Time and X/Y/Z of each marker")
        vals_f = []
        for v in parts[2:]:
            v = v.strip()
            try:
                vals_f.append(float(v) if v else np.nan)
            except ValueError:
                raise FormatError(f"{path}: line {i}: {v!r} is not a number") from None
        rows.append(vals_f)
    if not rows:
        raise FormatError(f"{path}: TRC file has a header but no data rows")
    pos = _zeros_to_nan(np.asarray(rows).reshape(len(rows), len(names), 3))
    scale, unit = _unit_scale(declared, pos, f"{path} (Units)")
    return MarkerSet(names, pos * scale, rate, source=str(path), units_read=unit)


# ----------------------------------------------------------------------------------------------- CSV
_COORD = re.compile(r"^(?P<name>.+?)[\s_:.\-]+(?P<axis>[xyzXYZ])(\s*\[(?P<unit>mm|cm|m)\])?$")


def read_csv(path: str | pathlib.Path, units: str | None = None, rate_hz: float | None = None) -> MarkerSet:
    """CSV with one column per coordinate: ``time`` (s, optional) then ``<marker>_X, <marker>_Y, <marker>_Z``.

    Column names may carry a unit (``R_FTC_X [mm]``); comment lines ``# units=mm`` and ``# rate_hz=100``
    give units and rate. Without a time column or a rate the rate must be passed (``--rate``).
    """
    path = pathlib.Path(path)
    try:
        text = path.read_text()
    except UnicodeDecodeError as e:
        raise FormatError(f"{path}: not a CSV text file (binary content): {e}") from e
    meta: dict[str, str] = {}
    body, body_lines = [], []  # non-comment lines and their 1-based line numbers in the file
    for line_no, ln in enumerate(text.splitlines(), start=1):
        if ln.startswith("#"):
            for m in re.finditer(r"(\w+)\s*=\s*([^\s,;]+)", ln):
                meta[m.group(1).lower()] = m.group(2)
        elif ln.strip():
            body.append(ln)
            body_lines.append(line_no)
    if not body:
        raise FormatError(f"{path}: empty CSV; expected a header row 'time,<marker>_X,<marker>_Y,<marker>_Z,...' and data rows")
    rdr = list(csv.reader(body))
    header = [h.strip() for h in rdr[0]]
    if len(rdr) < 2:
        raise FormatError(f"{path}: CSV has a header but no data rows")
    time_col = None
    coords: dict[str, dict[str, int]] = {}
    order: list[str] = []
    col_units = set()
    for j, h in enumerate(header):
        if h.lower() in ("time", "time_s", "t", "time [s]"):
            time_col = j
            continue
        if h.lower() in ("frame", "frame#"):
            continue
        m = _COORD.match(h)
        if not m:
            raise FormatError(f"{path}: column {j + 1} {h!r} is not 'time' nor '<marker>_X|Y|Z'")
        name, axis = m.group("name"), m.group("axis").lower()
        if m.group("unit"):
            col_units.add(m.group("unit"))
        d = coords.setdefault(name, {})
        if axis in d:
            raise FormatError(f"{path}: duplicate marker names: column {h!r} repeats marker {name!r} axis {axis.upper()}")
        if name not in order:
            order.append(name)
        d[axis] = j
    incomplete = [n for n in order if set(coords[n]) != {"x", "y", "z"}]
    if incomplete:
        raise FormatError(f"{path}: markers {incomplete} lack an X, Y or Z column")
    rows = []
    for line_no, r in zip(body_lines[1:], rdr[1:]):
        r = _exact_cells(r, len(header), f"{path}: line {line_no}", "one per header column")
        try:
            rows.append([float(v) if v.strip() not in ("", "nan", "NaN") else np.nan for v in r])
        except ValueError as e:
            raise FormatError(f"{path}: line {line_no}: a data cell is not a number: {e}") from None
    data = np.array(rows, dtype=np.float64)
    pos = np.stack([np.stack([data[:, coords[n][a]] for a in "xyz"], axis=-1) for n in order], axis=1)
    pos = _zeros_to_nan(pos)
    if rate_hz is None and "rate_hz" in meta:
        rate_hz = float(meta["rate_hz"])
    if rate_hz is None and time_col is not None:
        dt = np.diff(data[:, time_col])
        if dt.size == 0 or not np.all(dt > 0):
            raise FormatError(f"{path}: column 'time' must increase from row to row")
        rate_hz = 1.0 / float(np.median(dt))
    if rate_hz is None:
        raise FormatError(f"{path}: no 'time' column and no '# rate_hz=' line; pass the sample rate (--rate)")
    if len(col_units) > 1:
        raise FormatError(f"{path}: columns mix units {sorted(col_units)}")
    declared = units or (col_units.pop() if col_units else meta.get("units"))
    scale, unit = _unit_scale(declared, pos, f"{path} (units)")
    return MarkerSet(order, pos * scale, float(rate_hz), source=str(path), units_read=unit)


def write_csv(ms: MarkerSet, path: str | pathlib.Path, units: str = "m") -> None:
    """Write a MarkerSet as the CSV ``read_csv`` reads (time column, X/Y/Z per marker)."""
    s = 1.0 / UNIT_SCALE[units]
    cols = ["time"] + [f"{n}_{a} [{units}]" for n in ms.names for a in "XYZ"]
    arr = np.concatenate([ms.time_s[:, None], ms.positions.reshape(ms.n_frames, -1) * s], axis=1)
    rows = (",".join("" if not np.isfinite(v) else f"{v:.6g}" for v in r) for r in arr)
    write_lines(path, itertools.chain([",".join(cols)], rows))


def write_trc(ms: MarkerSet, path: str | pathlib.Path, units: str = "mm") -> None:
    """Write a MarkerSet as an OpenSim TRC file."""
    s = 1.0 / UNIT_SCALE[units]
    path = pathlib.Path(path)
    n, m = ms.n_frames, len(ms.names)
    out = [f"PathFileType\t4\t(X/Y/Z)\t{path.name}",
           "DataRate\tCameraRate\tNumFrames\tNumMarkers\tUnits\tOrigDataRate\tOrigDataStartFrame\tOrigNumFrames",
           f"{ms.rate_hz:g}\t{ms.rate_hz:g}\t{n}\t{m}\t{units}\t{ms.rate_hz:g}\t1\t{n}",
           "Frame#\tTime\t" + "\t".join(f"{nm}\t\t" for nm in ms.names),
           "\t\t" + "\t".join(f"X{i + 1}\tY{i + 1}\tZ{i + 1}" for i in range(m)), ""]
    for i in range(n):
        vals = ms.positions[i].reshape(-1) * s
        out.append(f"{i + 1}\t{i / ms.rate_hz:.5f}\t" + "\t".join("" if not np.isfinite(v) else f"{v:.5f}" for v in vals))
    write_text(path, "\n".join(out) + "\n")
