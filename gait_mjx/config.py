"""Configs are frozen, nested ``dataclasses`` built by factories; this module overrides and saves them.

    cfg = some_factory()
    cfg = apply_overrides(cfg, ["ddpg.batch_size=256", "env.reward.p_pd=2.5"])
    save_config(cfg, run_dir / "config.json");  cfg2 = load_config(type(cfg), run_dir / "config.json")

Overrides are ``dotted.key=value``; the value is parsed for the field's declared type (bool, int, float,
str, tuples of those as ``a,b,c``, ``None`` for Optional fields). An unknown key or a value of the wrong
type raises ``ConfigError`` naming the key, the expected type and the valid keys.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import types
import typing
from typing import Any, Callable, Mapping, Sequence, TypeVar

T = TypeVar("T")


class ConfigError(ValueError):
    """A config key or value that cannot be used."""


def _field_types(cls: type) -> dict[str, Any]:
    return typing.get_type_hints(cls)


def _is_dataclass_type(tp: Any) -> bool:
    return isinstance(tp, type) and dataclasses.is_dataclass(tp)


def _parse_scalar(text: str, tp: Any, key: str) -> Any:
    origin = typing.get_origin(tp)
    args = typing.get_args(tp)
    if origin in (typing.Union, types.UnionType):
        if text.lower() in ("none", "null") and type(None) in args:
            return None
        errors = []
        for a in args:
            if a is type(None):
                continue
            try:
                return _parse_scalar(text, a, key)
            except ConfigError as e:
                errors.append(str(e))
        raise ConfigError(f"config key '{key}': cannot read {text!r} as {tp}")
    if origin is typing.Literal:
        for a in args:
            if str(a) == text:
                return a
        raise ConfigError(f"config key '{key}': {text!r} is not one of {list(args)}")
    if origin in (tuple, list):
        inner = args[0] if args else str
        parts = [p for p in text.split(",") if p.strip() != ""]
        vals = tuple(_parse_scalar(p.strip(), inner, key) for p in parts)
        return vals if origin is tuple else list(vals)
    if tp is bool:
        low = text.lower()
        if low in ("1", "true", "yes", "on"):
            return True
        if low in ("0", "false", "no", "off"):
            return False
        raise ConfigError(f"config key '{key}': expected a bool (true/false), got {text!r}")
    if tp is int:
        try:
            f = float(text)
        except ValueError:
            raise ConfigError(f"config key '{key}': expected an int, got {text!r}") from None
        if not f.is_integer():
            raise ConfigError(f"config key '{key}': expected an int, got {text!r}")
        return int(f)
    if tp is float:
        try:
            return float(text)
        except ValueError:
            raise ConfigError(f"config key '{key}': expected a float, got {text!r}") from None
    if tp is str:
        return text
    raise ConfigError(f"config key '{key}': fields of type {tp} cannot be set from the command line")


@dataclasses.dataclass(frozen=True)
class Range:
    """An interval of allowed values: ``Range(lo=0, lo_open=True)`` is ``> 0``."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def __contains__(self, v: float) -> bool:
        above = v > self.lo if self.lo_open else v >= self.lo
        below = v < self.hi if self.hi_open else v <= self.hi
        return above and below

    def __str__(self) -> str:
        lo = None if self.lo == -math.inf else (">" if self.lo_open else ">=") + f" {self.lo:g}"
        hi = None if self.hi == math.inf else ("<" if self.hi_open else "<=") + f" {self.hi:g}"
        return " and ".join(x for x in (lo, hi) if x) or "finite"


POSITIVE = Range(0.0, lo_open=True)
NON_NEGATIVE = Range(0.0)
AT_LEAST_ONE = Range(1.0)
FRACTION = Range(0.0, 1.0)


def between(lo: float, hi: float, lo_open: bool = False, hi_open: bool = False) -> Range:
    return Range(float(lo), float(hi), lo_open, hi_open)


def _numbers(v: Any) -> list[float] | None:
    """The numbers of a config value (a number, or a tuple/list of them), None if it holds none."""
    if isinstance(v, bool) or v is None or isinstance(v, str):
        return None
    if isinstance(v, (int, float)):
        return [v]
    if isinstance(v, (tuple, list)) and v and all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
        return list(v)
    return None


def check_numbers(cfg: Any, where: str = "", ranges: Mapping[str, Range] | None = None, error: type[Exception] = ConfigError,
                  recurse: bool = False, label: Callable[[str], str] | None = None) -> None:
    """Every number of dataclass ``cfg`` (fields holding a number or a tuple of numbers) must be finite, and
    in ``ranges[field]`` where given; else ``error("<where>.<field> = <value>: expected ...")``.

    Fields are found generically, so a new numeric field is checked for finiteness without touching this;
    its range is one more entry of ``ranges``. A name in ``ranges`` that is not a field raises TypeError (a
    stale table). ``recurse``: also check (finiteness only) nested dataclass fields. ``label(key)`` renders
    the key in the message (e.g. the command-line flag it comes from)."""
    ranges = dict(ranges or {})
    names = {f.name for f in dataclasses.fields(cfg)}
    stale = sorted(set(ranges) - names)
    if stale:
        raise TypeError(f"check_numbers: {type(cfg).__name__} has no fields {stale}")
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        key = f"{where}.{f.name}" if where else f.name
        shown = label(key) if label else key
        if dataclasses.is_dataclass(v):
            if recurse:
                check_numbers(v, key, None, error, True, label)
            continue
        nums = _numbers(v)
        if nums is None:
            continue
        for x in nums:
            if not math.isfinite(x):
                raise error(f"{shown} = {v!r}: expected a finite number" + (f" {ranges[f.name]}" if f.name in ranges else ""))
            if f.name in ranges and x not in ranges[f.name]:
                raise error(f"{shown} = {v!r}: expected {ranges[f.name]}" + (" for each entry" if len(nums) > 1 or isinstance(v, tuple) else ""))


def check_tree(cfg: Any, where: str = "", error: type[Exception] = ConfigError,
               extra: Mapping[str, Range] | None = None) -> None:
    """:func:`check_numbers` over a nested config: every number finite, and in the ``RANGES`` table that a
    config class declares (a class attribute ``RANGES = {"field": Range, "sub.field": Range}``; dotted keys
    reach into nested configs whose class, e.g. from another package, has no table of its own).

    The one place configs get their ranges: a new numeric field is checked for finiteness at once, and
    gets its range by one entry in its class's ``RANGES``."""
    ranges = {**(getattr(type(cfg), "RANGES", None) or {}), **(extra or {})}
    own = {k: r for k, r in ranges.items() if "." not in k}
    nested: dict[str, dict[str, Range]] = {}
    for k, r in ranges.items():
        if "." in k:
            head, rest = k.split(".", 1)
            nested.setdefault(head, {})[rest] = r
    check_numbers(cfg, where, own, error)
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        if dataclasses.is_dataclass(v):
            check_tree(v, f"{where}.{f.name}" if where else f.name, error, nested.pop(f.name, None))
    if nested:
        raise TypeError(f"check_tree: {type(cfg).__name__} has no nested configs {sorted(nested)}")


def keys(cfg: Any, prefix: str = "") -> list[str]:
    """All dotted leaf keys of a config."""
    out = []
    for f in dataclasses.fields(cfg):
        v = getattr(cfg, f.name)
        name = f"{prefix}{f.name}"
        if dataclasses.is_dataclass(v):
            out.extend(keys(v, name + "."))
        else:
            out.append(name)
    return out


def _set(cfg: Any, path: list[str], text: str, full_key: str) -> Any:
    names = {f.name for f in dataclasses.fields(cfg)}
    head = path[0]
    if head not in names:
        raise ConfigError(
            f"unknown config key '{full_key}': '{head}' is not a field of {type(cfg).__name__} "
            f"(valid keys: {', '.join(keys(cfg))})"
        )
    current = getattr(cfg, head)
    if len(path) > 1:
        if not dataclasses.is_dataclass(current):
            raise ConfigError(f"unknown config key '{full_key}': '{head}' is a value, not a group")
        return dataclasses.replace(cfg, **{head: _set(current, path[1:], text, full_key)})
    if dataclasses.is_dataclass(current):
        raise ConfigError(f"config key '{full_key}' is a group; set one of its fields: {', '.join(keys(current, full_key + '.'))}")
    tp = _field_types(type(cfg))[head]
    return dataclasses.replace(cfg, **{head: _parse_scalar(text, tp, full_key)})


def apply_overrides(cfg: T, overrides: Sequence[str]) -> T:
    """Return ``cfg`` with each ``dotted.key=value`` of ``overrides`` applied."""
    for item in overrides:
        if "=" not in item:
            raise ConfigError(f"override {item!r} must look like key=value (e.g. ddpg.batch_size=256)")
        key, text = item.split("=", 1)
        key = key.strip()
        cfg = _set(cfg, key.split("."), text.strip(), key)
    return cfg


def to_dict(cfg: Any) -> dict[str, Any]:
    """A JSON-able dict of a (nested) dataclass config."""
    return json.loads(json.dumps(dataclasses.asdict(cfg)))


def from_dict(cls: type[T], d: dict[str, Any], where: str = "config") -> T:
    """Rebuild a config of type ``cls`` from ``to_dict`` output; unknown keys raise ConfigError. A class with
    an ``upgrade_dict(d) -> d`` static method first rewrites what older files hold (retired keys)."""
    upgrade = getattr(cls, "upgrade_dict", None)
    if upgrade is not None:
        d = upgrade(d)
    hints = _field_types(cls)
    kwargs = {}
    names = {f.name for f in dataclasses.fields(cls)}
    extra = set(d) - names
    if extra:
        raise ConfigError(f"{where}: unknown keys {sorted(extra)} for {cls.__name__}")
    for f in dataclasses.fields(cls):
        if f.name not in d:
            continue
        tp = hints[f.name]
        v = d[f.name]
        if _is_dataclass_type(tp):
            kwargs[f.name] = from_dict(tp, v, f"{where}.{f.name}")
        elif typing.get_origin(tp) is tuple and isinstance(v, list):
            kwargs[f.name] = tuple(v)
        else:
            kwargs[f.name] = v
    return cls(**kwargs)


def save_config(cfg: Any, path: str | pathlib.Path) -> None:
    from gait_mjx.io_atomic import write_text

    try:
        text = json.dumps(to_dict(cfg), indent=2, sort_keys=True, allow_nan=False)
    except ValueError as e:  # NaN/inf: JSON has no such numbers and the run could never be resumed
        raise ConfigError(f"{path}: config holds a non-finite number ({e}); not written") from None
    write_text(path, text)


def load_config(cls: type[T], path: str | pathlib.Path) -> T:
    path = pathlib.Path(path)
    try:
        d = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise ConfigError(f"{path}: cannot read config: {e}") from e
    return from_dict(cls, d, where=str(path))
