"""Brax PPO and SAC on the valve env, used directly (no copy of the env, no wrapper of ours).

Domain randomization goes through brax's `randomization_fn` with the env's own case
function (envs/valve/randomization.py). The method (baselines/methods.py) brings its brax
agent (defaults from MuJoCo Playground's manipulation settings, networks, trainer) and its
options (HER, OU noise); the values used are returned so the summary records them.
"""

from __future__ import annotations

import contextlib
import time
import types
from typing import Callable, Dict, Optional, Tuple

import jax
import jax.numpy as jnp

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


def train(method: Method, env, seed: int, overrides: Dict, progress: Callable | None = None,
          ou: Optional[noise.OUConfig] = None, her_probability: float = 0.8, extra: Optional[Dict] = None,
          env_steps_before: int = 0) -> Tuple[Callable, object, Dict, float]:
    """Trains `method` (a baselines.methods.Method) on `env`. Returns (make_policy, params,
    hyperparameters, wall_s).

    extra: further brax trainer arguments that are not hyperparameters (not recorded), such
    as restore_params (baselines/resumable.py continues a run through them).
    env_steps_before: env steps trained before this call (a continued run), where the OU
    noise's annealing picks up.

    sac-noise adds annealed OU noise to SAC's own exploration (a wrapper between brax's
    domain-randomization and episode wrappers); sac-her relabels sampled replay batches with
    achieved goals (a replay-buffer subclass); sac-her-noise does both.
    """
    hyper = hyperparameters(method, overrides)
    training_plan(method, hyper)   # a request brax would round far up fails here, before compiling
    from baselines import models
    network = hyper.pop("network", {}) or {}
    extra = {**(extra or {}), "network_factory": models.network_factory(method, network)}  # a bad network fails here
    trainer = method.agent.trainer()
    recorded = dict(hyper, network=dict(network))
    if method.ou_noise:
        ou = ou or noise.OUConfig()
        extra["wrap_env_fn"] = _wrap_with_ou_noise(ou, env_steps_before)
        recorded["ou_noise"] = ou.__dict__
    use_her = method.hindsight_relabelling
    if use_her:
        recorded["her_probability"] = her_probability
    start = time.perf_counter()
    with (_her_replay(env.config, her_probability) if use_her else contextlib.nullcontext()):
        make_policy, params, _ = trainer.train(
            environment=env, seed=seed, randomization_fn=env.brax_randomization_fn(),
            progress_fn=progress or (lambda *_: None), **hyper, **extra)
    return make_policy, params, recorded, time.perf_counter() - start


@contextlib.contextmanager
def _her_replay(config, probability: float):
    """Within the block, brax SAC's replay buffer relabels every sampled batch (baselines/her.py).

    brax builds its UniformSamplingQueue inside sac.train, so the only seam is the module it
    looks the class up in; the original is restored on exit.
    """
    from brax.training import replay_buffers
    from brax.training.agents.sac import train as sac_train

    class HindsightQueue(replay_buffers.UniformSamplingQueue):
        def sample_internal(self, buffer_state):
            buffer_state, batch = super().sample_internal(buffer_state)
            key = jax.random.fold_in(buffer_state.key, 1)
            return buffer_state, her.relabel(batch, key, config, probability)

    patched = types.SimpleNamespace(**vars(replay_buffers))
    patched.UniformSamplingQueue = HindsightQueue
    original = sac_train.replay_buffers
    sac_train.replay_buffers = patched
    try:
        yield
    finally:
        sac_train.replay_buffers = original


def _wrap_with_ou_noise(ou: noise.OUConfig, env_steps_before: int = 0):
    """brax's training wrap with an OU-noise layer right after the (randomized) vmap."""
    from brax.envs.base import Wrapper
    from brax.envs.wrappers import training as wrappers

    class OUNoise(Wrapper):
        def reset(self, rng):
            state = self.env.reset(rng)
            batch = rng.shape[0]
            state.info["ou_noise"] = jnp.zeros((batch, self.env.action_size))
            state.info["ou_key"] = jax.random.split(rng[0], batch)
            # Per env (brax vmaps every info leaf); each holds the global env-step count.
            state.info["ou_env_steps"] = jnp.full(batch, float(env_steps_before))
            return state

        def step(self, state, action):
            keys = jax.vmap(jax.random.split)(state.info["ou_key"])
            steps = state.info["ou_env_steps"]
            sample = jax.vmap(lambda n, k, t: noise.step(ou, n, k, t))(state.info["ou_noise"], keys[:, 1], steps)
            state = self.env.step(state, noise.perturb(action, sample))
            state.info.update(ou_noise=sample, ou_key=keys[:, 0], ou_env_steps=steps + sample.shape[0])
            return state

    def wrap(env, episode_length, action_repeat, randomization_fn=None):
        env = (wrappers.DomainRandomizationVmapWrapper(env, randomization_fn) if randomization_fn
               else wrappers.VmapWrapper(env))
        env = OUNoise(env)
        env = wrappers.EpisodeWrapper(env, episode_length, action_repeat)
        return wrappers.AutoResetWrapper(env)
    return wrap
