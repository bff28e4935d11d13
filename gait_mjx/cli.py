"""``gait-mjx``: one command, a subcommand per concern.

Each package registers its own subcommand through ``register(subparsers)`` in its ``cli`` module, which
sets ``func`` on its parser; heavy imports (JAX, MuJoCo) happen inside ``func`` so ``--help`` is fast.
Errors that users can fix (bad files, bad keys) are ``ValueError``/``OSError`` subclasses and are
printed as one line without a traceback (``GAIT_MJX_DEBUG=1`` shows it).
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# subcommand module -> registers one or more subcommands
_MODULES = (
    "gait_mjx.data.cli",
    "gait_mjx.training.cli",
    "gait_mjx.evaluation.cli",
    "gait_mjx.dynamics.cli",
    "gait_mjx.export.cli",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="gait-mjx", description=__doc__.splitlines()[0])
    sub = parser.add_subparsers(dest="command", required=True)
    for name in _MODULES:
        try:
            mod = importlib.import_module(name)
        except ModuleNotFoundError as e:
            if e.name == name:  # that concern has no CLI yet
                continue
            raise
        mod.register(sub)
    return parser


# lines that optional backends print on stdout when they are absent (mujoco.mjx's warp backend), which
# are no business of a user of the CPU/GPU JAX backends; GAIT_MJX_DEBUG=1 keeps them
_NOISE = ("Failed to import warp:", "Failed to import mujoco_warp:")


class _DropNoise:
    """A stdout wrapper that drops whole lines starting with one of ``_NOISE``, passing everything else on
    (a partial line is held only while it could still become one of them)."""

    def __init__(self, stream):
        self.stream, self.held = stream, ""

    def write(self, text: str) -> int:
        buf = self.held + text
        self.held = ""
        lines = buf.split("\n")
        tail = lines.pop()
        out = [ln + "\n" for ln in lines if not ln.startswith(_NOISE)]
        if any(n.startswith(tail) or tail.startswith(n) for n in _NOISE) and tail:
            self.held = tail
        else:
            out.append(tail)
        self.stream.write("".join(out))
        return len(text)

    def flush(self) -> None:
        self.stream.flush()

    def close_out(self) -> None:
        if self.held and not self.held.startswith(_NOISE):
            self.stream.write(self.held)
        self.held = ""
        self.stream.flush()

    def __getattr__(self, name):
        return getattr(self.stream, name)


def describe(e: BaseException) -> str:
    """One line for a user error; an OS error names its path (``PATH: reason``)."""
    if isinstance(e, OSError) and e.filename and e.strerror:
        where = f"{e.filename} -> {e.filename2}" if e.filename2 else str(e.filename)
        return f"{where}: {e.strerror}"
    text = str(e) or type(e).__name__
    return " ".join(text.split()) if "\n" in text else text


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    out = None if os.environ.get("GAIT_MJX_DEBUG") else _DropNoise(sys.stdout)
    saved = sys.stdout
    if out is not None:
        sys.stdout = out
    try:
        rc = args.func(args)
    except (ValueError, OSError) as e:
        if os.environ.get("GAIT_MJX_DEBUG"):
            raise
        print(f"gait-mjx {args.command}: error: {describe(e)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gait-mjx {args.command}: interrupted", file=sys.stderr)
        return 130
    finally:
        if out is not None:
            out.close_out()
            sys.stdout = saved
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
