"""DDPG losses: pure functions of explicit parameters (Lillicrap et al. 2016).

Critic: ``y = r_scale * r + gamma * (1 - terminal) * Q'(s', mu'(s'))``, ``L = 1/2 mean (Q(s, a) - y)^2``.
``terminal`` is 1 only for a true termination (a fall): a truncated episode (time limit) still bootstraps
from ``s'``, which the trainer stores as the real last observation (not the reset one). The target action
``mu'(s')`` comes from the tanh actor, so it already lies in the action bounds [-1, 1].

Actor: ``L = -mean Q(s, mu(s))``.

TD3 (Fujimoto et al. 2018) options: twin critics (the target takes the min of two heads, the actor uses the
first), target policy smoothing (clipped Gaussian noise on ``mu'(s')``); the actor delay is the trainer's.

``make_losses(networks, discount, ...)`` binds the hyper-parameters once and returns the two losses as
functions of parameters and data alone (brax's ``training/agents/sac/losses.py`` shape); the trainer's
``gradient_update_fn(loss, optimizer)`` turns each into one optimiser step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from typing import Any, Callable

from gait_mjx.agents.ddpg.networks import DDPGNetworks
from gait_mjx.agents.ddpg.replay import Transition


def td_target(networks: DDPGNetworks, norm, target_actor_params, target_critic_params, batch: Transition,
              discount: float, reward_scale: float = 1.0, key: jax.Array | None = None, policy_noise: float = 0.0,
              noise_clip: float = 0.5) -> jax.Array:
    """``r_scale r + gamma (1 - terminal) Q'(s', a')`` with ``a' = mu'(s')``; TD3's options: with ``key``,
    target policy smoothing ``a' = clip(mu'(s') + clip(N(0, policy_noise), -noise_clip, noise_clip), -1, 1)``;
    with twin critics (``networks.twin``) ``Q'`` is the min of the two heads."""
    next_action = networks.actor_apply(norm, target_actor_params, batch.next_obs)
    if key is not None:
        eps = jnp.clip(policy_noise * jax.random.normal(key, next_action.shape, next_action.dtype), -noise_clip, noise_clip)
        next_action = jnp.clip(next_action + eps, -1.0, 1.0)
    next_q = networks.critic_apply(norm, target_critic_params, batch.next_obs, next_action)
    if networks.twin:
        next_q = jnp.min(next_q, axis=0)
    return reward_scale * batch.reward + discount * (1.0 - batch.terminal) * next_q


def critic_loss(critic_params, networks: DDPGNetworks, norm, target_actor_params, target_critic_params,
                batch: Transition, discount: float, reward_scale: float = 1.0, key: jax.Array | None = None,
                policy_noise: float = 0.0, noise_clip: float = 0.5) -> tuple[jax.Array, dict]:
    """``1/2 mean (Q - y)^2`` (summed over the heads of twin critics)."""
    y = jax.lax.stop_gradient(td_target(networks, norm, target_actor_params, target_critic_params, batch, discount,
                                        reward_scale, key, policy_noise, noise_clip))
    q = networks.critic_apply(norm, critic_params, batch.obs, batch.action)
    if networks.twin:
        loss = 0.5 * jnp.sum(jnp.mean(jnp.square(q - y[None]), axis=-1))
    else:
        loss = 0.5 * jnp.mean(jnp.square(q - y))
    return loss, {"critic_loss": loss, "q_mean": jnp.mean(q), "target_mean": jnp.mean(y)}


def actor_loss(actor_params, networks: DDPGNetworks, norm, critic_params, batch: Transition) -> tuple[jax.Array, dict]:
    """``-mean Q(s, mu(s))`` (Q1 of twin critics, as TD3)."""
    a = networks.actor_apply(norm, actor_params, batch.obs)
    q = networks.critic_apply(norm, critic_params, batch.obs, a)
    if networks.twin:
        q = q[0]
    loss = -jnp.mean(q)
    return loss, {"actor_loss": loss, "action_abs_mean": jnp.mean(jnp.abs(a))}


def make_losses(networks: DDPGNetworks, discount: Any, reward_scale: Any = 1.0, smoothing: bool = False,
                policy_noise: Any = 0.0, noise_clip: Any = 0.5) -> tuple[Callable, Callable]:
    """``(critic_loss, actor_loss)`` with the hyper-parameters bound (constants, or one training's traced values):

    * ``critic_loss(critic_params, norm, target_actor_params, target_critic_params, batch, key=None)``; with
      ``smoothing`` the ``key`` draws TD3's target policy smoothing (``policy_noise``, ``noise_clip``);
    * ``actor_loss(actor_params, norm, critic_params, batch)``.

    Each returns ``(loss, info)``."""

    def critic(critic_params, norm, target_actor_params, target_critic_params, batch: Transition, key=None):
        return critic_loss(critic_params, networks, norm, target_actor_params, target_critic_params, batch, discount,
                           reward_scale, key if smoothing else None, policy_noise, noise_clip)

    def actor(actor_params, norm, critic_params, batch: Transition):
        return actor_loss(actor_params, networks, norm, critic_params, batch)

    return critic, actor


def polyak(target, online, tau: float):
    """``target <- (1 - tau) target + tau online``, leaf by leaf.

    This is ``optax.incremental_update(online, target, tau)`` but for the order of the sum, which XLA's fused
    multiply-add rounds differently in the last bit (measured: different training states after one update);
    kept so that a seed trains as it did."""
    return jax.tree.map(lambda t, o: (1.0 - tau) * t + tau * o, target, online)
