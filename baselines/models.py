"""The RL baselines' networks as brax builds them: parameter templates, loading a trained
policy back for evaluation, and the training FLOP estimate.

Everything here is brax's own code (ppo/sac `networks`, `losses`, `running_statistics`,
optax's Adam), assembled the way `ppo.train`/`sac.train` assemble it with their default
network factories, so a template has exactly the layout training returned.
"""

from __future__ import annotations

import json
import os
from typing import Callable, Dict, Tuple

import jax
import jax.numpy as jnp
import optax

PPO_FAMILY = ("ppo",)
SAC_FAMILY = ("sac", "sac-noise", "sac-her", "sac-her-noise")


# brax's network-factory arguments a run may set (hyperparameters["network"]); the rest keep
# brax's defaults. Sizes are lists of hidden widths.
NETWORK_ARGUMENTS = {
    "ppo": ("policy_hidden_layer_sizes", "value_hidden_layer_sizes", "init_noise_std"),
    "sac": ("hidden_layer_sizes", "init_noise_std", "policy_network_layer_norm", "q_network_layer_norm"),
}


def _family(method: str) -> str:
    if method in PPO_FAMILY:
        return "ppo"
    if method in SAC_FAMILY:
        return "sac"
    raise ValueError(f"unknown RL method {method!r}; allowed: {', '.join(PPO_FAMILY + SAC_FAMILY)}")


def check_network(method: str, network: Dict) -> Dict:
    """`network` (factory arguments) checked against what brax's factory for `method` takes;
    sizes become tuples. A wrong key or size fails here, before anything compiles."""
    from envs.config_util import fail
    allowed = NETWORK_ARGUMENTS[_family(method)]
    out = {}
    for key, value in (network or {}).items():
        if key not in allowed:
            fail(f"network.{key}", value, f"is not a {_family(method).upper()} network argument; allowed: "
                 f"{', '.join(allowed)}")
        if key.endswith("layer_sizes"):
            if (not isinstance(value, (list, tuple)) or not value
                    or not all(isinstance(v, int) and not isinstance(v, bool) and v > 0 for v in value)):
                fail(f"network.{key}", value, "must be a non-empty list of positive integers (hidden widths)")
            value = tuple(value)
        elif key == "init_noise_std" and not (isinstance(value, (int, float)) and value > 0):
            fail(f"network.{key}", value, "must be a positive number")
        out[key] = value
    return out


def network_factory(method: str, network: Dict):
    """brax's make_ppo_networks / make_sac_networks with `network`'s arguments bound."""
    import functools
    if _family(method) == "ppo":
        from brax.training.agents.ppo import networks as ppo_networks
        return functools.partial(ppo_networks.make_ppo_networks, **check_network(method, network))
    from brax.training.agents.sac import networks as sac_networks
    return functools.partial(sac_networks.make_sac_networks, **check_network(method, network))


def networks(method: str, observation_size: int, action_size: int, normalize_observations: bool = True,
             network: Dict | None = None):
    """brax's PPONetworks or SACNetworks for `method`, as its trainer builds them with
    `network_factory(method, network)` (brax's defaults when `network` is empty)."""
    from brax.training.acme import running_statistics
    normalize = running_statistics.normalize if normalize_observations else (lambda x, y: x)
    return network_factory(method, network or {})(observation_size, action_size, preprocess_observations_fn=normalize)


def _init_all(method: str, nets, observation_size: int, key: jax.Array) -> Dict:
    """Every parameter set training holds: normalizer, policy, value (PPO) or q (SAC)."""
    from brax.training.acme import specs
    from brax.training.acme import running_statistics
    k_policy, k_other = jax.random.split(key)
    out = {"normalizer": running_statistics.init_state(specs.Array((observation_size,), jnp.dtype("float32"))),
           "policy": nets.policy_network.init(k_policy)}
    if method in PPO_FAMILY:
        out["value"] = nets.value_network.init(k_other)
    else:
        out["q"] = nets.q_network.init(k_other)
    return out


def params_template(method: str, observation_size: int, action_size: int, normalize_observations: bool = True,
                    network: Dict | None = None):
    """Zero-cost (abstract) pytree shaped like the params `train` returns for `method`:
    (normalizer, policy, value) for PPO, (normalizer, policy) for SAC."""
    nets = networks(method, observation_size, action_size, normalize_observations, network)
    init = jax.eval_shape(lambda k: _init_all(method, nets, observation_size, k), jax.random.PRNGKey(0))
    if method in PPO_FAMILY:
        return init["normalizer"], init["policy"], init["value"]
    return init["normalizer"], init["policy"]


def load_policy(run_dir: str, env) -> Tuple[Callable, Callable, Dict]:
    """A trained baseline from its `netaif baseline METHOD --out run_dir` folder.

    Returns (policy, init_policy_state, summary): the shared harness's per-env
    `policy(model, env_state, key) -> (action, key)` (deterministic: the distribution's mode),
    its state initializer, and the run's summary.json. Refuses a folder whose checkpoint was
    trained for another method, observation or action size.
    """
    from envs.config_util import ConfigError
    from netaif_jax import checkpoint
    from baselines import rl
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    method = summary["method"]
    if method not in PPO_FAMILY + SAC_FAMILY:
        raise ConfigError(f"{run_dir!r} holds a {method!r} run, which has no trained policy to load")
    hyper = summary["config"]["hyperparameters"]
    normalize = bool(hyper.get("normalize_observations", True))
    network = hyper.get("network", {})
    template = params_template(method, env.observation_size, env.action_size, normalize, network)
    params, _ = checkpoint.restore_policy(os.path.join(run_dir, "policy_checkpoint"), template)
    make_policy = inference_fn(method, networks(method, env.observation_size, env.action_size, normalize, network))
    return rl.policy_for_evaluation(make_policy, params), (lambda key: key), summary


def inference_fn(method: str, nets):
    """brax's make_policy(params, deterministic) for `method`'s networks."""
    if _family(method) == "ppo":
        from brax.training.agents.ppo import networks as ppo_networks
        return ppo_networks.make_inference_fn(nets)
    from brax.training.agents.sac import networks as sac_networks
    return sac_networks.make_inference_fn(nets)


def _flops(fn, *args) -> float:
    """XLA's FLOP estimate of one call of `fn(*args)` (naive, pre-fusion; scans counted once)."""
    from netaif_jax.metrics import compiled_flops
    return compiled_flops(jax.jit(fn).lower(*args).compile())


def _transitions(observation_size: int, action_size: int, leading: Tuple[int, ...], distribution_size: int = 0):
    """Zero transitions [*leading] with the extras brax's PPO loss (distribution_size > 0) or
    SAC loss reads."""
    from brax.training.types import Transition
    zeros = lambda *tail: jnp.zeros(leading + tail)
    policy_extras = ({"log_prob": zeros(), "raw_action": zeros(action_size),
                      "distribution_params": zeros(distribution_size)} if distribution_size else {})
    return Transition(observation=zeros(observation_size), action=zeros(action_size), reward=zeros(),
                      discount=jnp.ones(leading), next_observation=zeros(observation_size),
                      extras={"state_extras": {"truncation": zeros()}, "policy_extras": policy_extras})


def training_flops(method: str, hyper: Dict, observation_size: int, action_size: int) -> Dict:
    """XLA's estimate of the learner's FLOPs over a whole training run (physics excluded).

    Counted the way the paper's Table 2 can be compared with NetAIF's figure (which counts
    the network, not the physics): per env step, one policy inference on the observation;
    per update, brax's loss, its gradient and the Adam step on one minibatch, times the
    number of updates `train` makes with these hyperparameters. Naive pre-fusion counts.
    Returns per_env_step_flops, per_update_flops, env_steps, updates, total_flops, tflops.
    """
    from brax.training.agents.ppo import losses as ppo_losses
    from brax.training.agents.sac import losses as sac_losses
    nets = networks(method, observation_size, action_size, hyper.get("normalize_observations", True),
                    hyper.get("network", {}))
    params = _init_all(method, nets, observation_size, jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    env_steps = int(hyper["num_timesteps"])
    ppo = method in PPO_FAMILY
    batch = int(hyper["num_envs"])

    def inference(obs, k):  # one control step of every env
        logits = nets.policy_network.apply(params["normalizer"], params["policy"], obs)
        return nets.parametric_action_distribution.sample(logits, k)
    per_env_step = _flops(inference, jnp.zeros((batch, observation_size)), key) / batch

    adam = optax.adam(1e-3)
    if ppo:
        unroll, minibatch = int(hyper["unroll_length"]), int(hyper["batch_size"])
        data = _transitions(observation_size, action_size, (minibatch, unroll),
                            nets.parametric_action_distribution.param_size)
        both = ppo_losses.PPONetworkParams(policy=params["policy"], value=params["value"])

        def update(p, opt_state, data, k):
            grads = jax.grad(lambda q: ppo_losses.compute_ppo_loss(q, params["normalizer"], data, k, nets)[0])(p)
            step, opt_state = adam.update(grads, opt_state)
            return optax.apply_updates(p, step), opt_state
        per_update = _flops(update, both, adam.init(both), data, key)
        env_steps_per_training_step = minibatch * unroll * int(hyper["num_minibatches"]) * int(hyper.get("action_repeat", 1))
        updates = (env_steps // env_steps_per_training_step) * int(hyper["num_updates_per_batch"]) * int(hyper["num_minibatches"])
    else:
        alpha_loss, critic_loss, actor_loss = sac_losses.make_losses(
            nets, reward_scaling=hyper.get("reward_scaling", 1.0), discounting=hyper["discounting"],
            action_size=action_size)
        data = _transitions(observation_size, action_size, (int(hyper["batch_size"]),))
        log_alpha = jnp.zeros(())
        n, pi, q = params["normalizer"], params["policy"], params["q"]

        def update(log_alpha, pi, q, states, data, k):  # brax sac's sgd_step: alpha, critic, actor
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
        per_update = _flops(update, log_alpha, pi, q, states, data, key)
        prefill = -(-int(hyper.get("min_replay_size", 0)) // batch) * batch
        updates = max(env_steps - prefill, 0) // batch * int(hyper["grad_updates_per_step"])
    total = env_steps * per_env_step + updates * per_update
    return {"per_env_step_flops": per_env_step, "per_update_flops": per_update, "env_steps": env_steps,
            "updates": int(updates), "total_flops": total, "tflops": total / 1e12,
            "note": "XLA cost-analysis estimate (naive, pre-fusion) of the learner: policy inference per "
                    "env step + loss/gradient/Adam per update; physics excluded, as in NetAIF's count"}
