"""Vmapped hyper-parameter sweeps: ``gait-mjx train --sweep KEY=V1,V2,... [--sweep ...] [--seeds N]``.

    plan = plan_sweep(cfg, ["ddpg.critic_lr=1e-3,3e-3", "ddpg.batch_size=256,512"], seeds=2)
    # 2 programs (batch_size changes shapes: run one after the other), each 2 x 2 vmapped trainings

Keys of ``SWEEPABLE`` (scalars that change no shape: learning rates, tau, discount, reward scale, the
exploration and target-smoothing noise) become traced per-training values of one program: every
combination of their values x seeds is a training on a leading axis, as ``--per-subject`` lays subjects
out (``DDPGTrainer(hparams=...)``). Any other key (network sizes, walker counts, batch size, env keys)
makes separate programs, run one after the other in one command. Seeds are ``ddpg.seed + 0..N-1``: member
``(values, seed s)`` starts as a single run with ``--set ddpg.seed=s`` and those values would.

Each program is a run folder ``RUN_DIR/program_<i>/`` (config.json, reference.json, metrics.jsonl with
``per_training`` lists, TensorBoard, checkpoints) trained by the usual loop with the in-training quality
check (``run.eval_every_epochs``; each member is evaluated on all subjects). The sweep writes
``RUN_DIR/sweep.json`` and ``sweep.md`` (one row per member: its values, seed, quality reached, time to
the quality target, final return, final torque-rate RMS, how many subjects are smoother than plain PD and, with
``run.eval_mass_scales``, the worst RMSE change at +-5 % link mass)
and ``sweep_quality.png`` (hip and knee RMSE of every member against wall time), atomically, after every program:
a sweep cut off midway (a device call's time limit, a kill) keeps the tables of the programs it finished, and
``sweep.json``'s ``programs_planned`` / ``complete`` say what is missing. Everything is checked before anything
compiles or is written: keys, values, empty lists, and that each program's training state fits the device's memory.

On several devices (``--devices N``, default all) each program's trainings are spread over groups of
devices and each training's walkers and replay buffer over the devices of its group
(``gait_mjx.training.devices.plan_mesh``): 4 members on 8 devices train 2 devices each; the memory check
is per device.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import pathlib
import time
from typing import Any, Sequence

from gait_mjx.config import ConfigError, apply_overrides, to_dict

TRACED_KEYS = {f"ddpg.{k}": k for k in ("actor_lr", "critic_lr", "discount", "tau", "reward_scale", "policy_noise",
                                          "noise_clip", "noise.sigma")}
MEMORY_HEADROOM = 1.5  # a program's state must fit this many times into the device's memory (temporaries)


class SweepError(ConfigError):
    """A sweep that cannot run as asked; the message names the --sweep item or key."""


@dataclasses.dataclass(frozen=True)
class Member:
    index: int  # within its program (the training axis)
    values: dict[str, Any]  # every swept key -> this member's value
    seed: int


@dataclasses.dataclass(frozen=True)
class Program:
    index: int
    overrides: tuple[str, ...]  # the shape-changing keys' values for this program
    config: Any  # TrainConfig of this program (the traced keys at their base values)
    hparams: dict[str, list[float]]  # trainer name -> one value per member
    members: tuple[Member, ...]


@dataclasses.dataclass(frozen=True)
class SweepPlan:
    keys: tuple[str, ...]
    programs: tuple[Program, ...]
    seeds: tuple[int, ...]


def parse_sweep_item(item: str) -> tuple[str, list[str]]:
    if "=" not in item:
        raise SweepError(f"--sweep {item!r}: expected KEY=V1,V2,... (e.g. ddpg.critic_lr=1e-3,3e-3)")
    key, text = item.split("=", 1)
    key = key.strip()
    values = [v.strip() for v in text.split(",")]
    if not key:
        raise SweepError(f"--sweep {item!r}: no key before '='")
    if not text.strip() or any(v == "" for v in values):
        raise SweepError(f"--sweep {key}: an empty value in {text!r}; give V1,V2,... (at least one value)")
    return key, values


def plan_sweep(cfg, items: Sequence[str], seeds: int | None = None) -> SweepPlan:
    """Check every --sweep item against ``cfg`` (each value parsed as that key's type) and lay out programs
    and members. Raises SweepError / ConfigError (one line, naming the key) on bad input."""
    from gait_mjx.training.quality import check_quality_config

    n_seeds = 1 if seeds is None else int(seeds)
    if n_seeds < 1:
        raise SweepError(f"--seeds must be >= 1, got {seeds}")
    parsed: dict[str, list[Any]] = {}
    texts: dict[str, list[str]] = {}
    for item in items:
        key, values = parse_sweep_item(item)
        if key in parsed:
            raise SweepError(f"--sweep {key}: given twice; list all its values in one --sweep {key}=V1,V2,...")
        if key == "ddpg.seed":
            raise SweepError("--sweep ddpg.seed: use --seeds N (seeds ddpg.seed + 0..N-1 in one program)")
        if key in ("run.per_subject", "run.subjects"):
            raise SweepError(f"--sweep {key}: sweeps train every member on the run's subjects; sweep --per-subject runs apart")
        vals = []
        for v in values:
            c = apply_overrides(cfg, [f"{key}={v}"])  # ConfigError naming the key for an unknown key or a bad value
            vals.append(_get(c, key))
        parsed[key], texts[key] = vals, values
    if cfg.run.per_subject:
        raise SweepError("--sweep with --per-subject: not supported (each member is one shared training of all subjects)")
    traced = [k for k in parsed if k in TRACED_KEYS]
    shaped = [k for k in parsed if k not in TRACED_KEYS]
    seed_list = tuple(int(cfg.ddpg.seed) + i for i in range(n_seeds))
    programs = []
    for pi, combo in enumerate(itertools.product(*[range(len(parsed[k])) for k in shaped])):
        overrides = tuple(f"{k}={texts[k][i]}" for k, i in zip(shaped, combo))
        pcfg = apply_overrides(cfg, list(overrides)).validate()
        check_quality_config(pcfg.run)
        members, hp = [], {TRACED_KEYS[k]: [] for k in traced}
        for tcombo in itertools.product(*[range(len(parsed[k])) for k in traced]):
            for s in seed_list:
                vals = {k: parsed[k][i] for k, i in zip(shaped, combo)}
                vals.update({k: parsed[k][i] for k, i in zip(traced, tcombo)})
                for k, i in zip(traced, tcombo):
                    hp[TRACED_KEYS[k]].append(float(parsed[k][i]))
                    apply_overrides(pcfg, [f"{k}={texts[k][i]}"]).validate()  # each member's config is valid
                members.append(Member(len(members), vals, s))
        programs.append(Program(pi, overrides, pcfg, hp, tuple(members)))
    return SweepPlan(tuple(parsed), tuple(programs), seed_list)


def _get(cfg, key: str):
    obj = cfg
    for part in key.split("."):
        obj = getattr(obj, part)
    return obj


def device_memory_bytes() -> int | None:
    """The first device's memory limit (GPU: XLA's bytes_limit; CPU: physical memory), or None if unknown."""
    import jax

    dev = jax.devices()[0]
    try:
        stats = dev.memory_stats() or {}
        if stats.get("bytes_limit"):
            return int(stats["bytes_limit"])
    except Exception:  # CPU devices have no memory_stats
        pass
    try:
        import os

        return int(os.sysconf("SC_PAGE_SIZE") * os.sysconf("SC_PHYS_PAGES"))
    except (ValueError, OSError, AttributeError):
        return None


def state_bytes(trainer) -> int:
    """The bytes of a program's TrainingState one device holds (all of it on one device; its shards on a mesh)."""
    from gait_mjx.agents.ddpg.sharding import per_device_bytes

    return per_device_bytes(trainer.abstract_state())


def check_fits(trainers: Sequence, limit: int | None) -> list[int]:
    """Each program's TrainingState bytes per device; SweepError if one does not fit ``limit`` / MEMORY_HEADROOM."""
    sizes = [state_bytes(t) for t in trainers]
    if limit is not None:
        for i, (t, b) in enumerate(zip(trainers, sizes)):
            if b * MEMORY_HEADROOM > limit:
                raise SweepError(
                    f"--sweep: program {i} ({t.num_trainings} trainings) needs {b / 2**30:.2f} GiB of training state per device "
                    f"(x{MEMORY_HEADROOM} headroom) but the device has {limit / 2**30:.2f} GiB; sweep fewer values or "
                    f"seeds per program, or a smaller ddpg.buffer_size")
    return sizes


# --------------------------------------------------------------------------------------------------
# results


def member_value(record: dict, key: str, member: int, members: int) -> float:
    """Member ``member``'s value of ``key`` in a metrics.jsonl ``record`` of a program of ``members`` trainings: its
    entry of the record's ``per_training`` list where there is one, else the record's own (one training, or a key
    logged once for all); NaN where the record lacks it."""
    per = record.get("per_training") or {}
    v = per[key][member] if (members > 1 and key in per) else record.get(key)
    return math.nan if v is None else float(v)


def member_rows(plan: SweepPlan, program_dirs: Sequence[pathlib.Path], target=(0.028, 0.035)) -> list[dict]:
    """One row per member from each program's metrics.jsonl: values, seed, final and best quality, time to
    the quality target (``quality/wall_s + setup_s`` of the first evaluation that reached it) and the curve."""
    from gait_mjx.training.logging import read_records

    rows = []
    for prog, d in zip(plan.programs, program_dirs):  # the first len(program_dirs) programs: those trained so far
        recs = read_records(d) if (pathlib.Path(d) / "metrics.jsonl").is_file() else []
        T = len(prog.members)
        for m in prog.members:
            curve = []
            for r in recs:
                if "quality/hip_rmse_rad" not in r:
                    continue
                def val(k):
                    return member_value(r, k, m.index, T)

                curve.append({"time_s": float(r.get("quality/wall_s", r.get("wall_s", math.nan))) + float(r.get("setup_s", 0.0)),
                              "env_steps": r.get("env_steps"), "hip_rmse_rad": val("quality/hip_rmse_rad"),
                              "knee_rmse_rad": val("quality/knee_rmse_rad"), "falls": val("quality/falls"),
                              "torque_rate_rms": val("quality/torque_rate_rms"),
                              "smoother_than_pd": val("quality/smoother_than_pd"), "walkers": val("quality/walkers"),
                              "mass_worst_hip_pct": val("quality/mass_worst_hip_pct"),
                              "mass_worst_knee_pct": val("quality/mass_worst_knee_pct"),
                              "pd_mass_worst_hip_pct": val("quality_pd/mass_worst_hip_pct")})
            last = recs[-1] if recs else {}
            ret = member_value(last, "episode_return", m.index, T)
            ret = None if math.isnan(ret) else ret
            hit = next((c for c in curve if c["falls"] == 0 and c["hip_rmse_rad"] <= target[0] and c["knee_rmse_rad"] <= target[1]), None)
            ok = [c for c in curve if c["falls"] == 0 and math.isfinite(c["hip_rmse_rad"] + c["knee_rmse_rad"])]
            best = min(ok, key=lambda c: c["hip_rmse_rad"] + c["knee_rmse_rad"]) if ok else None
            rows.append({"program": prog.index, "member": m.index, "values": m.values, "seed": m.seed,
                         "time_to_quality_s": None if hit is None else hit["time_s"],
                         "final": curve[-1] if curve else None, "best": best,
                         "final_episode_return": ret, "env_steps": last.get("env_steps"), "curve": curve})
    return rows


def _fmt(v, nd=4):
    if v is None or (isinstance(v, float) and not math.isfinite(v)):
        return "-"
    return f"{v:.{nd}f}" if isinstance(v, float) else str(v)


def _row(cells) -> str:
    return "| " + " | ".join(str(c) for c in cells) + " |"


def _smoother(point: dict) -> str:
    """'n of w' subjects below plain PD's torque rate at a quality point (runs logged before the count: '-')."""
    n, w = point.get("smoother_than_pd"), point.get("walkers")
    if n is None or w is None or not (math.isfinite(n) and math.isfinite(w)):
        return "-"
    return f"{n:g} of {w:g}"


def write_tables(run_dir: pathlib.Path, plan: SweepPlan, rows: list[dict], extra: dict) -> tuple[pathlib.Path, pathlib.Path]:
    """``sweep.json`` (``extra`` + one entry per member of ``rows``) and ``sweep.md``, each written atomically."""
    from gait_mjx.io_atomic import write_text

    def clean(x):
        if isinstance(x, float) and not math.isfinite(x):
            return None
        if isinstance(x, dict):
            return {k: clean(v) for k, v in x.items()}
        if isinstance(x, (list, tuple)):
            return [clean(v) for v in x]
        return x

    js = run_dir / "sweep.json"
    write_text(js, json.dumps(clean({"keys": list(plan.keys), "seeds": list(plan.seeds), **extra, "members": rows}), indent=2))
    lines = ["# Sweep", "", f"keys: {', '.join(plan.keys) or '(seeds only)'}; seeds {list(plan.seeds)}; "
             f"target hip <= 0.028, knee <= 0.035 rad, no fall", "",
             _row(["program", "member", *plan.keys, "seed", "hip RMSE (final)", "knee RMSE (final)", "falls",
                   "best hip / knee", "time to quality (s)", "return", "torque-rate RMS (final, N*m/s)",
                   "smoother than plain PD (final)", "+-5 % mass, worst hip / knee (final, %)"]),
             "|---" * (len(plan.keys) + 12) + "|"]  # a seeds-only sweep has no key columns
    for r in rows:
        f, b = r["final"] or {}, r["best"] or {}
        lines.append(_row([r["program"], r["member"], *(r["values"][k] for k in plan.keys), r["seed"],
                           _fmt(f.get("hip_rmse_rad")), _fmt(f.get("knee_rmse_rad")), _fmt(f.get("falls"), 0),
                           f"{_fmt(b.get('hip_rmse_rad'))} / {_fmt(b.get('knee_rmse_rad'))}",
                           _fmt(r["time_to_quality_s"], 1), _fmt(r["final_episode_return"], 1),
                           _fmt(f.get("torque_rate_rms"), 1), _smoother(f),
                           f"{_fmt(f.get('mass_worst_hip_pct'), 1)} / {_fmt(f.get('mass_worst_knee_pct'), 1)}"]))
    md = run_dir / "sweep.md"
    write_text(md, "\n".join(lines) + "\n")
    return md, js


def plot_quality(run_dir: pathlib.Path, plan: SweepPlan, rows: list[dict]) -> pathlib.Path | None:
    try:
        import matplotlib

        matplotlib.use("Agg")
        import matplotlib.pyplot as plt
    except Exception:
        return None
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharex=True)
    curves = 0
    for r in rows:
        if not r["curve"]:
            continue
        curves += 1
        label = ", ".join(f"{k.split('.')[-1]}={r['values'][k]}" for k in plan.keys) + f", seed {r['seed']}"
        t = [c["time_s"] for c in r["curve"]]
        for ax, j in zip(axes, ("hip", "knee")):
            ax.plot(t, [c[f"{j}_rmse_rad"] for c in r["curve"]], marker=".", lw=1.2, label=label)
    for ax, j, lim in zip(axes, ("hip", "knee"), (0.028, 0.035)):
        ax.axhline(lim, color="k", ls="--", lw=0.8)
        ax.set_xlabel("wall time since launch (s)")
        ax.set_ylabel(f"{j} per-cycle RMSE (rad)")
        ax.set_title(f"{j}: quality against wall time (dashed: the method's)")
    if curves:  # (a sweep without a logged check has nothing to label)
        axes[1].legend(fontsize=7)
    fig.tight_layout()
    from gait_mjx.io_atomic import atomic_path

    path = run_dir / "sweep_quality.png"
    with atomic_path(path) as tmp:
        fig.savefig(tmp, dpi=110, format="png")
    plt.close(fig)
    return path


def write_summary(run_dir: pathlib.Path, plan: SweepPlan, cfg, done: Sequence[dict], device: str) -> tuple:
    """The sweep's tables and figure for the programs trained so far (``done``: one dict per finished program, in
    plan order, with its ``dir``, ``wall_s``, ``state_bytes`` and mesh record), written after every program, so that
    a sweep cut off midway keeps what it finished; ``programs_planned`` and ``complete`` say how far it got.
    Returns (sweep.md, sweep.json, sweep_quality.png or None)."""
    rows = member_rows(plan, [pathlib.Path(d["dir"]) for d in done])
    extra = {"config_name": cfg.name, "device": device, "programs_planned": len(plan.programs),
             "complete": len(done) == len(plan.programs),
             "programs": [{"index": p.index, "overrides": list(p.overrides), "members": len(p.members), **d}
                          for p, d in zip(plan.programs, done)],
             "base_config": to_dict(cfg)}
    md, js = write_tables(run_dir, plan, rows, extra)
    return md, js, plot_quality(run_dir, plan, rows)


# --------------------------------------------------------------------------------------------------
# the command


def run_sweep(args, overrides: list[str], t_launch: float) -> int:
    """``gait-mjx train --sweep ...``: plan and check everything, then train each program in turn."""
    import jax

    from gait_mjx.training.devices import describe, is_primary, mesh_record, sync
    from gait_mjx.training.run import make_trainer
    from gait_mjx.training.run_dir import RunDir, budget_of, run_meta

    if args.resume or args.resume_if_exists:
        raise SweepError("--sweep / --seeds start new runs; --resume is not supported for sweeps")
    if args.per_subject:
        raise SweepError("--sweep with --per-subject: not supported (each member is one shared training of all subjects)")
    run_dir = RunDir.for_command(args.run_dir, args.config, prefix="sweep-").path
    primary = is_primary()  # a multi-host sweep's files are process 0's (the others may see them appear)
    if primary and run_dir.exists() and (not run_dir.is_dir() or any(run_dir.iterdir())):
        raise SweepError(f"--run-dir {run_dir} exists and is not an empty folder; choose another (nothing was overwritten)")
    cfg, subjects, ref_path = RunDir(run_dir).config_and_subjects(False, args.config, overrides, args.reference)
    plan = plan_sweep(cfg, list(args.sweep or []), args.seeds)
    devices = getattr(args, "devices", None)
    trainers = [make_trainer(p.config, subjects, hparams=p.hparams or None, num_trainings=len(p.members), devices=devices)
                for p in plan.programs]
    sizes = check_fits(trainers, device_memory_bytes())
    sync("gait-mjx train --sweep: run folder checked")
    n = sum(len(p.members) for p in plan.programs)
    print(f"gait-mjx train --sweep: {len(plan.programs)} program(s), {n} training(s) "
          f"({', '.join(str(len(p.members)) for p in plan.programs)} per program), keys {list(plan.keys) or '(seeds only)'}, "
          f"seeds {list(plan.seeds)}, backend {jax.default_backend()}, "
          f"{'; '.join(dict.fromkeys(describe(t.mesh) for t in trainers))}, run {run_dir}")
    run_dir.mkdir(parents=True, exist_ok=True)
    device = getattr(jax.devices()[0], "device_kind", "cpu")
    done = []
    for prog, trainer, size in zip(plan.programs, trainers, sizes):
        t_prog = time.monotonic()
        d = RunDir(run_dir / f"program_{prog.index}")
        d.path.mkdir(parents=True, exist_ok=not primary)
        pcfg = prog.config
        if primary:
            d.write_inputs(pcfg, subjects, ref_path)
            (d.path / "members.json").write_text(json.dumps([{"member": m.index, "values": m.values, "seed": m.seed} for m in prog.members], indent=2, default=str))
        print(f"program {prog.index}: {', '.join(prog.overrides) or 'base config'}; {len(prog.members)} vmapped trainings, "
              f"state {size / 2**20:.0f} MiB per device, {describe(trainer.mesh)}")
        res = d.train(trainer, pcfg, subjects, budget_of(pcfg, args.minutes), ts=trainer.init(seeds=[m.seed for m in prog.members]),
                      meta=run_meta(pcfg, trainer, subjects, sweep_members=len(prog.members)), progress=not args.no_progress,
                      launched=t_launch if prog.index == 0 else t_prog)
        print(f"program {prog.index}: {'finished' if res.finished else 'stopped'}: {res.reason} (epoch {res.epoch}, {res.env_steps} env steps per training)")
        done.append({"state_bytes": size, "wall_s": res.wall_s, "dir": str(d.path), **mesh_record(trainer.mesh)})
        if primary:
            md, js, fig = write_summary(run_dir, plan, cfg, done, device)
            print(f"sweep: wrote {md}, {js}" + (f", {fig}" if fig else "") + f" ({len(done)} of {len(plan.programs)} programs)")
    return 0
