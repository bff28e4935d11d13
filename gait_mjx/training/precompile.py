"""Compile a run's device programs in the background while its feedforward is being learnt.

    pre = Precompile.start(cfg, subjects)                     # None where it cannot help
    trainer = make_trainer(cfg, subjects, compiler=pre.compile)   # the env's check and the first epoch
    probe.set_compiler(pre.compile)                           # the quality probe's first evaluation

The feedforward's ILC (MuJoCo C on the host's CPUs) must finish before the training env exists, and the
programs compiled after it would wait for it: the MJX check of the ILC's iterations, the quality probe and
the training epoch, about a minute of XLA compiles on a 2-core CPU (``experiments/setup_profile.py``). Each
takes the walkers' systems, their feedforward included, as arguments, so a *placeholder* of the run (the same
config, subjects and mass scales with a stand-in feedforward, built in a second without ILC:
``placeholder_env``) has the same programs. ``start`` lowers and compiles the placeholder's in background
threads (XLA compiles without holding the GIL) while the ILC runs.

``compile(name, lowered, key)`` is the ``compiler`` the run's own objects call when they would compile: it
waits for the background program ``name`` and hands its executable over if the run's program is the same,
else compiles the run's own. The same: its ``key`` (``gait_mjx.program_key``: the builder's static inputs
and the arguments' types) equals the background one's, and then the run does not lower its program at all
(seconds of tracing each, on the critical path: ``experiments/setup_profile.py``); or, without a key or with
another, its lowering has the same text up to how its private functions are named and shared
(``canonical_text``: the same computation, the same bits). ``handed_over``, ``by_key`` and ``compiled_here``
say which happened. Each placeholder program has its own env object
(``WalkerEnv.reset_with_sys`` swaps ``env.sys`` while it traces).

On by default where the host has more than 2 usable cores (a GPU host); off on 2, where the ILC and the
compiles share them and it was slower; ``GAIT_MJX_PRECOMPILE=1`` / ``0`` forces it (``enabled_by_env``).
"""

from __future__ import annotations

import hashlib
import re
import threading
import time
from typing import Sequence

import numpy as np

PROGRAMS = ("check", "epoch", "probe")
ENABLE_ENV = "GAIT_MJX_PRECOMPILE"  # "1" / "0": in the background or in place (a host setting, not the config's)


def enabled_by_env(environ=None, cores: int | None = None) -> bool:
    """Whether the background compiles run: ``GAIT_MJX_PRECOMPILE`` "1" yes, "0" no (anything else is a
    one-line ValueError); unset, where the host has more than 2 usable cores. On 2 cores the ILC and the
    compiles share them and it is slower: 86.7 s against 74.5 s to the first epochs of the cpu config with
    no compile cache on this 2-core CPU (docs/training.md); the programs are the same either way."""
    import os

    raw = (os.environ if environ is None else environ).get(ENABLE_ENV, "").strip()
    if raw == "":
        from gait_mjx.envs.feedforward_workers import usable_cores

        return (usable_cores() if cores is None else cores) > 2
    if raw not in ("0", "1"):
        raise ValueError(f"environment variable {ENABLE_ENV}={raw!r}: expected 0 (compile in place) or 1 (in the background)")
    return raw == "1"


def placeholder_env(cfg, subjects: Sequence):
    """The run's training env with a stand-in feedforward instead of the ILC's (built without ILC): one
    constant per subject, different for each, so that the walkers' systems are laid out as the run's are
    (``WalkerEnv.slot_sys`` keeps a leaf equal over all walkers unbatched, which would be another program)."""
    from gait_mjx.envs.walker_env import WalkerEnv
    from gait_mjx.envs.walker_model import actuated_names

    shape = (len(actuated_names(cfg.env.model)), 2 * cfg.env.control.feedforward_harmonics + 1)
    return WalkerEnv(cfg.env, list(subjects), tuple(cfg.run.mass_scales),
                     feedforward={s.subject_id: np.full(shape, float(i)) for i, s in enumerate(subjects)})


class Precompile:
    """The background compiles of one run (see the module docstring)."""

    def __init__(self, cfg, subjects: Sequence, devices: int | None = 1):
        self.timing_s: dict[str, float] = {}  # program -> seconds its background lowering + compile took
        self.errors: dict[str, str] = {}  # program -> the one-line error that stopped its background compile
        self.handed_over: list[str] = []  # programs the run took from here
        self.compiled_here: list[str] = []  # programs the run compiled itself (another text, or an error here)
        self.differences: dict[str, str] = {}  # program -> where the run's text first differed from the background one
        self._done: dict[str, tuple] = {}  # program -> (its key, lowered text, compiled executable)
        self._cfg, self._subjects, self._devices = cfg, list(subjects), devices
        self._threads: dict[str, threading.Thread] = {}
        self._t0 = time.monotonic()
        self.lower_s: dict[str, float] = {}  # program -> seconds its lowering (Python tracing) took there
        self.ready_at_s: dict[str, float] = {}  # program -> when its executable was ready (s after this object was made)
        self.waited_s: dict[str, float] = {}  # program -> seconds the run waited for it in ``compile``
        self.by_key: list[str] = []  # programs handed over by their key alone (the run did not lower its own)
        self._probe_started = threading.Event()  # set once the epoch's thread has started the probe's (or will not)
        if cfg.env.control.feedforward_check_s > 0:
            self._threads["check"] = self._thread("check", self._lower_check)
        self._threads["epoch"] = self._thread("epoch", self._lower_training)  # starts "probe" when its trainer exists

    @classmethod
    def start(cls, cfg, subjects: Sequence, devices: int | None = 1) -> "Precompile | None":
        """The background compiles of this run, started; None where nothing would wait for them (no
        feedforward to learn: the programs are compiled right away anyway), where ``enabled_by_env`` says no,
        and in a multi-host run."""
        import jax

        if cfg.env.control.feedforward_iterations <= 0 or not enabled_by_env() or jax.process_count() > 1:
            return None  # (several hosts: a placeholder trainer's placement would be collective; not there)
        return cls(cfg, subjects, devices)

    # --- the placeholders' programs ----------------------------------------------------------------------

    def _lower_check(self):
        import jax

        from gait_mjx.envs.feedforward import lower_check_keyed

        env = placeholder_env(self._cfg, self._subjects)
        twin = env.feedforward_twin()
        combos = env.feedforward_check_combinations(range(len(self._subjects)))
        start = jax.eval_shape(twin.reset_with_sys, twin.combination_sys(combos[0]), jax.random.PRNGKey(0))
        c = self._cfg.env.control
        return lower_check_keyed(env, combos, start, c.feedforward_check_s, c.feedforward_transient_s)

    def _lower_training(self):
        from gait_mjx.training.quality import make_quality_probe
        from gait_mjx.training.run import make_trainer

        try:
            trainer = make_trainer(self._cfg, self._subjects, env=placeholder_env(self._cfg, self._subjects),
                                   devices=self._devices)
            if self._cfg.run.eval_every_epochs > 0:  # the probe's program beside the epoch's, in a third thread
                abstract = trainer.abstract_state()

                def probe():
                    p = make_quality_probe(self._cfg, self._subjects, trainer)
                    return p.lower(abstract.actor_params, abstract.normalizer), p.key(abstract.actor_params, abstract.normalizer)

                self._threads["probe"] = self._thread("probe", probe)
        finally:
            self._probe_started.set()
        return trainer.lower_epoch(), trainer.epoch_key()

    def _thread(self, name: str, lower) -> threading.Thread:
        """``lower() -> (lowered, key)`` and its compile in a background thread."""
        def run():
            t = time.monotonic()
            try:
                lowered, key = lower()
                t_low = time.monotonic()
                self.lower_s[name] = round(t_low - t, 2)
                self._done[name] = (key, canonical_text(lowered), lowered.compile())
            except Exception as e:  # the run compiles this program itself then; errors says why
                self.errors[name] = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
            self.timing_s[name] = round(time.monotonic() - t, 2)
            self.ready_at_s[name] = round(time.monotonic() - self._t0, 2)

        th = threading.Thread(target=run, name=f"gait-mjx precompile {name}", daemon=True)
        th.start()
        return th

    # --- the run's side ------------------------------------------------------------------------------------

    def compile(self, name: str, lowered, key=None):
        """The executable of the run's program named ``name``: the background one once it is compiled, if it
        is the same program, else the run's own compiled here. Each background program is handed over once.

        ``lowered``: the run's ``jax.stages.Lowered``, or a function of no arguments that lowers it (called
        only when needed). The same program: the run's ``key`` (``gait_mjx.program_key``) equals the
        background one's, then the run's program is not even lowered; else (no key, or another) the run's
        lowering has the background one's text (``canonical_text``)."""
        t = time.monotonic()
        if name == "probe":
            self._probe_started.wait()  # the probe's thread is started by the epoch's
        th = self._threads.get(name)
        if th is not None:
            th.join()
        self.waited_s[name] = round(time.monotonic() - t, 2)
        done = self._done.pop(name, None)
        if done is not None and key is not None and done[0] == key:
            self.handed_over.append(name)
            self.by_key.append(name)
            return done[2]
        if callable(lowered):
            lowered = lowered()
        text = canonical_text(lowered)
        if done is not None and done[1] == text:
            self.handed_over.append(name)
            return done[2]
        self.compiled_here.append(name)
        if done is not None:
            self.differences[name] = _first_difference(done[1], text)
        return lowered.compile()

    def wait(self) -> dict[str, float]:
        """Block until every background compile is done; {program: seconds}."""
        self._probe_started.wait()
        for th in list(self._threads.values()):
            th.join()
        return dict(self.timing_s)

    def summary(self) -> str:
        """One line for the run's log: each program's background time and whether the run took it."""
        parts = []
        for k in PROGRAMS:
            if k in self.timing_s:
                how = ("handed over" + (" by key" if k in self.by_key else "") if k in self.handed_over
                       else "compiled again here" if k in self.compiled_here else "not used yet")
                when = ""
                if k in self.ready_at_s:
                    when = (f", lowered {self.lower_s.get(k, float('nan')):.1f} s, ready {self.ready_at_s[k]:.1f} s after the start"
                            + (f", waited for {self.waited_s[k]:.1f} s" if k in self.waited_s else ""))
                parts.append(f"{k} {self.timing_s[k]:.1f} s ({how}{when})")
        errs = "".join(f"; {k} failed in the background ({e})" for k, e in self.errors.items())
        errs += "".join(f"; {k} differed: {d}" for k, d in self.differences.items())
        return "compiled while the feedforward was learnt: " + ", ".join(parts) + errs


_SYMBOL = re.compile(r"@[\w.$-]+")
_FUNC = re.compile(r"^  func\.func (?:public |private )?(@[\w.$-]+)")


def canonical_text(lowered) -> str:
    """``lowered.as_text()`` as the program it is, forgetting how its private functions are named and shared.

    The same program lowered in another thread or after other tracing can name its private functions
    differently (``@dynamic_update_index_in_dim_209`` against ``_213``) and emit one helper twice where the
    other calls one copy, as the lowering's caches had been filled. So each top-level function is replaced by a
    digest of its text in which every function it calls is replaced by that function's digest (a Merkle hash,
    bottom-up); what remains is the text outside the functions and each public function's digest. Equal results
    mean equal programs (up to naming and sharing of identical functions), hence the same computation."""
    funcs: dict[str, list[str]] = {}
    outside, public, cur = [], [], None
    for line in lowered.as_text().splitlines():
        m = _FUNC.match(line)
        if m:
            cur = m.group(1)
            funcs[cur] = [line]
            if line.startswith("  func.func public"):
                public.append(cur)
        elif cur is not None:
            funcs[cur].append(line)
            if line == "  }":
                cur = None
        else:
            outside.append(line)
    digests: dict[str, str] = {}

    def digest(name: str, calling: tuple = ()) -> str:
        if name not in digests:
            def callee(m):
                n = m.group(0)
                if n == name:
                    return "@self"
                return "@" + digest(n, calling + (name,)) if n in funcs and n not in calling else n

            body = _SYMBOL.sub(callee, "\n".join(funcs[name]))
            digests[name] = hashlib.sha256(body.encode()).hexdigest()
        return digests[name]

    return "\n".join(outside + [f"{n} {digest(n)}" for n in public])


def _first_difference(a: str, b: str, width: int = 160) -> str:
    """Where two lowered texts first differ: 'line N: <theirs> | <ours>' (each cut to ``width`` characters)."""
    la, lb = a.splitlines(), b.splitlines()
    for n, (x, y) in enumerate(zip(la, lb)):
        if x != y:
            i = next(k for k in range(min(len(x), len(y)) + 1) if k == min(len(x), len(y)) or x[k] != y[k])
            lo = max(0, i - 40)
            return f"line {n + 1}: {x[lo:lo + width]!r} | {y[lo:lo + width]!r}"
    return f"{len(la)} against {len(lb)} lines"
