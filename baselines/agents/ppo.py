"""brax PPO as a baseline agent: its defaults, networks, training arithmetic, resume seam and learner cost.

The functions take brax's own objects (networks, parameters, trainer arguments); nothing
here knows which method (plain PPO) or which env it serves.
"""

from __future__ import annotations

import functools
from typing import Dict, Tuple

import jax
import optax

NAME = "ppo"

# MuJoCo Playground's PandaPickCube PPO settings as the starting point (num_envs 2048,
# unroll 10, 32 minibatches x 4 updates, discount 0.97, lr 1e-3, entropy 2e-2).
DEFAULTS: Dict = dict(num_timesteps=20_000_000, num_envs=2048, episode_length=500, unroll_length=10,
                      batch_size=512, num_minibatches=32, num_updates_per_batch=4, discounting=0.97,
                      learning_rate=1e-3, entropy_cost=2e-2, reward_scaling=1.0,
                      normalize_observations=True, num_evals=5, action_repeat=1, max_grad_norm=1.0)

# brax's make_ppo_networks arguments a run may set (hyperparameters["network"]).
NETWORK_ARGUMENTS = ("policy_hidden_layer_sizes", "value_hidden_layer_sizes", "init_noise_std")


def trainer():
    from brax.training.agents.ppo import train
    return train


def network_factory(network: Dict):
    """brax's make_ppo_networks with `network`'s (checked) arguments bound."""
    from brax.training.agents.ppo import networks as ppo_networks
    return functools.partial(ppo_networks.make_ppo_networks, **network)


def inference_fn(nets):
    from brax.training.agents.ppo import networks as ppo_networks
    return ppo_networks.make_inference_fn(nets)


def init_params(nets, key: jax.Array) -> Dict:
    """The policy and value parameters as ppo.train initializes them."""
    k_policy, k_value = jax.random.split(key)
    return {"policy": nets.policy_network.init(k_policy), "value": nets.value_network.init(k_value)}


def trained_params(init: Dict) -> Tuple:
    """The parameter tuple ppo.train returns: (normalizer, policy, value)."""
    return init["normalizer"], init["policy"], init["value"]


def training_plan(hyper: Dict) -> Dict:
    """brax PPO's env steps for `hyper`: whole iterations of batch_size x unroll_length x
    num_minibatches x action_repeat env steps, ceil(T / (epochs x iteration)) per epoch."""
    from envs.config_util import fail
    requested = int(hyper["num_timesteps"])
    epochs = max(int(hyper.get("num_evals", 1)) - 1, 1)
    repeat = int(hyper.get("action_repeat", 1))
    per_iteration = int(hyper["batch_size"]) * int(hyper["unroll_length"]) * int(hyper["num_minibatches"]) * repeat
    if (int(hyper["batch_size"]) * int(hyper["num_minibatches"])) % int(hyper["num_envs"]):
        fail("num_envs", hyper["num_envs"], f"must divide batch_size x num_minibatches = "
             f"{hyper['batch_size']} x {hyper['num_minibatches']} (brax PPO collects whole unrolls of every env)")
    if requested < per_iteration:
        fail("timesteps", requested, f"is less than one PPO iteration: batch_size {hyper['batch_size']} x "
             f"unroll_length {hyper['unroll_length']} x num_minibatches {hyper['num_minibatches']} x action_repeat "
             f"{repeat} = {per_iteration:,} env steps, which brax would train in {epochs} evaluation epoch(s) "
             f"anyway ({epochs * per_iteration:,} steps). Ask for at least that, or shrink batch_size or "
             "num_minibatches (--set)")
    resets = max(int(hyper.get("num_resets_per_eval", 0)), 1)
    per_epoch = -(-requested // (epochs * per_iteration * resets))
    iterations = epochs * per_epoch * resets
    return {"env_steps_per_iteration": per_iteration, "iterations": iterations,
            "env_steps": iterations * per_iteration, "prefill_env_steps": 0}


def make_loop(method, env, hyper: Dict, seed: int):
    """The run's loop (baselines/agents/ppo_loop.py) with the env's own domain randomization."""
    from baselines.agents import episodes, ppo_loop
    # hyper["fresh_episodes"] (ours, not brax's; default off): every finished training episode
    # starts afresh, drawing its goal and disturbance again (episodes.py), where brax's wrap
    # restarts each env from its first state with the draws of the run's start.
    return ppo_loop.Loop(env, hyper, seed, plan=training_plan(hyper),
                         network_factory=network_factory(hyper.get("network") or {}),
                         randomization_fn=env.brax_randomization_fn(),
                         wrap_env_fn=episodes.fresh_episodes_wrap if hyper.get("fresh_episodes") else None)


def learner_update_flops(nets, params: Dict, hyper: Dict, observation_size: int, action_size: int
                         ) -> Tuple[float, int]:
    """FLOPs of one update (brax's PPO loss, its gradient and the Adam step on one minibatch)
    and how many updates ppo.train makes with `hyper`."""
    from brax.training.agents.ppo import losses as ppo_losses
    from baselines import flops
    env_steps = int(hyper["num_timesteps"])
    unroll, minibatch = int(hyper["unroll_length"]), int(hyper["batch_size"])
    data = flops.zero_transitions(observation_size, action_size, (minibatch, unroll),
                                  nets.parametric_action_distribution.param_size)
    both = ppo_losses.PPONetworkParams(policy=params["policy"], value=params["value"])
    adam = optax.adam(1e-3)

    def update(p, opt_state, data, k):
        grads = jax.grad(lambda q: ppo_losses.compute_ppo_loss(q, params["normalizer"], data, k, nets)[0])(p)
        step, opt_state = adam.update(grads, opt_state)
        return optax.apply_updates(p, step), opt_state
    per_update = flops.of_call(update, both, adam.init(both), data, jax.random.PRNGKey(1))
    env_steps_per_training_step = minibatch * unroll * int(hyper["num_minibatches"]) * int(hyper.get("action_repeat", 1))
    updates = (env_steps // env_steps_per_training_step) * int(hyper["num_updates_per_batch"]) * int(hyper["num_minibatches"])
    return per_update, int(updates)
