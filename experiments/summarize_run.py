"""Summarise a training run folder: time to the stopping rule, throughput, and the return curve's milestones.

    .venv/bin/python experiments/summarize_run.py RUN_DIR [--out FILE] [--device NAME]

Reads RUN_DIR/metrics.jsonl and RUN_DIR/config.json (as written by ``gait-mjx train``) and writes JSON:

* ``wall_s``: wall time of the run's epochs, the first epoch's compilation included (``wall_s`` of the last
  record); ``first_epoch_s``: the first logged record's wall time (mostly compilation);
* ``env_steps_per_s`` / ``updates_per_s``: over all epochs after the first (compilation excluded);
* ``stopped_by_rule``: whether the last record's mean return over the last ``episode_window`` episodes
  (``max(ddpg.return_window, ddpg.num_envs)``; runs logged before that rule averaged ``return_window``) is
  above ``run.stop_return``, and ``time_to_stop_rule_s`` (wall) if so;
* ``milestones``: for each return level, the first record whose mean return exceeds it (wall s, env steps).
"""

from __future__ import annotations

import argparse
import json
import math
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

LEVELS = (-50.0, 0.0, 50.0, 100.0, 150.0, 200.0, 250.0, 300.0)


def load_records(run_dir: pathlib.Path) -> list[dict]:
    from gait_mjx.training.logging import read_records

    path = run_dir / "metrics.jsonl"
    rows = read_records(run_dir)
    rows = [r for r in rows if "env_steps" in r and "wall_s" in r]
    if not rows:
        raise ValueError(f"{path}: no records with env_steps and wall_s")
    return rows


def _finite(x) -> bool:
    return isinstance(x, (int, float)) and math.isfinite(x)


def summarize_run(run_dir: pathlib.Path) -> dict:
    rows = load_records(run_dir)
    from gait_mjx.config import load_config
    from gait_mjx.training.config import TrainConfig

    cfg = load_config(TrainConfig, run_dir / "config.json")
    d, stop = cfg.ddpg, cfg.run.stop_return
    first, last = rows[0], rows[-1]
    later = rows[1:]
    steps = last["env_steps"] - first["env_steps"]
    secs = last["wall_s"] - first["wall_s"]
    upd = last.get("updates", 0) - first.get("updates", 0)
    milestones = {}
    for level in LEVELS:
        hit = next((r for r in rows if _finite(r.get("episode_return")) and r["episode_return"] > level), None)
        milestones[f"{level:g}"] = None if hit is None else {"wall_s": hit["wall_s"], "env_steps": hit["env_steps"],
                                                             "episodes": hit.get("episodes")}
    ret = last.get("episode_return")
    window = d.episode_window
    by_rule = stop is not None and _finite(ret) and ret > stop and (last.get("episodes") or 0) >= window
    best = max((r for r in rows if _finite(r.get("episode_return"))), key=lambda r: r["episode_return"], default=None)
    return {
        "run_dir": str(run_dir), "config": cfg.name, "num_envs": d.num_envs,
        "batch_size": d.batch_size, "updates_per_step": d.updates_per_step,
        "stop_return": stop, "return_window": d.return_window, "episode_window": window,
        "epochs": last["epoch"], "env_steps": last["env_steps"], "updates": last.get("updates"),
        "episodes": last.get("episodes"), "wall_s": last["wall_s"], "first_epoch_s": first["wall_s"],
        "env_steps_per_s": steps / secs if later and secs > 0 else None,
        "updates_per_s": upd / secs if later and secs > 0 else None,
        "stopped_by_rule": bool(by_rule), "time_to_stop_rule_s": last["wall_s"] if by_rule else None,
        "final": {k: last.get(k) for k in ("episode_return", "episode_length", "episode_tracking", "tracking",
                                           "action_abs_mean", "critic_loss", "q_mean")},
        "best_episode_return": None if best is None else {"value": best["episode_return"], "wall_s": best["wall_s"],
                                                          "env_steps": best["env_steps"]},
        "milestones": milestones,
    }


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("run_dir")
    ap.add_argument("--out", default=None, help="JSON file (default: print only)")
    ap.add_argument("--device", default=None, help="device the run used (recorded in the JSON)")
    a = ap.parse_args(argv)
    res = summarize_run(pathlib.Path(a.run_dir))
    if a.device:
        res["device"] = a.device
    text = json.dumps(res, indent=2)
    print(text)
    if a.out:
        out = pathlib.Path(a.out)
        out.parent.mkdir(parents=True, exist_ok=True)
        out.write_text(text)
        print(f"-> {out}", file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
