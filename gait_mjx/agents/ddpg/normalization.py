"""Observation normalisation: running mean and variance (Chan et al. parallel merge), optional in DDPG.

``RunningStats`` is a pytree held in the TrainingState; ``normalize(None, obs)`` is the identity.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class RunningStats:
    """Running mean and variance of observations: count (scalar), mean [obs], m2 [obs] (sum of squares)."""

    count: jax.Array
    mean: jax.Array
    m2: jax.Array


def init_stats(obs_size: int) -> RunningStats:
    return RunningStats(
        count=jnp.zeros((), jnp.float32),
        mean=jnp.zeros((obs_size,), jnp.float32),
        m2=jnp.zeros((obs_size,), jnp.float32),
    )


def update_stats(stats: RunningStats, batch: jax.Array) -> RunningStats:
    """Merge a batch [n, obs] into the statistics (Chan et al. parallel update)."""
    batch = batch.reshape(-1, batch.shape[-1]).astype(jnp.float32)
    n = jnp.asarray(batch.shape[0], jnp.float32)
    b_mean = jnp.mean(batch, axis=0)
    b_m2 = jnp.sum(jnp.square(batch - b_mean), axis=0)
    tot = stats.count + n
    delta = b_mean - stats.mean
    mean = stats.mean + delta * n / tot
    m2 = stats.m2 + b_m2 + jnp.square(delta) * stats.count * n / tot
    return RunningStats(count=tot, mean=mean, m2=m2)


def normalize(stats: RunningStats | None, obs: jax.Array, clip: float = 10.0) -> jax.Array:
    """(obs - mean) / std, clipped; identity when ``stats`` is None or empty."""
    if stats is None:
        return obs
    var = stats.m2 / jnp.maximum(stats.count, 1.0)
    std = jnp.sqrt(jnp.maximum(var, 1e-6))
    z = jnp.clip((obs - stats.mean) / std, -clip, clip)
    return jnp.where(stats.count > 1.0, z, obs)


