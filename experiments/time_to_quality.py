"""Time to quality of a training run, read from its in-training quality log (not guessed from the return).

    .venv/bin/python experiments/time_to_quality.py RUN_DIR [--out FILE] [--device NAME] [--hip 0.028] [--knee 0.035]

RUN_DIR is a ``gait-mjx train`` run folder trained with ``run.eval_every_epochs > 0`` (the gpu config does),
so that its ``metrics.jsonl`` holds ``quality/hip_rmse_rad``, ``quality/knee_rmse_rad`` and ``quality/falls``:
the per-cycle RMSE that ``gait-mjx eval`` computes for the nominal mass (gait_mjx/training/quality.py).
Writes ``experiments/results/time_to_quality_<device>.json`` (or ``--out``):

* ``time_to_quality_s``: the first time at which hip <= --hip, knee <= --knee and no walker fell, counted from
  the start of ``gait-mjx train`` (compilation included): the record's ``quality/wall_s`` (the loop's wall
  time when that evaluation finished; evaluations included) + ``setup_s`` (the invocation's time before the
  loop: building the env and trainer, init). ``null`` if never reached. For a resumed run ``wall_s``
  continues the earlier invocations' and ``setup_s`` is the last one's.
* ``device`` (as the run logged it, or --device), ``config_name``, ``config`` (the flat TrainConfig),
  ``quality_reached`` (the reaching record, or ``best`` = the lowest hip + knee without a fall),
  ``pd`` (plain PD's quality, logged at the start), ``curve`` (every quality record), and for runs of several
  independent trainings (sweeps) ``members``: the same per training.
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from gait_mjx.training.logging import json_safe, read_records  # noqa: E402

load_quality_records = read_records  # the run's metrics.jsonl records

TARGET = {"hip_rmse_rad": 0.028, "knee_rmse_rad": 0.035}  # the method's (METHOD.md)


def _num(x) -> float:
    return float(x) if isinstance(x, (int, float)) and not isinstance(x, bool) and x is not None else math.nan


def _ok(hip: float, knee: float, falls: float, hip_max: float, knee_max: float) -> bool:
    return math.isfinite(hip) and math.isfinite(knee) and hip <= hip_max and knee <= knee_max and falls == 0


def curve_of(rows: list[dict], member: int | None = None) -> list[dict]:
    """Quality records -> [{time_s, wall_s, env_steps, epoch, hip, knee, falls}] (member: per_training index)."""
    out = []
    for r in rows:
        if "quality/hip_rmse_rad" not in r:
            continue
        src = r
        if member is not None:
            per = r.get("per_training") or {}
            if "quality/hip_rmse_rad" not in per:
                continue
            src = {k: per[k][member] for k in ("quality/hip_rmse_rad", "quality/knee_rmse_rad", "quality/falls") if k in per}
        wall = _num(r.get("quality/wall_s", r.get("wall_s")))
        setup = _num(r.get("setup_s", 0.0))
        out.append({
            "time_s": wall + (setup if math.isfinite(setup) else 0.0),
            "wall_s": wall,
            "env_steps": r.get("env_steps"),
            "epoch": r.get("epoch"),
            "hip_rmse_rad": _num(src.get("quality/hip_rmse_rad")),
            "knee_rmse_rad": _num(src.get("quality/knee_rmse_rad")),
            "falls": _num(src.get("quality/falls")),
        })
    return out


def first_reached(curve: list[dict], hip_max: float, knee_max: float) -> dict | None:
    for c in curve:
        if _ok(c["hip_rmse_rad"], c["knee_rmse_rad"], c["falls"], hip_max, knee_max):
            return c
    return None


def best(curve: list[dict]) -> dict | None:
    ok = [c for c in curve if c["falls"] == 0 and math.isfinite(c["hip_rmse_rad"] + c["knee_rmse_rad"])]
    return min(ok, key=lambda c: c["hip_rmse_rad"] + c["knee_rmse_rad"]) if ok else None


def time_to_quality(run_dir: pathlib.Path, hip_max: float = TARGET["hip_rmse_rad"], knee_max: float = TARGET["knee_rmse_rad"],
                    device: str | None = None) -> dict:
    rows = load_quality_records(run_dir)
    curve = curve_of(rows)
    if not curve:
        raise ValueError(f"{run_dir / 'metrics.jsonl'}: no quality/* records; train with --set run.eval_every_epochs=N "
                         "(the gpu config logs them)")
    cfg_path = run_dir / "config.json"
    config = json.loads(cfg_path.read_text()) if cfg_path.is_file() else None
    dev = device or next((r["device"] for r in rows if isinstance(r.get("device"), str)), None)
    pd_row = next((r for r in rows if "quality_pd/hip_rmse_rad" in r), None)
    hit = first_reached(curve, hip_max, knee_max)
    doc = {
        "run_dir": str(run_dir),
        "device": dev,
        "config_name": (config or {}).get("name"),
        "target": {"hip_rmse_rad": hip_max, "knee_rmse_rad": knee_max, "falls": 0},
        "time_to_quality_s": None if hit is None else hit["time_s"],
        "reached": hit is not None,
        "quality_reached": hit,
        "best": best(curve),
        "pd": None if pd_row is None else {k.split("/", 1)[1]: v for k, v in pd_row.items() if k.startswith("quality_pd/")},
        "last": curve[-1],
        "curve": curve,
        "config": config,
    }
    n_members = max((len((r.get("per_training") or {}).get("quality/hip_rmse_rad", [])) for r in rows), default=0)
    if n_members > 1:
        members = []
        for m in range(n_members):
            c = curve_of(rows, m)
            h = first_reached(c, hip_max, knee_max)
            members.append({"member": m, "time_to_quality_s": None if h is None else h["time_s"], "quality_reached": h,
                            "best": best(c), "curve": c})
        doc["members"] = members
    return json_safe(doc)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("run_dir", type=pathlib.Path)
    ap.add_argument("--out", help="output JSON (default experiments/results/time_to_quality_<device>.json)")
    ap.add_argument("--device", help="device name (default: as the run logged it)")
    ap.add_argument("--hip", type=float, default=TARGET["hip_rmse_rad"], help="hip RMSE target, rad")
    ap.add_argument("--knee", type=float, default=TARGET["knee_rmse_rad"], help="knee RMSE target, rad")
    a = ap.parse_args(argv)
    try:
        doc = time_to_quality(a.run_dir, a.hip, a.knee, a.device)
    except (OSError, ValueError) as e:
        print(f"time_to_quality: {e}", file=sys.stderr)
        return 2
    from experiments._common import write_results

    write_results(doc, a.out, "time_to_quality", doc["device"] or "unknown")
    t = doc["time_to_quality_s"]
    print(f"time to quality: {'not reached' if t is None else f'{t:.1f} s'} (device {doc['device']}, last hip "
          f"{doc['last']['hip_rmse_rad']}, knee {doc['last']['knee_rmse_rad']}, falls {doc['last']['falls']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
