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


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = args.func(args)
    except (ValueError, OSError) as e:
        if os.environ.get("GAIT_MJX_DEBUG"):
            raise
        print(f"gait-mjx {args.command}: error: {e}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"gait-mjx {args.command}: interrupted", file=sys.stderr)
        return 130
    return int(rc or 0)


if __name__ == "__main__":
    sys.exit(main())
