"""A tiny pure-JAX brax Env for fast DDPG tests: drive a 1-D point mass to a random target.

obs = [x, v, target]; action a in [-1, 1] is an acceleration ``gain * a`` (gain in ``sys``, so it can be
randomised per walker or differ per training); reward = -(x - target)^2 - 0.1 v^2 per step. The walker
terminates (``done``) when |x| > ``limit``. An untrained, near-zero actor leaves x near 0 and earns about
-target^2 a step; a learned one reaches the target in a few steps.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, State
from flax import struct


@struct.dataclass
class ToySys:
    gain: jax.Array  # acceleration per unit action (m/s^2)


class PointMassEnv(Env):
    def __init__(self, gain: float = 2.0, dt: float = 0.1, limit: float = 3.0):
        self.sys = ToySys(gain=jnp.asarray(gain, jnp.float32))
        self.dt = dt
        self.limit = limit

    def reset(self, rng: jax.Array) -> State:
        k1, k2 = jax.random.split(rng)
        x = jax.random.uniform(k1, (), minval=-0.2, maxval=0.2)
        target = jax.random.choice(k2, jnp.array([-1.0, 1.0])) * jax.random.uniform(k1, (), minval=0.5, maxval=1.0)
        ps = jnp.stack([x, 0.0, target])
        zero = jnp.zeros(())
        return State(pipeline_state=ps, obs=ps, reward=zero, done=zero,
                     metrics={"distance": jnp.abs(x - target)}, info={})

    def step(self, state: State, action: jax.Array) -> State:
        x, v, target = state.pipeline_state
        acc = self.sys.gain * jnp.clip(action[0], -1.0, 1.0)
        v = v + acc * self.dt
        x = x + v * self.dt
        ps = jnp.stack([x, v, target])
        reward = -jnp.square(x - target) - 0.1 * jnp.square(v)
        done = (jnp.abs(x) > self.limit).astype(jnp.float32)
        return state.replace(pipeline_state=ps, obs=ps, reward=reward, done=done,
                             metrics={"distance": jnp.abs(x - target)})

    @property
    def observation_size(self) -> int:
        return 3

    @property
    def action_size(self) -> int:
        return 1

    @property
    def backend(self) -> str:
        return "none"


def gain_randomization(num_envs: int, gains=(1.5, 2.5)):
    """A brax-style randomization_fn: walker i gets gains[i % len(gains)]."""
    g = jnp.asarray(gains, jnp.float32)[jnp.arange(num_envs) % len(gains)]

    def fn(sys):
        return sys.replace(gain=g), ToySys(gain=0)

    return fn
