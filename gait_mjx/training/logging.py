"""What a person watching a run sees: a tqdm bar, ``metrics.jsonl`` and TensorBoard events in the run folder."""

from __future__ import annotations

import json
import math
import pathlib
from typing import Any

import numpy as np

from gait_mjx.io_atomic import json_safe  # noqa: F401  (this module's writer; experiments import it from here)


def _scalar(v) -> float | None:
    a = np.asarray(v, dtype=np.float64)
    if a.size == 0:
        return None
    m = float(np.nanmean(a)) if np.any(np.isfinite(a)) else float("nan")
    return m


def summarize(metrics: dict[str, Any]) -> tuple[dict[str, float], dict[str, list[float]]]:
    """(means over trainings, per-training lists where there are several trainings)."""
    means, per = {}, {}
    for k, v in metrics.items():
        a = np.asarray(v, dtype=np.float64)
        means[k] = _scalar(a)
        if a.ndim >= 1 and a.size > 1:
            per[k] = [float(x) for x in a.reshape(-1)]
    return means, per


def read_records(run_dir: pathlib.Path, torn_last_ok: bool = False) -> list[dict]:
    """The records of ``RUN_DIR/metrics.jsonl``; a missing file or a line that is not JSON is an error
    naming the file (and the line). ``torn_last_ok``: a last line cut off mid-write (a copy taken while the run
    was writing, e.g. a device call packed during training) is left out instead."""
    path = pathlib.Path(run_dir) / "metrics.jsonl"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no metrics.jsonl (is {run_dir} a gait-mjx train run folder?)")
    lines = [(i, line) for i, line in enumerate(path.read_text().splitlines(), 1) if line.strip()]
    rows = []
    for n, (i, line) in enumerate(lines):
        try:
            rows.append(json.loads(line))
        except json.JSONDecodeError as e:
            if torn_last_ok and n == len(lines) - 1:
                break
            raise ValueError(f"{path}:{i}: not a JSON record ({e})") from None
    return rows


def trim_metrics(path: pathlib.Path, last_epoch: int) -> int:
    """Drop the records of ``metrics.jsonl`` after ``last_epoch`` (and a torn last line), rewriting the file
    atomically; returns how many were dropped. A resumed run redoes those epochs: one record per epoch."""
    path = pathlib.Path(path)
    if not path.is_file():
        return 0
    keep, dropped = [], 0
    for line in path.read_text().splitlines():
        try:
            rec = json.loads(line)
        except json.JSONDecodeError:  # a line cut by a kill
            dropped += 1
            continue
        if isinstance(rec, dict) and int(rec.get("epoch", 0)) > last_epoch:
            dropped += 1
            continue
        keep.append(line)
    if dropped:
        from gait_mjx.io_atomic import write_lines

        write_lines(path, keep)
    return dropped


class RunLogger:
    def __init__(self, run_dir, total_env_steps: int = 0, initial_env_steps: int = 0, progress: bool = True,
                 resume_epoch: int | None = None):
        """``resume_epoch``: the epoch the run continues from; later records of metrics.jsonl are dropped."""
        self.run_dir = pathlib.Path(run_dir)
        if resume_epoch is not None:
            trim_metrics(self.run_dir / "metrics.jsonl", int(resume_epoch))
        self.jsonl = open(self.run_dir / "metrics.jsonl", "a")
        try:
            from tensorboardX import SummaryWriter

            # on resume, TensorBoard drops the events logged after the checkpoint (purge_step)
            purge = None if resume_epoch is None else int(initial_env_steps) + 1
            self.tb = SummaryWriter(str(self.run_dir / "tb"), purge_step=purge)
        except Exception:  # tensorboardX missing or broken: JSONL still has everything
            self.tb = None
        self.bar = None
        if progress:
            from tqdm import tqdm

            self.bar = tqdm(total=total_env_steps or None, initial=initial_env_steps, unit="step", unit_scale=True,
                            dynamic_ncols=True, desc="train")

    def log(self, record: dict[str, Any], per_training: dict[str, list[float]] | None = None) -> None:
        rec = dict(record)
        if per_training:
            rec["per_training"] = per_training
        self.jsonl.write(json.dumps(json_safe(rec)) + "\n")
        self.jsonl.flush()
        if self.tb is not None:
            step = int(record.get("env_steps", 0))
            for k, v in record.items():
                if isinstance(v, (int, float)) and math.isfinite(float(v)) and k not in ("env_steps",):
                    self.tb.add_scalar(k, float(v), step)
            self.tb.flush()

    def progress(self, env_steps_delta: int, record: dict[str, Any]) -> None:
        if self.bar is None:
            return

        def f(k, fmt):
            v = record.get(k)
            return "-" if v is None or not math.isfinite(v) else format(v, fmt)

        self.bar.set_postfix_str(
            f"return {f('episode_return', '.1f')} | len {f('episode_length', '.0f')} | "
            f"track {f('episode_tracking', '.4f')} | {f('env_steps_per_s', '.0f')} steps/s",
            refresh=False,
        )
        self.bar.update(env_steps_delta)

    def write(self, text: str) -> None:
        if self.bar is not None:
            self.bar.write(text)
        else:
            print(text)

    def close(self) -> None:
        if self.bar is not None:
            self.bar.close()
        if self.tb is not None:
            self.tb.close()
        self.jsonl.close()
