"""Ornstein-Uhlenbeck action noise with an annealed scale (the paper's 'SAC + noise').

dx = theta * (0 - x) dt + sigma * sqrt(dt) * N(0, 1); the scale sigma decays linearly from
sigma_start to sigma_end over `anneal_steps` env steps ("gradually adjusting it", paper 3.2.1).
Pure functions over a per-env state, so they vmap and scan like everything else.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

from envs.config_util import check_positive_int, check_range


@dataclasses.dataclass(frozen=True)
class OUConfig:
    theta: float = 0.15
    sigma_start: float = 0.3
    sigma_end: float = 0.05
    anneal_steps: int = 1_000_000
    dt: float = 1.0

    def __post_init__(self):
        check_range("noise.theta", self.theta, 0.0, low_inclusive=False)
        check_range("noise.sigma_start", self.sigma_start, 0.0)
        check_range("noise.sigma_end", self.sigma_end, 0.0)
        check_positive_int("noise.anneal_steps", self.anneal_steps)
        check_range("noise.dt", self.dt, 0.0, low_inclusive=False)


def sigma(config: OUConfig, step: jax.Array) -> jax.Array:
    """Noise scale at env step `step`: linear from sigma_start to sigma_end, then constant."""
    fraction = jnp.clip(step / config.anneal_steps, 0.0, 1.0)
    return config.sigma_start + fraction * (config.sigma_end - config.sigma_start)


def step(config: OUConfig, noise: jax.Array, key: jax.Array, env_step: jax.Array) -> jax.Array:
    """Next OU sample [A] from the current one [A]."""
    drift = -config.theta * noise * config.dt
    diffusion = sigma(config, env_step) * jnp.sqrt(config.dt) * jax.random.normal(key, noise.shape)
    return noise + drift + diffusion


def perturb(action: jax.Array, noise: jax.Array) -> jax.Array:
    """Adds the noise to a policy action and keeps it in the action box [-1, 1]."""
    return jnp.clip(action + noise, -1.0, 1.0)
