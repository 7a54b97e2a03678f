"""Brax PPO and SAC on the valve env, used directly (no copy of the env, no wrapper of ours).

Domain randomization goes through brax's `randomization_fn` with the env's own case
function (envs/valve/randomization.py). The method (baselines/methods.py) brings its brax
agent (defaults from MuJoCo Playground's manipulation settings, networks, trainer) and its
options (HER, OU noise); the values used are returned so the summary records them.
"""

from __future__ import annotations

import contextlib
import functools
import time
import types
from typing import Callable, Dict, Tuple

from baselines import compat, her, noise
from baselines.methods import Method

compat.install()  # brax 0.14.2 calls jax.device_put_replicated, removed in jax 0.10

def hyperparameters(method: Method, overrides: Dict) -> Dict:
    """The brax trainer arguments `train` uses: the method's defaults, then `overrides`."""
    hyper = {**method.defaults, **overrides}
    if hyper.get("network"):
        from baselines import models
        models.check_network(method, hyper["network"])  # names the field before anything compiles
    return hyper


def training_plan(method: Method, hyper: Dict) -> Dict:
    """How many env steps brax will train for `hyper`, by brax 0.14's own arithmetic.

    brax trains whole iterations per evaluation epoch, so num_timesteps is rounded *up*:
    PPO's iteration is batch_size x unroll_length x num_minibatches x action_repeat env steps
    (Playground's Panda setting: 163,840), done ceil(T / (epochs x iteration)) times per epoch;
    SAC's is num_envs x action_repeat env steps, after a prefill of min_replay_size. A request
    smaller than one iteration is refused here, before anything compiles, because brax would
    silently train far more than asked. Returns env_steps_per_iteration, iterations and
    env_steps (what brax will train; `train`'s caller checks it against brax's own count).
    """
    return method.agent.training_plan(hyper)


def train(method: Method, env, seed: int, overrides: Dict, progress: Callable | None = None
          ) -> Tuple[Callable, object, Dict, float]:
    """Trains `method` (a baselines.methods.Method) on `env` with brax's own trainer, in one
    call that keeps nothing (scripts/bench.py and scripts/experiment2/train_baselines.py time it; runs
    that must outlive a process train through baselines/resumable.py). Returns (make_policy,
    params, hyperparameters, wall_s).

    sac-noise adds annealed OU noise to SAC's own exploration (noise.training_wrap: a wrapper
    between brax's domain-randomization and episode wrappers); sac-her relabels sampled
    replay batches with achieved goals (her.HindsightQueue); sac-her-noise does both. Their
    settings (her_probability, ou_noise) come with the method's defaults and `overrides`.
    """
    hyper = hyperparameters(method, overrides)
    training_plan(method, hyper)   # a request brax would round far up fails here, before compiling
    from baselines import models
    network = hyper.pop("network", {}) or {}
    recorded = dict(hyper, network=dict(network))
    # The options' own settings are ours, not brax trainer arguments.
    her_probability = float(hyper.pop("her_probability", her.DEFAULT_PROBABILITY))
    ou = noise.OUConfig(**(hyper.pop("ou_noise", None) or {}))
    extra = {"network_factory": models.network_factory(method, network)}  # a bad network fails here
    trainer = method.agent.trainer()
    if method.ou_noise:
        extra["wrap_env_fn"] = noise.training_wrap(ou)
    use_her = method.hindsight_relabelling
    start = time.perf_counter()
    with (_her_replay(env.config, her_probability) if use_her else contextlib.nullcontext()):
        make_policy, params, _ = trainer.train(
            environment=env, seed=seed, randomization_fn=env.brax_randomization_fn(),
            progress_fn=progress or (lambda *_: None), **hyper, **extra)
    return make_policy, params, recorded, time.perf_counter() - start


@contextlib.contextmanager
def _her_replay(config, probability: float):
    """Within the block, brax SAC's replay buffer relabels every sampled batch (her.HindsightQueue).

    brax builds its UniformSamplingQueue inside sac.train, so the only seam is the module it
    looks the class up in; the original is restored on exit.
    """
    from brax.training import replay_buffers
    from brax.training.agents.sac import train as sac_train
    patched = types.SimpleNamespace(**vars(replay_buffers))
    patched.UniformSamplingQueue = functools.partial(her.HindsightQueue, config=config, probability=probability)
    original = sac_train.replay_buffers
    sac_train.replay_buffers = patched
    try:
        yield
    finally:
        sac_train.replay_buffers = original
