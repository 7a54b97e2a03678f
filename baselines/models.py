"""The RL baselines' networks as brax builds them: parameter templates, loading a trained
policy back for evaluation, the harness's policy wrapper and the training FLOP estimate.

Everything here is brax's own code (ppo/sac `networks`, `losses`, `running_statistics`,
optax's Adam), assembled the way `ppo.train`/`sac.train` assemble it with their default
network factories, so a template has exactly the layout training returned. What differs
between PPO and SAC comes from the method's agent (baselines/agents/); nothing here
compares a method's name.
"""

from __future__ import annotations

import json
import os
from typing import Callable, Dict, Tuple

import jax
import jax.numpy as jnp

from baselines.methods import Method


def check_network(method: Method, network: Dict) -> Dict:
    """`network` (factory arguments) checked against what brax's factory for `method` takes;
    sizes become tuples. A wrong key or size fails here, before anything compiles."""
    from envs.config_util import fail
    allowed = method.agent.NETWORK_ARGUMENTS
    out = {}
    for key, value in (network or {}).items():
        if key not in allowed:
            fail(f"network.{key}", value, f"is not a {method.agent.NAME.upper()} network argument; allowed: "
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


def network_factory(method: Method, network: Dict):
    """brax's make_ppo_networks / make_sac_networks with `network`'s arguments bound."""
    return method.agent.network_factory(check_network(method, network))


def networks(method: Method, observation_size: int, action_size: int, normalize_observations: bool = True,
             network: Dict | None = None):
    """brax's PPONetworks or SACNetworks for `method`, as its trainer builds them with
    `network_factory(method, network)` (brax's defaults when `network` is empty)."""
    from brax.training.acme import running_statistics
    normalize = running_statistics.normalize if normalize_observations else (lambda x, y: x)
    return network_factory(method, network or {})(observation_size, action_size, preprocess_observations_fn=normalize)


def inference_fn(method: Method, nets):
    """brax's make_policy(params, deterministic) for `method`'s networks."""
    return method.agent.inference_fn(nets)


def _init_all(method: Method, nets, observation_size: int, key: jax.Array) -> Dict:
    """Every parameter set training holds: normalizer, policy, value (PPO) or q (SAC)."""
    from brax.training.acme import specs
    from brax.training.acme import running_statistics
    normalizer = running_statistics.init_state(specs.Array((observation_size,), jnp.dtype("float32")))
    return {"normalizer": normalizer, **method.agent.init_params(nets, key)}


def params_template(method: Method, observation_size: int, action_size: int, normalize_observations: bool = True,
                    network: Dict | None = None):
    """Zero-cost (abstract) pytree shaped like the params `train` returns for `method`:
    (normalizer, policy, value) for PPO, (normalizer, policy) for SAC."""
    nets = networks(method, observation_size, action_size, normalize_observations, network)
    init = jax.eval_shape(lambda k: _init_all(method, nets, observation_size, k), jax.random.PRNGKey(0))
    return method.agent.trained_params(init)


def policy_for_evaluation(make_policy: Callable, params, deterministic: bool = True):
    """Wraps a brax inference function as the harness's per-env `policy(model, state, key)`.

    A jax.tree_util.Partial over `params`: the harness passes it to its compiled program as
    an argument, so the parameters are inputs (policies of one network shape share a program).
    """
    def policy(params, model, env_state, key):
        key, sample_key = jax.random.split(key)
        action, _ = make_policy(params, deterministic=deterministic)(env_state.obs, sample_key)
        return action, key
    return jax.tree_util.Partial(policy, params)


def param_bytes(params) -> int:
    """Bytes of a policy's parameters as stored (float32 arrays)."""
    return int(sum(x.size * x.dtype.itemsize for x in jax.tree_util.tree_leaves(params)
                   if hasattr(x, "dtype")))


def load_policy(run_dir: str, env) -> Tuple[Callable, Callable, Dict]:
    """A trained baseline from its `netaif baseline METHOD --out run_dir` folder.

    Returns (policy, init_policy_state, summary): the shared harness's per-env
    `policy(model, env_state, key) -> (action, key)` (deterministic: the distribution's mode),
    its state initializer, and the run's summary.json. Refuses a folder whose checkpoint was
    trained for another method, observation or action size.
    """
    from envs.config_util import ConfigError
    from netaif_jax import checkpoint
    from baselines import methods
    with open(os.path.join(run_dir, "summary.json")) as f:
        summary = json.load(f)
    name = summary["method"]
    if name not in methods.RL_NAMES:
        raise ConfigError(f"{run_dir!r} holds a {name!r} run, which has no trained policy to load")
    method = methods.get(name)
    hyper = summary["config"]["hyperparameters"]
    normalize = bool(hyper.get("normalize_observations", True))
    network = hyper.get("network", {})
    template = params_template(method, env.observation_size, env.action_size, normalize, network)
    params, _ = checkpoint.restore_policy(os.path.join(run_dir, "policy_checkpoint"), template)
    make_policy = inference_fn(method, networks(method, env.observation_size, env.action_size, normalize, network))
    return policy_for_evaluation(make_policy, params), (lambda key: key), summary


def training_flops(method: Method, hyper: Dict, observation_size: int, action_size: int) -> Dict:
    """XLA's estimate of the learner's FLOPs over a whole training run (physics excluded).

    Counted the way the paper's Table 2 can be compared with NetAIF's figure (which counts
    the network, not the physics): per env step, one policy inference on the observation;
    per update, brax's loss, its gradient and the Adam step on one minibatch, times the
    number of updates `train` makes with these hyperparameters. Naive pre-fusion counts.
    Returns per_env_step_flops, per_update_flops, env_steps, updates, total_flops, tflops.
    """
    from baselines import flops
    nets = networks(method, observation_size, action_size, hyper.get("normalize_observations", True),
                    hyper.get("network", {}))
    params = _init_all(method, nets, observation_size, jax.random.PRNGKey(0))
    env_steps = int(hyper["num_timesteps"])
    batch = int(hyper["num_envs"])

    def inference(obs, k):  # one control step of every env
        logits = nets.policy_network.apply(params["normalizer"], params["policy"], obs)
        return nets.parametric_action_distribution.sample(logits, k)
    per_env_step = flops.of_call(inference, jnp.zeros((batch, observation_size)), jax.random.PRNGKey(1)) / batch
    per_update, updates = method.agent.learner_update_flops(nets, params, hyper, observation_size, action_size)
    total = env_steps * per_env_step + updates * per_update
    return {"per_env_step_flops": per_env_step, "per_update_flops": per_update, "env_steps": env_steps,
            "updates": int(updates), "total_flops": total, "tflops": total / 1e12,
            "note": "XLA cost-analysis estimate (naive, pre-fusion) of the learner: policy inference per "
                    "env step + loss/gradient/Adam per update; physics excluded, as in NetAIF's count"}
