"""Actor and critic networks of DDPG (Flax linen), and the observation normaliser.

The method: both networks fully connected, two hidden layers of 256 and 128 units, ReLU. The actor ends in
``tanh`` so its action lies in [-1, 1] (the env scales it: for the walker, ``control.residual_scale``);
the critic reads ``concat(obs, action)`` and returns one value.

Every apply function takes explicit parameters (brax's pattern): ``actor_apply(norm, params, obs)`` and
``critic_apply(norm, params, obs, action)``, with ``norm`` a :class:`RunningStats` (or ``None``).
"""

from __future__ import annotations

import dataclasses
from typing import Callable, Sequence

import flax.linen as nn
import jax
import jax.numpy as jnp
from flax import struct


class MLP(nn.Module):
    """Dense layers with ReLU between them; ``final_tanh`` squashes the output to [-1, 1]."""

    hidden: Sequence[int]
    out: int
    final_tanh: bool = False
    last_layer_scale: float = 1.0  # variance scaling of the last layer (small: near-zero initial outputs)

    @nn.compact
    def __call__(self, x: jax.Array) -> jax.Array:
        for h in self.hidden:
            x = nn.relu(nn.Dense(h, kernel_init=nn.initializers.lecun_uniform())(x))
        x = nn.Dense(
            self.out,
            kernel_init=nn.initializers.variance_scaling(self.last_layer_scale, "fan_in", "uniform"),
        )(x)
        return jnp.tanh(x) if self.final_tanh else x


# --- observation normalisation (running mean / variance, Welford/Chan merge) ---------------------------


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


# --- the two networks ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DDPGNetworks:
    """init/apply pairs of the actor and the critic (plain functions of explicit parameters)."""

    actor_init: Callable[[jax.Array], dict]
    critic_init: Callable[[jax.Array], dict]
    actor_apply: Callable[..., jax.Array]  # (norm, params, obs) -> action in [-1, 1]
    critic_apply: Callable[..., jax.Array]  # (norm, params, obs, action) -> Q [...]
    observation_size: int
    action_size: int


def make_networks(
    observation_size: int,
    action_size: int,
    actor_hidden: Sequence[int] = (256, 128),
    critic_hidden: Sequence[int] = (256, 128),
    actor_last_layer_scale: float = 1e-2,
) -> DDPGNetworks:
    actor = MLP(tuple(actor_hidden), action_size, final_tanh=True, last_layer_scale=actor_last_layer_scale)
    critic = MLP(tuple(critic_hidden), 1)
    dummy_obs = jnp.zeros((1, observation_size))
    dummy_act = jnp.zeros((1, action_size))

    def actor_apply(norm, params, obs):
        return actor.apply(params, normalize(norm, obs))

    def critic_apply(norm, params, obs, action):
        x = jnp.concatenate([normalize(norm, obs), action], axis=-1)
        return critic.apply(params, x)[..., 0]

    return DDPGNetworks(
        actor_init=lambda key: actor.init(key, dummy_obs),
        critic_init=lambda key: critic.init(key, jnp.concatenate([dummy_obs, dummy_act], -1)),
        actor_apply=actor_apply,
        critic_apply=critic_apply,
        observation_size=observation_size,
        action_size=action_size,
    )


def make_inference_fn(networks: DDPGNetworks) -> Callable[[RunningStats | None, dict, jax.Array], jax.Array]:
    """The deterministic policy ``(norm, actor_params, obs) -> action`` in [-1, 1]."""
    return networks.actor_apply
