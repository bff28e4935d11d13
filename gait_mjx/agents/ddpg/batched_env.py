"""The training's view of an unbatched brax ``Env``: ``num_envs`` copies vmapped over per-walker systems, an
episode limit and auto-reset with fresh keys.

Batching follows brax's ``DomainRandomizationVmapWrapper`` (``randomization_fn(sys) -> (sys_v, in_axes)``; the env's
``sys`` is traced as an argument, so it can differ per training) and ``EpisodeWrapper`` (``info['steps']``,
``info['truncation']``, ``done`` includes truncation), without brax's AutoResetWrapper (which would hand the reset
observation to the critic target): :meth:`BatchedEnv.auto_reset` replaces only the walkers that are done.
"""

from __future__ import annotations

import contextlib
from typing import Callable

import jax
import jax.numpy as jnp

_WRAPPER_INFO = ("steps", "truncation")


def unwrapped(env):
    """The innermost env of a brax wrapper stack (``env`` itself when unwrapped)."""
    return env.unwrapped if hasattr(env, "unwrapped") else env


@contextlib.contextmanager
def with_sys(env, sys):
    """Trace ``env`` with ``sys`` in place of its own (as brax's DomainRandomizationVmapWrapper does)."""
    base = unwrapped(env)
    if sys is None or not hasattr(base, "sys"):
        yield env
        return
    old = base.sys
    try:
        base.sys = sys
        yield env
    finally:
        base.sys = old


class BatchedEnv:
    """``num_envs`` copies of an unbatched brax Env, an episode limit, and auto-reset with fresh keys."""

    def __init__(self, env, num_envs: int, episode_length: int, action_repeat: int = 1,
                 randomization_fn: Callable | None = None):
        self.env = env
        self.num_envs = int(num_envs)
        self.episode_length = int(episode_length)
        self.action_repeat = int(action_repeat)
        sys = getattr(unwrapped(env), "sys", None)
        if randomization_fn is not None:
            self.sys_v, self.in_axes = randomization_fn(sys)
        else:
            self.sys_v, self.in_axes = sys, None

    def reset(self, sys_v, key: jax.Array):
        keys = jax.random.split(key, self.num_envs)

        def one(sys, k):
            with with_sys(self.env, sys) as e:
                return e.reset(k)

        state = jax.vmap(one, in_axes=(self.in_axes, 0))(sys_v, keys)
        info = dict(state.info)
        info["steps"] = jnp.zeros((self.num_envs,), jnp.float32)
        info["truncation"] = jnp.zeros((self.num_envs,), jnp.float32)
        return state.replace(info=info, done=jnp.zeros((self.num_envs,), jnp.float32))

    def step(self, sys_v, state, action: jax.Array):
        steps = state.info["steps"]
        inner = state.replace(info={k: v for k, v in state.info.items() if k not in _WRAPPER_INFO})

        def one(sys, s, a):
            with with_sys(self.env, sys) as e:
                def f(c, _):
                    n = e.step(c, a)
                    return n, n.reward

                n, rewards = jax.lax.scan(f, s, None, length=self.action_repeat)
                return n.replace(reward=jnp.sum(rewards, axis=0))

        ns = jax.vmap(one, in_axes=(self.in_axes, 0, 0))(sys_v, inner, action)
        steps = steps + self.action_repeat
        term = ns.done.astype(jnp.float32)
        over = steps >= self.episode_length
        trunc = jnp.where(over, 1.0 - term, 0.0)
        info = dict(ns.info)
        info["steps"] = steps
        info["truncation"] = trunc
        return ns.replace(info=info, done=jnp.where(over, 1.0, term))

    def auto_reset(self, sys_v, state, key: jax.Array):
        """Replace walkers with ``done`` by fresh resets (computed only if some walker is done)."""
        done = state.done > 0

        def do_reset(s):
            fresh = self.reset(sys_v, key)

            def sel(a, b):
                d = jnp.reshape(done, done.shape + (1,) * (a.ndim - 1))
                return jnp.where(d, a, b)

            return jax.tree.map(sel, fresh, s)

        return jax.lax.cond(jnp.any(done), do_reset, lambda s: s, state)
