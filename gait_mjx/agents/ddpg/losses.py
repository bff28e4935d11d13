"""DDPG losses: pure functions of explicit parameters (Lillicrap et al. 2016).

Critic: ``y = r_scale * r + gamma * (1 - terminal) * Q'(s', mu'(s'))``, ``L = 1/2 mean (Q(s, a) - y)^2``.
``terminal`` is 1 only for a true termination (a fall): a truncated episode (time limit) still bootstraps
from ``s'``, which the trainer stores as the real last observation (not the reset one). The target action
``mu'(s')`` comes from the tanh actor, so it already lies in the action bounds [-1, 1].

Actor: ``L = -mean Q(s, mu(s))``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from gait_mjx.agents.ddpg.networks import DDPGNetworks
from gait_mjx.agents.ddpg.replay import Transition


def td_target(networks: DDPGNetworks, norm, target_actor_params, target_critic_params, batch: Transition,
              discount: float, reward_scale: float = 1.0) -> jax.Array:
    next_action = networks.actor_apply(norm, target_actor_params, batch.next_obs)
    next_q = networks.critic_apply(norm, target_critic_params, batch.next_obs, next_action)
    return reward_scale * batch.reward + discount * (1.0 - batch.terminal) * next_q


def critic_loss(critic_params, networks: DDPGNetworks, norm, target_actor_params, target_critic_params,
                batch: Transition, discount: float, reward_scale: float = 1.0) -> tuple[jax.Array, dict]:
    y = jax.lax.stop_gradient(td_target(networks, norm, target_actor_params, target_critic_params, batch, discount, reward_scale))
    q = networks.critic_apply(norm, critic_params, batch.obs, batch.action)
    loss = 0.5 * jnp.mean(jnp.square(q - y))
    return loss, {"critic_loss": loss, "q_mean": jnp.mean(q), "target_mean": jnp.mean(y)}


def actor_loss(actor_params, networks: DDPGNetworks, norm, critic_params, batch: Transition) -> tuple[jax.Array, dict]:
    a = networks.actor_apply(norm, actor_params, batch.obs)
    q = networks.critic_apply(norm, critic_params, batch.obs, a)
    loss = -jnp.mean(q)
    return loss, {"actor_loss": loss, "action_abs_mean": jnp.mean(jnp.abs(a))}


def polyak(target, online, tau: float):
    """``target <- (1 - tau) target + tau online``, leaf by leaf."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)
