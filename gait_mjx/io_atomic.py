"""Atomic output files: every writer of the package writes a temporary file in the target's folder and
renames it over the target, so a failure midway leaves the previous file (or none), never half of one.

    write_text(path, text)                     # JSON, Markdown, CSV, TRC
    with atomic_path("fig.png") as tmp:        # for writers that want a path (matplotlib's savefig)
        fig.savefig(tmp)
    refuse_input_as_output(out, [trial, static], "--out")

The temporary name keeps the target's suffix (``.fig.png.tmp-1234-xyz.png``) so that writers that pick
a format by extension still work. ``os.replace`` is atomic on POSIX and Windows within one file system,
which a sibling temporary file guarantees.
"""

from __future__ import annotations

import contextlib
import math
import os
import pathlib
import tempfile
from typing import Any, Iterable, Iterator


class OutputPathError(ValueError):
    """An output path that must not be written (it is one of the inputs, or a folder)."""


def _same_file(a: pathlib.Path, b: pathlib.Path) -> bool:
    try:
        return a.exists() and b.exists() and os.path.samefile(a, b)
    except OSError:
        return False


def refuse_input_as_output(out: str | os.PathLike, inputs: Iterable[str | os.PathLike | None], what: str = "--out") -> None:
    """OutputPathError if ``out`` is (or resolves to) one of ``inputs`` (None entries are skipped)."""
    o = pathlib.Path(out)
    for i in inputs:
        if i is None:
            continue
        p = pathlib.Path(i)
        if o.resolve() == p.resolve() or _same_file(o, p):
            raise OutputPathError(f"{what} {o} is the input file {p}; choose another output path (nothing was written)")


@contextlib.contextmanager
def atomic_path(path: str | os.PathLike) -> Iterator[pathlib.Path]:
    """Yield a temporary path next to ``path``; on success it replaces ``path``, on error it is removed."""
    path = pathlib.Path(path)
    if path.is_dir():
        raise OutputPathError(f"{path}: is a folder; expected a file path to write")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.tmp-", suffix=path.suffix, dir=path.parent)
    os.close(fd)
    tmp = pathlib.Path(tmp)
    try:
        yield tmp
        _fsync(tmp)
        os.replace(tmp, path)
    except BaseException as e:
        with contextlib.suppress(OSError):
            tmp.unlink()
        if isinstance(e, OSError) and not e.filename:  # e.g. a full disk: name the file being written
            raise OSError(e.errno, f"{e.strerror or e} (writing it failed; the previous file, if any, is unchanged)",
                          str(path)) from e
        raise


def _fsync(path: pathlib.Path) -> None:
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def write_bytes(path: str | os.PathLike, data: bytes) -> pathlib.Path:
    """Write ``data`` to ``path`` atomically; returns the path."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)
    return pathlib.Path(path)


def write_text(path: str | os.PathLike, text: str, encoding: str = "utf-8") -> pathlib.Path:
    """Write ``text`` to ``path`` atomically; returns the path."""
    return write_bytes(path, text.encode(encoding))


def write_lines(path: str | os.PathLike, lines: Iterable[str], encoding: str = "utf-8") -> pathlib.Path:
    """Write each of ``lines`` (newline added) to ``path`` atomically, streaming (the lines may be a generator
    that fails midway: the previous file then stays)."""
    with atomic_path(path) as tmp:
        with open(tmp, "w", encoding=encoding) as f:
            for ln in lines:
                f.write(ln + "\n")
    return pathlib.Path(path)


def json_safe(x: Any) -> Any:
    """``x`` as standard JSON can hold it, through dicts, lists and tuples: non-finite floats -> None (JSON has
    no NaN), tuples -> lists, keys -> str, paths -> str, NumPy / JAX scalars -> Python numbers."""
    if isinstance(x, dict):
        return {str(k): json_safe(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [json_safe(v) for v in x]
    if isinstance(x, float):
        return x if math.isfinite(x) else None
    if isinstance(x, pathlib.Path):
        return str(x)
    if hasattr(x, "item") and callable(x.item) and getattr(x, "ndim", 1) == 0:
        return json_safe(x.item())
    return x
