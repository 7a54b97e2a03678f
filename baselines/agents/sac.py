"""brax SAC as a baseline agent: its defaults, networks, training arithmetic, training loop and learner cost.

The SAC variants (HER relabelling, OU noise) are options of the method (baselines/methods.py),
not of the agent: they all train through the functions here.
"""

from __future__ import annotations

import functools
from typing import Dict, Tuple

import jax
import optax

NAME = "sac"

DEFAULTS: Dict = dict(num_timesteps=5_000_000, num_envs=128, episode_length=500, batch_size=256,
                      grad_updates_per_step=8, discounting=0.97, learning_rate=1e-3, reward_scaling=1.0,
                      normalize_observations=True, num_evals=5, action_repeat=1, min_replay_size=8192,
                      max_replay_size=1_048_576)

# brax's make_sac_networks arguments a run may set (hyperparameters["network"]).
NETWORK_ARGUMENTS = ("hidden_layer_sizes", "init_noise_std", "policy_network_layer_norm", "q_network_layer_norm")


def trainer():
    from brax.training.agents.sac import train
    return train


def network_factory(network: Dict):
    """brax's make_sac_networks with `network`'s (checked) arguments bound."""
    from brax.training.agents.sac import networks as sac_networks
    return functools.partial(sac_networks.make_sac_networks, **network)


def inference_fn(nets):
    from brax.training.agents.sac import networks as sac_networks
    return sac_networks.make_inference_fn(nets)


def init_params(nets, key: jax.Array) -> Dict:
    """The policy and q parameters as sac.train initializes them."""
    k_policy, k_q = jax.random.split(key)
    return {"policy": nets.policy_network.init(k_policy), "q": nets.q_network.init(k_q)}


def trained_params(init: Dict) -> Tuple:
    """The parameter tuple sac.train returns: (normalizer, policy)."""
    return init["normalizer"], init["policy"]


def training_plan(hyper: Dict) -> Dict:
    """brax SAC's env steps for `hyper`: a prefill of min_replay_size (whole batches of
    num_envs), then whole iterations of num_envs x action_repeat env steps per epoch."""
    from envs.config_util import fail
    requested = int(hyper["num_timesteps"])
    epochs = max(int(hyper.get("num_evals", 1)) - 1, 1)
    repeat = int(hyper.get("action_repeat", 1))
    per_iteration = int(hyper["num_envs"]) * repeat
    prefill = -(-int(hyper["min_replay_size"]) // int(hyper["num_envs"])) * per_iteration
    if requested < prefill + per_iteration:
        fail("timesteps", requested, f"is less than SAC's replay prefill plus one iteration: min_replay_size "
             f"{hyper['min_replay_size']} rounds to {prefill:,} prefill env steps, and one iteration is num_envs "
             f"{hyper['num_envs']} x action_repeat {repeat} = {per_iteration:,}. Ask for at least "
             f"{prefill + per_iteration:,}, or lower min_replay_size (--set)")
    per_epoch = -(-(requested - prefill) // (epochs * per_iteration))
    iterations = epochs * per_epoch
    return {"env_steps_per_iteration": per_iteration, "iterations": iterations,
            "env_steps": prefill + iterations * per_iteration, "prefill_env_steps": prefill}


def make_loop(method, env, hyper: Dict, seed: int):
    """The run's loop (baselines/agents/sac_loop.py) with brax's arithmetic and networks for
    `hyper` (its network already checked: rl.hyperparameters), the env's own domain
    randomization, and the method's options: HER (method.hindsight_relabelling: the replay
    buffer relabels every sampled batch, hyper["her_probability"] of it) and OU
    noise (method.ou_noise: the training envs' wrap adds annealed OU noise, hyper["ou_noise"]
    the OUConfig fields, and the buffer stores the executed, noisy action)."""
    from baselines import her, noise
    from baselines.agents import sac_loop
    # The options' own settings are ours, not brax trainer arguments.
    hyper = dict(hyper)
    probability = float(hyper.pop("her_probability", her.DEFAULT_PROBABILITY))
    ou = noise.OUConfig(**(hyper.pop("ou_noise", None) or {}))
    queue = (functools.partial(her.HindsightQueue, config=env.config, probability=probability)
             if method.hindsight_relabelling else None)
    return sac_loop.Loop(env, hyper, seed, plan=training_plan({**sac_loop.BRAX_DEFAULTS, **hyper}),
                         network_factory=network_factory(hyper.get("network") or {}),
                         randomization_fn=env.brax_randomization_fn(),
                         wrap_env_fn=noise.training_wrap(ou) if method.ou_noise else None,
                         replay_buffer_class=queue,
                         executed_action_key=noise.EXECUTED_ACTION if method.ou_noise else None)


def learner_update_flops(nets, params: Dict, hyper: Dict, observation_size: int, action_size: int
                         ) -> Tuple[float, int]:
    """FLOPs of one update (brax SAC's sgd_step: alpha, critic and actor losses, gradients and
    Adam steps on one batch) and how many updates sac.train makes with `hyper`."""
    import jax.numpy as jnp
    from brax.training.agents.sac import losses as sac_losses
    from baselines import flops
    adam = optax.adam(1e-3)
    alpha_loss, critic_loss, actor_loss = sac_losses.make_losses(
        nets, reward_scaling=hyper.get("reward_scaling", 1.0), discounting=hyper["discounting"],
        action_size=action_size)
    data = flops.zero_transitions(observation_size, action_size, (int(hyper["batch_size"]),))
    log_alpha = jnp.zeros(())
    n, pi, q = params["normalizer"], params["policy"], params["q"]

    def update(log_alpha, pi, q, states, data, k):
        def adam_step(loss, p, s, *args):
            grads = jax.grad(loss)(p, *args)
            step, s = adam.update(grads, s)
            return optax.apply_updates(p, step), s
        log_alpha, s0 = adam_step(alpha_loss, log_alpha, states[0], pi, n, data, k)
        alpha = jnp.exp(log_alpha)
        q, s1 = adam_step(critic_loss, q, states[1], pi, n, q, alpha, data, k)
        pi, s2 = adam_step(actor_loss, pi, states[2], n, q, alpha, data, k)
        return log_alpha, pi, q, (s0, s1, s2)
    states = (adam.init(log_alpha), adam.init(q), adam.init(pi))
    per_update = flops.of_call(update, log_alpha, pi, q, states, data, jax.random.PRNGKey(1))
    batch = int(hyper["num_envs"])
    env_steps = int(hyper["num_timesteps"])
    prefill = -(-int(hyper.get("min_replay_size", 0)) // batch) * batch
    updates = max(env_steps - prefill, 0) // batch * int(hyper["grad_updates_per_step"])
    return per_update, int(updates)
