"""The whole state of a DDPG training run, as one pytree (checkpointed as is)."""

from __future__ import annotations

from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from gait_mjx.agents.ddpg.networks import RunningStats
from gait_mjx.agents.ddpg.noise import NoiseState
from gait_mjx.agents.ddpg.replay import ReplayBuffer


@struct.dataclass
class EpisodeStats:
    """Running per-walker sums and a ring of the last completed episodes (for the stopping rule)."""

    ret: jax.Array  # [num_envs] return of the running episode
    length: jax.Array  # [num_envs] steps of the running episode
    track: jax.Array  # [num_envs] sum of the tracking metric in the running episode
    done_return: jax.Array  # [ring] returns of completed episodes
    done_length: jax.Array  # [ring]
    done_track: jax.Array  # [ring] mean tracking metric per completed episode
    done_count: jax.Array  # int32: completed episodes so far (the ring's write position is done_count % ring)


def init_episode_stats(num_envs: int, ring: int) -> EpisodeStats:
    zf = lambda n: jnp.zeros((n,), jnp.float32)  # noqa: E731
    return EpisodeStats(zf(num_envs), zf(num_envs), zf(num_envs), zf(ring), zf(ring), zf(ring), jnp.zeros((), jnp.int32))


def record_episodes(s: EpisodeStats, reward, track, done) -> EpisodeStats:
    """Add one step of every walker; walkers with ``done`` push their episode into the ring and restart."""
    ret = s.ret + reward
    length = s.length + 1.0
    trk = s.track + track
    d = done > 0
    ring = s.done_return.shape[0]
    pos = s.done_count + jnp.cumsum(d.astype(jnp.int32)) - 1
    idx = jnp.where(d, pos % ring, ring)  # out of range -> dropped
    done_return = s.done_return.at[idx].set(ret, mode="drop")
    done_length = s.done_length.at[idx].set(length, mode="drop")
    done_track = s.done_track.at[idx].set(trk / jnp.maximum(length, 1.0), mode="drop")
    zero = jnp.zeros_like(ret)
    return EpisodeStats(
        ret=jnp.where(d, zero, ret),
        length=jnp.where(d, zero, length),
        track=jnp.where(d, zero, trk),
        done_return=done_return,
        done_length=done_length,
        done_track=done_track,
        done_count=s.done_count + jnp.sum(d.astype(jnp.int32)),
    )


def last_episodes_mean(s: EpisodeStats, window: int) -> dict[str, jax.Array]:
    """Means over the last ``min(window, done_count)`` completed episodes (NaN before the first one)."""
    ring = s.done_return.shape[0]
    k = jnp.arange(ring)
    age = (s.done_count - 1 - k) % ring  # 0 = newest
    n = jnp.minimum(jnp.minimum(window, ring), s.done_count)
    w = (age < n).astype(jnp.float32)
    den = jnp.where(n > 0, n.astype(jnp.float32), jnp.nan)
    return {
        "episode_return": jnp.sum(w * s.done_return) / den,
        "episode_length": jnp.sum(w * s.done_length) / den,
        "episode_tracking": jnp.sum(w * s.done_track) / den,
        "episodes": s.done_count,
    }


@struct.dataclass
class TrainingState:
    actor_params: Any
    critic_params: Any
    target_actor_params: Any
    target_critic_params: Any
    actor_opt_state: optax.OptState
    critic_opt_state: optax.OptState
    normalizer: RunningStats
    buffer: ReplayBuffer
    noise: NoiseState
    env_state: Any  # brax State of all walkers
    key: jax.Array
    episodes: EpisodeStats
    step: jax.Array  # int32: agent steps of all walkers so far (env steps = step * num_envs)
    updates: jax.Array  # int32: gradient updates so far
    epoch: jax.Array  # int32: epochs so far
