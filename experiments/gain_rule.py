"""The baseline's gain rule (``gait_mjx.evaluation.sweep.gain_rule``) on sweeps already run, without running them again.

    python experiments/gain_rule.py SWEEP_JSON [SWEEP_JSON ...] [--chatter-bound 2100] [--chatter-margin 0.1]
        [--out FILE]

Each file is a ``gait-mjx sweep`` result (``sweep.json`` or a copy under ``experiments/results/``); several files are
judged as one sweep when their base gains agree (their rows pooled). Prints the rule's table and writes the rule as
JSON (``--out``; the files it read, the bound and the margin included).
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def main(argv=None) -> int:
    from gait_mjx.evaluation import sweep as S

    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("sweeps", nargs="+", metavar="SWEEP_JSON")
    ap.add_argument("--chatter-bound", type=float, default=S.CHATTER_BOUND_NMPS)
    ap.add_argument("--chatter-margin", type=float, default=S.CHATTER_MARGIN_FRAC)
    ap.add_argument("--out", default=None, metavar="FILE")
    args = ap.parse_args(argv)
    problem = S.chatter_rule_error(args.chatter_bound, args.chatter_margin)
    if problem:
        raise SystemExit(problem)
    rows, base = [], None
    for f in args.sweeps:
        try:
            doc = json.loads(pathlib.Path(f).read_text())
            gains, part = doc["grid"]["base_gains"], doc["rows"]
        except (OSError, ValueError, KeyError, TypeError) as e:
            raise SystemExit(f"{f}: expected a gait-mjx sweep result with grid.base_gains and rows ({e})")
        if base is not None and gains != base:
            raise SystemExit(f"{f}: base gains {gains} differ from {args.sweeps[0]}'s {base}; judge them apart")
        base = gains
        rows += part
    rule = S.gain_rule({"grid": {"base_gains": base}, "rows": rows}, args.chatter_bound, chatter_margin_frac=args.chatter_margin)
    print(S.gain_rule_table(rule))
    if args.out:
        from gait_mjx.io_atomic import json_safe, write_text

        rule = {"sweeps": list(args.sweeps), **rule}
        write_text(pathlib.Path(args.out), json.dumps(json_safe(rule), indent=1, allow_nan=False))
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
