"""Exploration noise, drawn independently for every action dimension of every walker.

* ``gaussian``: ``eps = sigma * N(0, I)`` each step.
* ``ou`` (Ornstein-Uhlenbeck, MATLAB's default for DDPG): ``x <- x + theta (mu - x) dt + sigma sqrt(dt) N(0, I)``,
  one state per walker and action dimension, set back to ``mu`` when that walker's episode ends.

The state is a pytree (:class:`NoiseState`), so the noise runs inside jit/scan/vmap. Noise is in the actor's
units (the action space [-1, 1]).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct


@dataclasses.dataclass(frozen=True)
class NoiseConfig:
    kind: str = "ou"  # "ou" | "gaussian" | "none"
    sigma: float = 0.3  # standard deviation (gaussian), or of the OU increment per sqrt(s)
    theta: float = 0.15  # OU mean attraction (1/s)
    mu: float = 0.0  # OU mean
    dt: float = 1.0  # OU time step in the units theta is given in (1.0: per agent step, as MATLAB's Ts=1)
    sigma_decay: float = 0.0  # per epoch: sigma_e = max(sigma_min, sigma * (1 - sigma_decay) ** epoch)
    sigma_min: float = 0.0


@struct.dataclass
class NoiseState:
    x: jax.Array  # [..., action_size] OU state (zeros for gaussian)


def init_noise(cfg: NoiseConfig, batch_shape: tuple[int, ...], action_size: int) -> NoiseState:
    return NoiseState(x=jnp.full((*batch_shape, action_size), cfg.mu if cfg.kind == "ou" else 0.0, jnp.float32))


def sample(cfg: NoiseConfig, state: NoiseState, key: jax.Array, sigma: jax.Array | float | None = None) -> tuple[NoiseState, jax.Array]:
    """Advance the noise one step; returns (new state, noise of the state's shape)."""
    s = cfg.sigma if sigma is None else sigma
    eps = jax.random.normal(key, state.x.shape, state.x.dtype)
    if cfg.kind == "gaussian":
        return state, s * eps
    if cfg.kind == "ou":
        x = state.x + cfg.theta * (cfg.mu - state.x) * cfg.dt + s * jnp.sqrt(cfg.dt) * eps
        return NoiseState(x=x), x
    if cfg.kind == "none":
        return state, jnp.zeros_like(state.x)
    raise ValueError(f"ddpg.noise.kind must be 'ou', 'gaussian' or 'none', got {cfg.kind!r}")


def reset_where(cfg: NoiseConfig, state: NoiseState, done: jax.Array) -> NoiseState:
    """Set the OU state of walkers whose episode ended (``done`` [...]) back to ``mu``."""
    mu = cfg.mu if cfg.kind == "ou" else 0.0
    return NoiseState(x=jnp.where(done[..., None] > 0, jnp.full_like(state.x, mu), state.x))
