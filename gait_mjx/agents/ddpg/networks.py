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

from gait_mjx.agents.ddpg.normalization import RunningStats, init_stats, normalize, update_stats  # noqa: F401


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


# --- the two networks ----------------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class DDPGNetworks:
    """init/apply pairs of the actor and the critic (plain functions of explicit parameters)."""

    actor_init: Callable[[jax.Array], dict]
    critic_init: Callable[[jax.Array], dict]
    actor_apply: Callable[..., jax.Array]  # (norm, params, obs) -> action in [-1, 1]
    critic_apply: Callable[..., jax.Array]  # (norm, params, obs, action) -> Q [...] ([2, ...] if twin)
    observation_size: int
    action_size: int
    twin: bool = False  # two critics (TD3's clipped double-Q): params stacked on a leading axis of 2


def make_networks(
    observation_size: int,
    action_size: int,
    actor_hidden: Sequence[int] = (256, 128),
    critic_hidden: Sequence[int] = (256, 128),
    actor_last_layer_scale: float = 1e-2,
    twin_critic: bool = False,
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

    critic_init = lambda key: critic.init(key, jnp.concatenate([dummy_obs, dummy_act], -1))  # noqa: E731
    if twin_critic:
        one_init, one_apply = critic_init, critic_apply
        critic_init = lambda key: jax.vmap(one_init)(jax.random.split(key, 2))  # noqa: E731
        critic_apply = lambda norm, params, obs, action: jax.vmap(one_apply, in_axes=(None, 0, None, None))(norm, params, obs, action)  # noqa: E731

    return DDPGNetworks(
        actor_init=lambda key: actor.init(key, dummy_obs),
        critic_init=critic_init,
        actor_apply=actor_apply,
        critic_apply=critic_apply,
        observation_size=observation_size,
        action_size=action_size,
        twin=bool(twin_critic),
    )


def make_inference_fn(networks: DDPGNetworks) -> Callable[..., Callable[[jax.Array], jax.Array]]:
    """``make_policy(actor_params, norm=None) -> policy(obs) -> action`` in [-1, 1]: the deterministic actor with
    its observation normalisation (``norm``: RunningStats, or None without), the one way to build a policy
    (brax's ``make_inference_fn``; the trainer's ``policy`` and ``gait_mjx.training.run.load_trained_policy``)."""

    def make_policy(actor_params, norm: RunningStats | None = None) -> Callable[[jax.Array], jax.Array]:
        return lambda obs: networks.actor_apply(norm, actor_params, obs)

    return make_policy
