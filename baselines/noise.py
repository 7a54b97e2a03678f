"""Ornstein-Uhlenbeck action noise with an annealed scale (the paper's 'SAC + noise').

dx = theta * (0 - x) dt + sigma * sqrt(dt) * N(0, 1); the scale sigma decays linearly from
sigma_start to sigma_end over `anneal_steps` env steps ("gradually adjusting it", paper 3.2.1).
Pure functions over a per-env state, so they vmap and scan like everything else; `training_wrap`
puts them into brax's training env (a wrapper between the (randomized) vmap and the episodes).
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


EXECUTED_ACTION = "ou_executed_action"   # the info key of the action the env ran (policy + noise)


def training_wrap(config: OUConfig):
    """brax's `envs.training.wrap` with an OU-noise layer right after the (randomized) vmap:
    a `wrap_env_fn(env, episode_length, action_repeat, randomization_fn)` for brax's trainers
    and the loops (baselines/agents/sac_loop.py).

    The noise state lives in the env state's info, per env [num_envs]: the OU sample
    (ou_noise [num_envs, A]), its key chain (ou_key) and the run's env-step count that sets
    the annealed scale (ou_env_steps, int32: the same count in every env, num_envs per inner
    step). So a run state saved with the envs continues the noise where it was, and brax's
    auto-reset (which resets only physics and observations) never restarts it.
    """
    from brax.envs.base import Wrapper
    from brax.envs.wrappers import training as wrappers
    advance = step   # the module's OU step (inside the class, `step` is the wrapper's method name)

    class OUNoise(Wrapper):
        def reset(self, rng):
            state = self.env.reset(rng)
            envs = rng.shape[0]
            state.info["ou_noise"] = jnp.zeros((envs, self.env.action_size))
            state.info["ou_key"] = jax.random.split(rng[0], envs)
            state.info["ou_env_steps"] = jnp.zeros(envs, jnp.int32)
            state.info[EXECUTED_ACTION] = jnp.zeros((envs, self.env.action_size))
            return state

        def step(self, state, action):
            keys = jax.vmap(jax.random.split)(state.info["ou_key"])
            steps = state.info["ou_env_steps"]
            sample = jax.vmap(lambda x, k, t: advance(config, x, k, t))(state.info["ou_noise"], keys[:, 1], steps)
            executed = perturb(action, sample)
            state = self.env.step(state, executed)
            # What the env ran, for the replay buffer: an off-policy learner must learn from
            # the action taken (policy + noise), not the one the policy proposed.
            state.info.update(ou_noise=sample, ou_key=keys[:, 0], ou_env_steps=steps + sample.shape[0],
                              **{EXECUTED_ACTION: executed})
            return state

    def wrap(env, episode_length, action_repeat, randomization_fn=None):
        env = (wrappers.DomainRandomizationVmapWrapper(env, randomization_fn) if randomization_fn
               else wrappers.VmapWrapper(env))
        env = OUNoise(env)
        env = wrappers.EpisodeWrapper(env, episode_length, action_repeat)
        return wrappers.AutoResetWrapper(env)
    return wrap
