"""A replay buffer on the device: a ring buffer held in a pytree, with no Python-side state.

    buf = init(capacity, example_transition)       # zeros, leaves [capacity, ...]
    buf = insert(buf, batch)                        # batch leaves [n, ...], n <= capacity; wraps around
    batch = sample(buf, key, batch_size)            # uniform over the filled part

``insert_position`` is where the next item goes; ``size`` counts filled slots (saturates at capacity);
``total`` counts every item ever inserted (int32; wraps past 2**31, only for logging).
"""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    """One step of one walker. ``terminal`` is 1 for a true termination (fall), 0 for truncation or none."""

    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminal: jax.Array


@struct.dataclass
class ReplayBuffer:
    data: Any  # pytree like the example item, every leaf [capacity, ...]
    insert_position: jax.Array  # int32 scalar
    size: jax.Array  # int32 scalar
    total: jax.Array  # int32 scalar

    @property
    def capacity(self) -> int:
        return jax.tree.leaves(self.data)[0].shape[0]


def init(capacity: int, example: Any) -> ReplayBuffer:
    if capacity < 1:
        raise ValueError(f"replay capacity must be >= 1, got {capacity}")
    data = jax.tree.map(lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype), example)
    z = jnp.zeros((), jnp.int32)
    return ReplayBuffer(data=data, insert_position=z, size=z, total=z)


def insert(buf: ReplayBuffer, batch: Any) -> ReplayBuffer:
    """Write the n items of ``batch`` after the last one, wrapping around (oldest overwritten)."""
    cap = buf.capacity
    n = jax.tree.leaves(batch)[0].shape[0]
    if n > cap:
        raise ValueError(f"cannot insert {n} items into a replay buffer of capacity {cap}")
    idx = (buf.insert_position + jnp.arange(n, dtype=jnp.int32)) % cap
    data = jax.tree.map(lambda d, x: d.at[idx].set(x.astype(d.dtype)), buf.data, batch)
    return ReplayBuffer(
        data=data,
        insert_position=(buf.insert_position + n) % cap,
        size=jnp.minimum(buf.size + n, cap),
        total=buf.total + n,
    )


def sample(buf: ReplayBuffer, key: jax.Array, batch_size: int) -> Any:
    """``batch_size`` items drawn uniformly (with replacement) from the filled slots."""
    idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(buf.size, 1))
    return jax.tree.map(lambda d: d[idx], buf.data)
