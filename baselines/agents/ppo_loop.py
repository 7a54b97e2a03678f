"""PPO's training loop, built from brax's parts, over one state pytree that survives a process.

brax's `ppo.train` keeps its optimizer state, its envs and its key chain inside one call and
returns only (normalizer, policy, value), so a run split over processes restarted Adam's
moments and every episode at each seam. This loop is the same algorithm from brax's own
pieces, with nothing kept outside the state:

- the loss: `ppo.losses.compute_ppo_loss` (GAE, clipped surrogate, value and entropy terms);
- the gradient: `gradients.loss_and_pgrad`; the optimizer: optax Adam behind global-norm
  clipping, as brax builds it;
- the rollout: `acting.generate_unroll` over brax's training wrappers (`envs.training.wrap`:
  domain randomization, episodes, auto-reset);
- the observation normalizer: `running_statistics`, updated before SGD as brax does;
- the evaluation: `acting.Evaluator`, whose key lives in the state.

One training step collects batch_size x num_minibatches / num_envs unrolls of unroll_length
from every env, then runs num_updates_per_batch passes of num_minibatches Adam steps over
the shuffled data: brax's arithmetic (baselines/agents/ppo.py `training_plan`). An epoch is
ceil(num_timesteps / ((num_evals - 1) x iteration)) training steps, so a run has
num_evals - 1 epochs, as brax's. The whole state after an epoch, `RunState`, is what
baselines/resumable.py writes to orbax; restoring it and running the next epoch in a new
process gives the same arrays, bit for bit on the CPU, as running on (tests/test_baselines.py).

Single device: the loop is jitted, not pmapped (this project's CPU and its one-GPU machines).
"""

from __future__ import annotations

import functools
from typing import Dict, Tuple

import flax
import jax
import jax.numpy as jnp
import optax

from baselines.agents.loop_state import EpochsAndEvaluation, as_restored


@flax.struct.dataclass
class RunState:
    """Everything a PPO run carries from one epoch to the next.

    training: brax's ppo TrainingState (Adam state, policy and value params, normalizer,
    env-step counter). env_state: the wrapped training envs, leading axis [num_envs].
    key: the training key chain. eval_key: the evaluator's key chain. epoch: epochs done.
    """
    training: object
    env_state: object
    key: jax.Array
    eval_key: jax.Array
    epoch: jax.Array


class Loop(EpochsAndEvaluation):
    """A PPO run's pure parts for `env` and trainer arguments `hyper` (brax ppo.train's names).

    init() -> RunState; epoch(state) -> (state, metrics); evaluate(state) -> (state, metrics);
    params(state) -> the (normalizer, policy, value) tuple brax's make_inference_fn takes.
    plan: ppo.training_plan(hyper) (brax's rounding of the budget); network_factory: brax's
    make_ppo_networks with the run's arguments bound (baselines/agents/ppo.py make_loop).
    """

    def __init__(self, env, hyper: Dict, seed: int, plan: Dict, network_factory, randomization_fn=None,
                 wrap_env_fn=None):
        from brax import envs as brax_envs
        from brax.training import acting, gradients
        from brax.training.acme import running_statistics
        from brax.training.agents.ppo import losses as ppo_losses
        from brax.training.agents.ppo import networks as ppo_networks
        h = dict(hyper)
        network = h.pop("network", {}) or {}
        self.hyper, self.seed = h, int(seed)
        self.num_envs = int(h["num_envs"])
        self.plan = plan
        unroll, batch, minibatches = int(h["unroll_length"]), int(h["batch_size"]), int(h["num_minibatches"])
        self.epochs = max(int(h.get("num_evals", 1)) - 1, 1)
        self.steps_per_epoch = self.plan["iterations"] // self.epochs
        self.env_steps_per_epoch = self.steps_per_epoch * self.plan["env_steps_per_iteration"]
        episode_length, repeat = int(h["episode_length"]), int(h.get("action_repeat", 1))

        # brax's key chain (ppo.train): networks from the global key, envs and eval from the local one.
        key = jax.random.PRNGKey(self.seed)
        global_key, local_key = jax.random.split(key)
        local_key = jax.random.fold_in(local_key, 0)
        self._local_key, key_env, eval_key = jax.random.split(local_key, 3)
        self._eval_key = eval_key
        self._key_policy, self._key_value = jax.random.split(global_key)
        self._key_envs = jax.random.split(key_env, self.num_envs)

        def wrapped(count, rng_key, wrap=brax_envs.training.wrap):
            rand = None
            if randomization_fn is not None:
                rand = functools.partial(randomization_fn, rng=jax.random.split(rng_key, count))
            return wrap(env, episode_length=episode_length, action_repeat=repeat, randomization_fn=rand)
        self.env = wrapped(self.num_envs, key_env, wrap_env_fn or brax_envs.training.wrap)
        self.action_size = env.action_size

        normalize = running_statistics.normalize if h.get("normalize_observations", True) else (lambda x, y: x)
        self.networks = network_factory(env.observation_size, env.action_size,
                                        preprocess_observations_fn=normalize)
        self.make_policy = ppo_networks.make_inference_fn(self.networks)
        learning_rate = float(h.get("learning_rate", 1e-4))
        optimizer = optax.adam(learning_rate=learning_rate)
        if h.get("max_grad_norm") is not None:
            optimizer = optax.chain(optax.clip_by_global_norm(float(h["max_grad_norm"])), optimizer)
        self.optimizer = optimizer
        loss_fn = functools.partial(
            ppo_losses.compute_ppo_loss, ppo_network=self.networks,
            entropy_cost=float(h.get("entropy_cost", 1e-4)), discounting=float(h.get("discounting", 0.9)),
            reward_scaling=float(h.get("reward_scaling", 1.0)), gae_lambda=float(h.get("gae_lambda", 0.95)),
            clipping_epsilon=float(h.get("clipping_epsilon", 0.3)),
            normalize_advantage=bool(h.get("normalize_advantage", True)))
        loss_and_grad = gradients.loss_and_pgrad(loss_fn, pmap_axis_name=None, has_aux=True)
        env_steps_per_step = self.plan["env_steps_per_iteration"]
        unrolls_per_step = batch * minibatches // self.num_envs

        def minibatch_step(carry, data, normalizer):
            opt_state, params, key = carry
            key, key_loss = jax.random.split(key)
            (_, metrics), grads = loss_and_grad(params, normalizer, data, key_loss)
            updates, opt_state = optimizer.update(grads, opt_state)
            return (opt_state, optax.apply_updates(params, updates), key), metrics

        def sgd_step(carry, _, data, normalizer):
            opt_state, params, key = carry
            key, key_perm, key_grad = jax.random.split(key, 3)
            shuffled = jax.tree_util.tree_map(
                lambda x: jnp.reshape(jax.random.permutation(key_perm, x), (minibatches, -1) + x.shape[1:]), data)
            (opt_state, params, _), metrics = jax.lax.scan(
                functools.partial(minibatch_step, normalizer=normalizer), (opt_state, params, key_grad), shuffled,
                length=minibatches)
            return (opt_state, params, key), metrics

        def training_step(carry, _):
            training, env_state, key = carry
            key_sgd, key_unroll, next_key = jax.random.split(key, 3)
            policy = self.make_policy((training.normalizer_params, training.params.policy, training.params.value))

            def collect(c, _):
                state, k = c
                k, k_next = jax.random.split(k)
                state, data = acting.generate_unroll(self.env, state, policy, k, unroll,
                                                     extra_fields=("truncation", "episode_metrics", "episode_done"))
                return (state, k_next), data
            (env_state, _), data = jax.lax.scan(collect, (env_state, key_unroll), (), length=unrolls_per_step)
            # [unrolls, unroll_length, envs, ...] -> [unrolls x envs, unroll_length, ...], as brax orders it
            data = jax.tree_util.tree_map(lambda x: jnp.swapaxes(x, 1, 2), data)
            data = jax.tree_util.tree_map(lambda x: jnp.reshape(x, (-1,) + x.shape[2:]), data)
            normalizer = running_statistics.update(training.normalizer_params, data.observation)
            (opt_state, params, _), metrics = jax.lax.scan(
                functools.partial(sgd_step, data=data, normalizer=normalizer),
                (training.optimizer_state, training.params, key_sgd), (), length=int(h["num_updates_per_batch"]))
            training = training.replace(optimizer_state=opt_state, params=params, normalizer_params=normalizer,
                                        env_steps=training.env_steps + env_steps_per_step)
            return (training, env_state, next_key), metrics

        def epoch(state: RunState) -> Tuple[RunState, Dict]:
            epoch_key, next_key = jax.random.split(state.key)
            (training, env_state, _), metrics = jax.lax.scan(
                training_step, (state.training, state.env_state, epoch_key), (), length=self.steps_per_epoch)
            metrics = jax.tree_util.tree_map(jnp.mean, metrics)
            return state.replace(training=training, env_state=env_state, key=next_key, epoch=state.epoch + 1), metrics
        # MJX on a CPU compiles without XLA's fusion emitters (envs.mjx_import); None elsewhere.
        options = getattr(env, "compiler_options", None)
        self._epoch = jax.jit(epoch, donate_argnums=(0,), compiler_options=options)
        self._reset = jax.jit(self.env.reset, compiler_options=options)
        self._running_statistics = running_statistics
        self._ppo_losses = ppo_losses

        eval_envs = int(h.get("num_eval_envs", 128))
        self.evaluator = acting.Evaluator(
            # brax's plain wrap: the evaluation runs one episode per env from a fresh reset either way
            wrapped(eval_envs, eval_key), functools.partial(self.make_policy, deterministic=False),
            num_eval_envs=eval_envs, episode_length=episode_length, action_repeat=repeat, key=eval_key)
        # Committed like a restored state, so its first evaluation compiles what all later ones run.
        self.evaluator._eval_state_to_donate = as_restored(self.evaluator._eval_state_to_donate)

    def init(self) -> RunState:
        """The run before its first epoch: brax's initial parameters, Adam state and envs."""
        from brax.training import types
        from brax.training.acme import specs
        from brax.training.agents.ppo.train import TrainingState
        params = self._ppo_losses.PPONetworkParams(policy=self.networks.policy_network.init(self._key_policy),
                                                   value=self.networks.value_network.init(self._key_value))
        env_state = self._reset(self._key_envs)
        obs_spec = specs.Array(env_state.obs.shape[-1:], jnp.dtype("float32"))
        training = TrainingState(optimizer_state=self.optimizer.init(params), params=params,
                                 normalizer_params=self._running_statistics.init_state(obs_spec),
                                 env_steps=types.UInt64(hi=0, lo=0))
        return as_restored(RunState(training=training, env_state=env_state, key=self._local_key,
                                    eval_key=self._eval_key, epoch=jnp.zeros((), jnp.int32)))

    def params(self, state: RunState) -> Tuple:
        t = state.training
        return t.normalizer_params, t.params.policy, t.params.value

    def env_steps(self, state: RunState) -> int:
        return int(self.env_steps_per_epoch * int(state.epoch))

    def gradient_updates(self, state: RunState) -> int:
        return int(state.epoch) * self.steps_per_epoch * int(self.hyper["num_updates_per_batch"]) * \
            int(self.hyper["num_minibatches"])

