"""Brax PPO and SAC on the valve env, used directly (no copy of the env, no wrapper of ours).

Domain randomization goes through brax's `randomization_fn` with the env's own case
function (envs/valve/randomization.py). Defaults start from MuJoCo Playground's
manipulation settings, scaled down where the CPU tests need it; the values used are
returned so the summary records them.
"""

from __future__ import annotations

import functools
import time
from typing import Callable, Dict, Tuple

import jax

from baselines import compat

compat.install()  # brax 0.14.2 calls jax.device_put_replicated, removed in jax 0.10

# MuJoCo Playground's PandaPickCube PPO settings as the starting point (num_envs 2048,
# unroll 10, 32 minibatches x 4 updates, discount 0.97, lr 1e-3, entropy 2e-2).
PPO_DEFAULTS: Dict = dict(num_timesteps=20_000_000, num_envs=2048, episode_length=500, unroll_length=10,
                          batch_size=512, num_minibatches=32, num_updates_per_batch=4, discounting=0.97,
                          learning_rate=1e-3, entropy_cost=2e-2, reward_scaling=1.0,
                          normalize_observations=True, num_evals=5, action_repeat=1, max_grad_norm=1.0)
SAC_DEFAULTS: Dict = dict(num_timesteps=5_000_000, num_envs=128, episode_length=500, batch_size=256,
                          grad_updates_per_step=8, discounting=0.97, learning_rate=1e-3, reward_scaling=1.0,
                          normalize_observations=True, num_evals=5, action_repeat=1, min_replay_size=8192,
                          max_replay_size=1_048_576)


def train(method: str, env, seed: int, overrides: Dict, progress: Callable | None = None
          ) -> Tuple[Callable, object, Dict, float]:
    """Trains `method` ('ppo' or 'sac') on `env`. Returns (make_policy, params, hyperparameters, wall_s)."""
    if method == "ppo":
        from brax.training.agents.ppo import train as trainer
        hyper = {**PPO_DEFAULTS, **overrides}
    elif method == "sac":
        from brax.training.agents.sac import train as trainer
        hyper = {**SAC_DEFAULTS, **overrides}
    else:
        raise ValueError(f"unknown RL method {method!r}; allowed: 'ppo', 'sac'")
    start = time.perf_counter()
    make_policy, params, _ = trainer.train(
        environment=env, seed=seed, randomization_fn=env.brax_randomization_fn(),
        progress_fn=progress or (lambda *_: None), **hyper)
    return make_policy, params, hyper, time.perf_counter() - start


def policy_for_evaluation(make_policy: Callable, params, deterministic: bool = True):
    """Wraps a brax inference function as the harness's per-env `policy(model, state, key)`."""
    inference = make_policy(params, deterministic=deterministic)

    def policy(model, env_state, key):
        key, sample_key = jax.random.split(key)
        action, _ = inference(env_state.obs, sample_key)
        return action, key
    return policy


def param_bytes(params) -> int:
    """Bytes of a policy's parameters as stored (float32 arrays)."""
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(params)
                   if hasattr(x, "dtype")))


identity_key = functools.partial(lambda key: key)
