"""Deterministic rollouts of a policy and of plain PD on the MJX walker, batched in one vmap.

One compiled program runs every walker slot at once: subjects x link-mass scales (the env's own
batching, ``env.randomization_fn``) x controllers (``policy``, ``pd``) [x PD gain sets]. Slot ``i`` is
combination ``i % n`` of the env (subject-major over subjects x mass scales), controller
``(i // n) % C`` and gain set ``i // (n C)``.

* ``pd`` is the policy's env with the residual off: its action is multiplied by 0, and the env's torque
  is ``clip(PD + residual_scale * clip(a, -1, 1))``, so a zero action *is* ``residual_scale = 0``
  (same gains, same limits; tested in tests/evaluation).
* No exploration noise, no auto-reset, no episode truncation: a walker that falls (``state.done``) is
  frozen at its fallen state and flagged in ``done`` from then on; metrics use the record up to the fall.
* The reset is deterministic by default (``deterministic_reset``): phase 0 (right foot strike), no
  noise on angles and rates.
* PD gains (sweeps) are one more batching axis of the walkers' systems: ``WalkerSys.kp`` / ``kd`` per slot
  (``per_slot``), traced through ``env.reset_with_sys`` / ``env.step_with_sys`` as every other field.
* The slots run in blocks of ``ROLLOUT_BLOCK_SLOTS`` (the last one padded with copies of the last slot), one
  block's whole rollout after another (``jax.lax.map``), so that a slot's rollout is the same to the bit
  whatever else shares its batch: XLA picks kernels by shape (the actor's matrix product, parts of the MJX
  step), they round differently in the last bit, and a walker near the delayed PD loop's edge amplifies that
  (a subject's torque-rate RMS moved by 3 % with the subjects it was evaluated beside; docs/evaluation.md).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any, Callable, Sequence

import numpy as np

from gait_mjx.evaluation.metrics import CycleConfig

CONTROLLERS = ("policy", "pd", "pd_ff")
# "policy": PD [+ feedforward] + the residual; "pd": plain PD (no feedforward, no residual: the method's
# baseline); "pd_ff": PD + the env's feedforward, no residual (the stronger baseline; = "pd" without one)


class RolloutError(ValueError):
    """A rollout that cannot be set up (bad mass scale, policy/env size mismatch); says what to change."""


def check_mass_scales(scales: Sequence[float]) -> tuple[float, ...]:
    out = []
    for k in scales:
        try:
            v = float(k)
        except (TypeError, ValueError):
            raise RolloutError(f"mass scale {k!r} is not a number") from None
        if not math.isfinite(v) or v <= 0:
            raise RolloutError(f"mass scale {k!r} must be > 0 (a factor on every link mass; 1.0 = nominal, e.g. 0.95 1.05)")
        out.append(v)
    if not out:
        raise RolloutError("no mass scales given")
    return tuple(sorted(set(out)))


def eval_env_config(env_config, deterministic_reset: bool = True):
    """The env config for evaluation: the training one, with a deterministic reset (phase 0, no noise)."""
    if not deterministic_reset:
        return env_config
    reset = dataclasses.replace(env_config.reset, random_phase=False, noise_q_rad=0.0, noise_dq_radps=0.0)
    return dataclasses.replace(env_config, reset=reset)


def pd_env_config(env_config):
    """The same env with the residual off (residual_scale_nm = 0): plain PD, same gains and limits."""
    return dataclasses.replace(env_config, control=dataclasses.replace(env_config.control, residual_scale_nm=0.0))


def rollout_steps(stride_times_s: Sequence[float], dt: float, cycles: CycleConfig = CycleConfig(), margin_cycles: float = 2.0) -> int:
    """Control steps enough for ``cycles.cycles_needed`` full cycles of the slowest subject, plus margin
    (the first strike comes up to one stride after the start; a slower simulated gait needs slack)."""
    t = (cycles.cycles_needed + margin_cycles) * max(float(s) for s in stride_times_s)
    return int(math.ceil(t / dt))


@dataclasses.dataclass
class Rollout:
    """Recorded signals of every slot: ``signals[name]`` is [N, T, ...] (NumPy)."""

    dt: float
    slots: list[dict[str, Any]]  # per slot: subject_id, subject_index, mass_scale, controller, gains, combination
    signals: dict[str, np.ndarray]
    env: Any = None  # the WalkerEnv the slots ran on (for its mj_models)

    @property
    def n_steps(self) -> int:
        return int(self.signals["q"].shape[1])

    def walker(self, i: int) -> dict[str, np.ndarray]:
        return {k: v[i] for k, v in self.signals.items()}

    def index(self, subject_id: str, mass_scale: float = 1.0, controller: str = "policy", gains: int = 0) -> int:
        for i, s in enumerate(self.slots):
            if s["subject_id"] == subject_id and abs(s["mass_scale"] - mass_scale) < 1e-9 and s["controller"] == controller and s["gains_index"] == gains:
                return i
        raise KeyError(f"no slot for subject {subject_id!r}, mass scale {mass_scale}, controller {controller!r}, gains {gains}")

    def mj_model(self, i: int):
        """The MuJoCo C model (mujoco.MjModel) of slot ``i``'s walker (for the video)."""
        return self.env.mj_models[self.slots[i]["combination"]]


def run_rollouts(
    env,
    act_fn: Callable | None,
    n_steps: int,
    controllers: Sequence[str] = ("policy", "pd"),
    gains: Sequence[tuple[np.ndarray, np.ndarray]] | None = None,
    seeds: Sequence[int] = (0,),
    record_qpos: bool = True,
    act_factory: Callable[[list[str]], Callable] | None = None,
    combinations: Sequence[int] | None = None,
    share_equal: bool = False,
    block_slots: int | None = None,
) -> Rollout:
    """Run every env combination under each controller (and gain set, and seed) for ``n_steps`` steps.

    ``act_fn(obs [B, obs_size]) -> action [B, act_size]`` (jit-able; None = zero action everywhere).
    ``gains``: list of (kp [n_act], kd [n_act]) arrays; None = the env's own.
    ``seeds``: reset keys (only matter with a noisy reset).
    ``combinations``: env combination indices (subject-major over subjects x mass scales) to run; None = all.
    ``share_equal``: system leaves equal across the env's combinations are passed once, unbatched (the
    training's layout, ``env.randomization_fn``), else every leaf per slot (``env.slot_sys``).
    ``act_factory(slot_subject_ids) -> act(obs, rows)``: instead of ``act_fn``, for policies that act per subject
    (one actor per subject); it gets the subject id of every slot, and ``act`` the slot index of each obs row.
    ``block_slots``: slots per block (``blocked_rollout_scan``; None = ``ROLLOUT_BLOCK_SLOTS``). A slot's signals
    depend on the block size, never on the other slots.
    """
    import jax
    import jax.numpy as jnp

    controllers = tuple(controllers)
    for c in controllers:
        if c not in CONTROLLERS:
            raise RolloutError(f"unknown controller {c!r}; expected one of {CONTROLLERS}")
    if "policy" in controllers and act_fn is None and act_factory is None:
        raise RolloutError("controller 'policy' needs an act_fn")
    base = list(range(env.n_combinations)) if combinations is None else [int(c) for c in combinations]
    if not base or any(not (0 <= c < env.n_combinations) for c in base):
        raise RolloutError(f"combinations {combinations!r} must index the env's {env.n_combinations} subject x mass-scale combinations")
    n = len(base)
    C = len(controllers)
    G = 1 if gains is None else len(gains)
    S = len(seeds)
    N = n * C * G * S
    slot = np.arange(N)
    comb = np.asarray(base)[slot % n]
    ctrl = (slot // n) % C
    gidx = (slot // (n * C)) % G
    sidx = slot // (n * C * G)
    sys_v, in_axes = env.slot_sys(comb, share_equal=share_equal)
    mask = jnp.asarray([1.0 if controllers[c] == "policy" else 0.0 for c in ctrl], jnp.float32)[:, None]
    if getattr(env, "uses_feedforward", False):  # plain PD slots run without the feedforward torque
        ff_on = jnp.asarray([0.0 if controllers[c] == "pd" else 1.0 for c in ctrl], jnp.float32)
        sys_v, in_axes = per_slot_feedforward(sys_v, in_axes, ff_on)
    keys = jnp.stack([jax.random.fold_in(jax.random.PRNGKey(int(seeds[s])), int(k)) for s, k in zip(sidx, comb)])
    if gains is not None:  # the gain sets as one more batching axis of the walkers' systems
        kp = jnp.asarray(np.stack([np.asarray(gains[g][0], np.float32) for g in gidx]))
        kd = jnp.asarray(np.stack([np.asarray(gains[g][1], np.float32) for g in gidx]))
        if kp.shape[1] != env.action_size:
            raise RolloutError(f"gain sets have {kp.shape[1]} entries, the env actuates {env.action_size} joints")
        sys_v, in_axes = per_slot(sys_v, in_axes, kp=kp, kd=kd)
    act_size = env.action_size
    if act_factory is not None:
        act_rows = act_factory([env.subjects[env.combinations[int(c)][0]].subject_id for c in comb])
    elif act_fn is not None:
        act_rows = lambda obs, rows: act_fn(obs)  # noqa: E731 - one actor for every slot
    else:
        act_rows = None

    def policy_actions(obs, rows):
        if act_rows is None:
            return jnp.zeros((obs.shape[0], act_size), jnp.float32)
        return jnp.asarray(act_rows(obs, rows), jnp.float32).reshape(obs.shape[0], act_size)

    block = check_block_slots(ROLLOUT_BLOCK_SLOTS if block_slots is None else block_slots)

    def program(sys_v, mask, keys):
        return blocked_rollout_scan(env, policy_actions, sys_v, in_axes, mask, keys, n_steps, record_qpos, block)

    out = jax.jit(program)(sys_v, mask, keys)
    signals = {k: np.asarray(v) for k, v in out.items()}
    slots = []
    for i in range(N):
        si, k = env.combinations[int(comb[i])]
        slots.append({
            "subject_id": env.subjects[si].subject_id,
            "subject_index": int(si),
            "mass_scale": float(k),
            "controller": controllers[int(ctrl[i])],
            "gains_index": int(gidx[i]),
            "seed": int(seeds[int(sidx[i])]),
            "combination": int(comb[i]),
        })
    return Rollout(dt=float(env.dt), slots=slots, signals=signals, env=env)


def per_slot(sys_v, in_axes, **leaves):
    """``(sys_v, in_axes)`` with the given fields replaced by per-slot arrays (leading axis: the slots)."""
    import jax

    if in_axes is None:
        in_axes = jax.tree.map(lambda _: None, sys_v)
    return sys_v.replace(**leaves), in_axes.replace(**{k: 0 for k in leaves})


def per_slot_feedforward(sys_v, in_axes, ff_on):
    """``sys_v`` with its feedforward coefficients and its online adaptation's gain scaled per slot by ``ff_on``
    [N] (0 = off: plain PD, which must not learn a feedforward online either), batched."""
    import jax
    import jax.numpy as jnp

    n = ff_on.shape[0]
    if in_axes is None:
        in_axes = jax.tree.map(lambda _: None, sys_v)
    ff = sys_v.ff_coeffs if in_axes.ff_coeffs == 0 else jnp.broadcast_to(sys_v.ff_coeffs, (n,) + sys_v.ff_coeffs.shape)
    gain = sys_v.ff_adapt_per_cycle if in_axes.ff_adapt_per_cycle == 0 else jnp.broadcast_to(sys_v.ff_adapt_per_cycle, (n,))
    return (sys_v.replace(ff_coeffs=ff * ff_on[:, None, None], ff_adapt_per_cycle=gain * ff_on),
            in_axes.replace(ff_coeffs=0, ff_adapt_per_cycle=0))


def masked_actions(actions, mask):
    """``actions * mask`` where ``mask != 0`` and exactly 0 elsewhere, whatever ``actions`` holds (NaN
    included; ``NaN * 0`` is NaN): the PD slots of a rollout never depend on the policy's numbers."""
    import jax.numpy as jnp

    return jnp.where(mask != 0, actions * mask, 0.0)


# slots per block of a rollout (``blocked_rollout_scan``): a slot's numbers depend on this, not on its batch. The eval's
# 75 training walkers on a 2-core CPU: 51.9 s in blocks of 32, 58.6 s in blocks of 8, 45.6 s in one vmap, compile
# included (experiments/bench_rollout_blocks.py)
ROLLOUT_BLOCK_SLOTS = 32


def check_block_slots(block) -> int:
    if isinstance(block, bool) or not isinstance(block, (int, np.integer)) or block < 1:
        raise RolloutError(f"block of {block!r} slots: expected a whole number >= 1 (rollouts.ROLLOUT_BLOCK_SLOTS)")
    return int(block)


def blocked_rollout_scan(env, policy_actions: Callable, sys_v, in_axes, mask, keys, n_steps: int,
                         record_qpos: bool = True, block: int = ROLLOUT_BLOCK_SLOTS) -> dict:
    """``rollout_scan`` of the N slots in blocks of ``block`` (call it inside ``jax.jit``): the slots padded to a
    whole number of blocks with copies of the last one, each block's whole rollout one after another
    (``jax.lax.map``), the padding dropped. Every block is the same program on ``block`` walkers, so a slot's
    signals do not depend on what the other slots hold or how many there are. ``policy_actions(obs, rows)`` gets
    each obs row's slot index (0..N-1). Returns ``rollout_scan``'s signals ``{name: [N, T, ...]}``."""
    import jax
    import jax.numpy as jnp

    n = keys.shape[0]
    nb = -(-n // block)
    take = jnp.asarray(np.minimum(np.arange(nb * block), n - 1).reshape(nb, block))  # padded slot order

    none = lambda x: x is None  # noqa: E731 - in_axes' unbatched leaves are None (in_axes None: all of them)

    def per_block(f, tree):  # f on the batched leaves of a systems tree
        return tree if in_axes is None else jax.tree.map(lambda ax, x: x if ax is None else f(x), in_axes, tree, is_leaf=none)

    sys_b = per_block(lambda x: x[take], sys_v)  # [nb, block, ...]

    def one_block(b):
        rows = take[b]
        return rollout_scan(env, lambda obs: policy_actions(obs, rows), per_block(lambda x: x[b], sys_b), in_axes,
                            mask[rows], keys[rows], n_steps, record_qpos)

    out = jax.lax.map(one_block, jnp.arange(nb))
    return jax.tree.map(lambda x: x.reshape((nb * block,) + x.shape[2:])[:n], out)


def rollout_scan(env, policy_actions: Callable, sys_v, in_axes, mask, keys, n_steps: int,
                 record_qpos: bool = True) -> dict:
    """The traced rollout of ``run_rollouts`` (call it inside ``jax.jit``): reset every slot with its key,
    then ``n_steps`` steps of ``a = policy_actions(obs [N, obs_size]) * mask [N, 1]`` (exactly 0 where mask is 0,
    whatever the policy's numbers, NaN included: plain PD never depends on them); a slot that falls is
    frozen and flagged in ``done`` from then on. ``sys_v`` / ``in_axes``: the slots' walker systems.
    Returns the signals ``{name: [N, T, ...]}`` (``walker_signals`` + ``done``, ``reward`` [, ``qpos``]).
    Also the in-training quality check's rollout (gait_mjx.training.quality), with traced actor parameters."""
    import jax
    import jax.numpy as jnp

    from gait_mjx.envs.walker_env import walker_signals

    N = keys.shape[0]
    state = jax.vmap(env.reset_with_sys, in_axes=(in_axes, 0))(sys_v, keys)

    def body(carry, _):
        st, fallen = carry
        a = masked_actions(policy_actions(st.obs), mask)
        ns = jax.vmap(env.step_with_sys, in_axes=(in_axes, 0, 0))(sys_v, st, a)

        def keep(new, old):
            f = fallen.reshape((-1,) + (1,) * (new.ndim - 1))
            return jnp.where(f, old, new)

        ns = jax.tree.map(keep, ns, st)
        fallen = fallen | (ns.done > 0.5)
        sig = jax.vmap(lambda s: walker_signals(env, s))(ns)
        sig["done"] = fallen
        sig["reward"] = ns.reward
        if record_qpos:
            sig["qpos"] = ns.pipeline_state.qpos
        return (ns, fallen), sig

    fallen0 = jnp.zeros((N,), bool) | (state.done > 0.5)
    _, sigs = jax.lax.scan(body, (state, fallen0), None, length=int(n_steps))
    return jax.tree.map(lambda x: jnp.swapaxes(x, 0, 1), sigs)


def policy_act_factory(policy) -> Callable[[list[str]], Callable]:
    """``act_factory`` for a TrainedPolicy: ``act(obs, rows)``, ``rows`` the slot index (into the factory's ids) of
    each obs row. A shared actor ignores them; for per-subject runs (``policy.per_subject``) each row gets its
    slot's subject's actor (``policy.subject_act(t)``)."""
    import jax.numpy as jnp

    if not getattr(policy, "per_subject", False):
        act = policy.act
        return lambda ids: (lambda obs, rows: act(obs))
    trained = [s.subject_id for s in policy.subjects]

    def factory(ids: list[str]) -> Callable:
        missing = sorted({i for i in ids if i not in trained})
        if missing:
            raise RolloutError(f"subjects {missing}: this run trained one actor per subject ({trained}); it has none for them")
        idx = jnp.asarray([trained.index(i) for i in ids])
        used = sorted(set(int(i) for i in idx))
        acts = {t: policy.subject_act(t) for t in used}

        def act(obs, rows):
            outs = jnp.stack([acts[t](obs) if t in acts else jnp.zeros((obs.shape[0], policy.action_size)) for t in range(max(used) + 1)])
            return outs[idx[rows], jnp.arange(obs.shape[0])]

        return act

    return factory


# ----------------------------------------------------------------------------------------------
# simple policies (tests, and evaluating before a trained run exists)


def zero_policy(action_size: int) -> Callable:
    """Always 0: the env's torque is then exactly its PD (residual off)."""
    import jax.numpy as jnp

    return lambda obs: jnp.zeros((obs.shape[0], action_size), jnp.float32)


def random_policy(observation_size: int, action_size: int, seed: int = 0, scale: float = 1.0) -> Callable:
    """A fixed random linear-tanh policy (deterministic given ``seed``): tanh(scale * obs W)."""
    import jax
    import jax.numpy as jnp

    w = jax.random.normal(jax.random.PRNGKey(seed), (observation_size, action_size)) / math.sqrt(observation_size)
    return lambda obs: jnp.tanh(scale * obs @ w)
