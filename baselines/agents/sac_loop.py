"""SAC's training loop, built from brax's parts, over one state pytree that survives a process.

brax's `sac.train` keeps its critic, target critic, temperature, Adam states, replay buffer,
envs and key chain inside one call and returns only (normalizer, policy), so a run split over
processes restarted all of them (and refilled the buffer) at every seam. This loop is the same
algorithm from brax's own pieces, with nothing kept outside the state:

- the networks: `sac.networks.make_sac_networks` (baselines/agents/sac.py network_factory);
- the losses: `sac.losses.make_losses` (temperature, critic, actor), each stepped by
  `gradients.gradient_update_fn` with its own Adam (temperature lr 3e-4, the others
  learning_rate), the target critic moved by Polyak averaging (tau), as brax's sgd_step;
- the replay: `replay_buffers.UniformSamplingQueue` (or a subclass: HER's relabelling queue),
  filled by `acting.actor_step` over brax's training wrappers (`envs.training.wrap`, or a
  `wrap_env_fn` such as the OU-noise one), first with a prefill of min_replay_size env steps;
- the observation normalizer: `running_statistics`, updated on every collected batch;
- the evaluation: `acting.Evaluator`, whose key lives in the state.

brax's arithmetic (baselines/agents/sac.py `training_plan`, which make_loop passes in): a prefill of
ceil(min_replay_size / num_envs) actor steps, then num_evals - 1 epochs of
ceil((num_timesteps - prefill) / ((num_evals - 1) x num_envs x action_repeat)) training steps,
each one actor step of num_envs envs, one sample of batch_size x grad_updates_per_step
transitions and grad_updates_per_step gradient updates. brax's key chain too: with the same
seed and arguments, a one-process run gives the parameters brax's sac.train gives (on one CPU
device, tests/test_baselines_sac.py). The whole state after an epoch, `RunState`, is what
baselines/resumable.py writes to orbax; restoring it and running on in a new process gives
the same arrays, bit for bit on the CPU, as running on.

Single device: the loop is jitted, not pmapped (this project's CPU and its one-GPU machines).
"""

from __future__ import annotations

import functools
from typing import Callable, Dict, Optional, Tuple

import flax
import jax
import jax.numpy as jnp
import optax

from baselines.agents.loop_state import EpochsAndEvaluation, as_restored as _as_restored

# brax sac.train's defaults, for any argument `hyper` does not give.
BRAX_DEFAULTS: Dict = dict(action_repeat=1, num_envs=1, num_eval_envs=128, learning_rate=1e-4, discounting=0.9,
                           batch_size=256, num_evals=1, normalize_observations=False, reward_scaling=1.0,
                           tau=0.005, min_replay_size=0, max_replay_size=None, grad_updates_per_step=1,
                           deterministic_eval=False)
ALPHA_LEARNING_RATE = 3e-4   # brax's, fixed inside sac.train


@flax.struct.dataclass
class RunState:
    """Everything a SAC run carries from one epoch to the next.

    training: brax's sac TrainingState (policy, q and target q params, their two Adam states,
    log alpha and its Adam state, the normalizer, gradient-step and env-step counters).
    env_state: the wrapped training envs, leading axis [num_envs]. buffer_state: brax's
    ReplayBufferState (data [max_replay_size, transition floats], insert and sample positions,
    its sampling key). key: the training key chain. eval_key: the evaluator's key chain.
    epoch: epochs done (the prefill is not one).
    """
    training: object
    env_state: object
    buffer_state: object
    key: jax.Array
    eval_key: jax.Array
    epoch: jax.Array


class Loop(EpochsAndEvaluation):
    """A SAC run's pure parts for `env` and trainer arguments `hyper` (brax sac.train's names).

    init() -> RunState (after the prefill); epoch(state) -> (state, metrics); evaluate(state)
    -> (state, metrics); params(state) -> the (normalizer, policy) tuple brax's sac
    make_inference_fn takes. plan: sac.training_plan(hyper) (brax's rounding of the budget);
    network_factory: brax's make_sac_networks with the run's arguments bound.
    replay_buffer_class: brax's UniformSamplingQueue or a callable that builds one the same
    way (HER: her.HindsightQueue with its config bound).
    wrap_env_fn: the training envs' brax wrap (default envs.training.wrap); the evaluation
    envs always get brax's plain wrap, so it measures the policy and not the exploration noise.
    executed_action_key: an info key where that wrap leaves the action the env actually ran
    (OU noise: policy + noise); the replay buffer then stores it in place of the policy's.
    """

    def __init__(self, env, hyper: Dict, seed: int, plan: Dict, network_factory: Callable, randomization_fn=None,
                 wrap_env_fn: Optional[Callable] = None, replay_buffer_class: Optional[Callable] = None,
                 executed_action_key: Optional[str] = None):
        from brax import envs as brax_envs
        from brax.training import acting, gradients, replay_buffers, types
        from brax.training.acme import running_statistics
        from brax.training.agents.sac import losses as sac_losses
        from brax.training.agents.sac import networks as sac_networks
        h = {**BRAX_DEFAULTS, **hyper}
        h.pop("network", None)   # in network_factory
        self.hyper, self.seed, self.plan = h, int(seed), plan
        self.num_envs, repeat = int(h["num_envs"]), int(h["action_repeat"])
        episode_length = int(h["episode_length"])
        self.epochs = max(int(h["num_evals"]) - 1, 1)
        self.steps_per_epoch = self.plan["iterations"] // self.epochs
        self.env_steps_per_step = self.plan["env_steps_per_iteration"]   # num_envs x action_repeat
        self.env_steps_per_epoch = self.steps_per_epoch * self.env_steps_per_step
        self.prefill_steps = -(-int(h["min_replay_size"]) // self.num_envs)
        self.grad_updates_per_step = int(h["grad_updates_per_step"])
        max_replay_size = int(h["max_replay_size"] or h["num_timesteps"])

        # brax's key chain (sac.train): the training envs' randomization first, then the
        # networks from the global key, the buffer, envs and evaluation from the local one.
        rng = jax.random.PRNGKey(self.seed)
        rng, key_randomization = jax.random.split(rng)
        global_key, local_key = jax.random.split(rng)
        local_key = jax.random.fold_in(local_key, 0)   # process 0
        self._key_policy, self._key_q = jax.random.split(global_key)
        local_key, key_buffer, key_env, eval_key = jax.random.split(local_key, 4)
        # brax's pmap hands device d split(key, devices)[d]: one device, [0].
        self._key_buffer = jax.random.split(key_buffer, 1)[0]
        self._key_envs = jax.random.split(key_env, self.num_envs)
        prefill_key, self._local_key = jax.random.split(local_key)
        self._prefill_key = jax.random.split(prefill_key, 1)[0]
        # brax evaluates once before training when num_evals > 1, which advances the
        # evaluator's key; the loop does not (nothing has trained), but keeps its chain.
        self._eval_key = jax.random.split(eval_key)[0] if int(h["num_evals"]) > 1 else eval_key

        def wrapped(wrap, count, rng_key):
            rand = None
            if randomization_fn is not None:
                rand = functools.partial(randomization_fn, rng=jax.random.split(rng_key, count))
            return wrap(env, episode_length=episode_length, action_repeat=repeat, randomization_fn=rand)
        self.env = wrapped(wrap_env_fn or brax_envs.training.wrap, self.num_envs, key_randomization)
        self.observation_size, self.action_size = env.observation_size, env.action_size

        normalize = running_statistics.normalize if h["normalize_observations"] else (lambda x, y: x)
        self.networks = network_factory(observation_size=env.observation_size,
                                                     action_size=env.action_size,
                                                     preprocess_observations_fn=normalize)
        self.make_policy = sac_networks.make_inference_fn(self.networks)
        self.alpha_optimizer = optax.adam(learning_rate=ALPHA_LEARNING_RATE)
        self.policy_optimizer = optax.adam(learning_rate=float(h["learning_rate"]))
        self.q_optimizer = optax.adam(learning_rate=float(h["learning_rate"]))

        dummy_obs = jnp.zeros((env.observation_size,))
        dummy_transition = types.Transition(
            observation=dummy_obs, action=jnp.zeros((env.action_size,)), reward=0.0, discount=0.0,
            next_observation=dummy_obs, extras={"state_extras": {"truncation": 0.0}, "policy_extras": {}})
        self.replay_buffer = (replay_buffer_class or replay_buffers.UniformSamplingQueue)(
            max_replay_size=max_replay_size, dummy_data_sample=dummy_transition,
            sample_batch_size=int(h["batch_size"]) * self.grad_updates_per_step)

        alpha_loss, critic_loss, actor_loss = sac_losses.make_losses(
            sac_network=self.networks, reward_scaling=float(h["reward_scaling"]),
            discounting=float(h["discounting"]), action_size=env.action_size)
        alpha_update = gradients.gradient_update_fn(alpha_loss, self.alpha_optimizer, pmap_axis_name=None)
        critic_update = gradients.gradient_update_fn(critic_loss, self.q_optimizer, pmap_axis_name=None)
        actor_update = gradients.gradient_update_fn(actor_loss, self.policy_optimizer, pmap_axis_name=None)
        tau = float(h["tau"])

        def sgd_step(carry, transitions):
            """One gradient update of brax's sgd_step on a batch [batch_size] of transitions."""
            training, key = carry
            key, key_alpha, key_critic, key_actor = jax.random.split(key, 4)
            alpha_loss_value, alpha_params, alpha_optimizer_state = alpha_update(
                training.alpha_params, training.policy_params, training.normalizer_params, transitions,
                key_alpha, optimizer_state=training.alpha_optimizer_state)
            alpha = jnp.exp(training.alpha_params)   # brax's: the temperature before this update
            critic_loss_value, q_params, q_optimizer_state = critic_update(
                training.q_params, training.policy_params, training.normalizer_params, training.target_q_params,
                alpha, transitions, key_critic, optimizer_state=training.q_optimizer_state)
            actor_loss_value, policy_params, policy_optimizer_state = actor_update(
                training.policy_params, training.normalizer_params, training.q_params, alpha, transitions,
                key_actor, optimizer_state=training.policy_optimizer_state)
            target_q_params = jax.tree_util.tree_map(lambda x, y: x * (1 - tau) + y * tau,
                                                     training.target_q_params, q_params)
            metrics = {"critic_loss": critic_loss_value, "actor_loss": actor_loss_value,
                       "alpha_loss": alpha_loss_value, "alpha": jnp.exp(alpha_params)}
            training = training.replace(
                policy_optimizer_state=policy_optimizer_state, policy_params=policy_params,
                q_optimizer_state=q_optimizer_state, q_params=q_params, target_q_params=target_q_params,
                gradient_steps=training.gradient_steps + 1, alpha_optimizer_state=alpha_optimizer_state,
                alpha_params=alpha_params)
            return (training, key), metrics
        self._sgd_step = sgd_step

        def experience(training, env_state, buffer_state, key):
            """One actor step of every env into the buffer; the normalizer sees the observations."""
            policy = self.make_policy((training.normalizer_params, training.policy_params))
            fields = ("truncation",) + ((executed_action_key,) if executed_action_key else ())
            env_state, transitions = acting.actor_step(self.env, env_state, policy, key, extra_fields=fields)
            if executed_action_key:   # learn from what ran; the buffer's row layout stays brax's
                extras = dict(transitions.extras, state_extras={"truncation": transitions.extras["state_extras"]["truncation"]})
                transitions = transitions._replace(action=transitions.extras["state_extras"][executed_action_key],
                                                   extras=extras)
            normalizer = running_statistics.update(training.normalizer_params, transitions.observation)
            training = training.replace(normalizer_params=normalizer,
                                        env_steps=training.env_steps + self.env_steps_per_step)
            return training, env_state, self.replay_buffer.insert(buffer_state, transitions)

        def training_step(carry, _):
            training, env_state, buffer_state, key = carry
            key, next_key = jax.random.split(key)
            experience_key, training_key = jax.random.split(key)
            training, env_state, buffer_state = experience(training, env_state, buffer_state, experience_key)
            buffer_state, transitions = self.replay_buffer.sample(buffer_state)
            # [batch_size x grad_updates_per_step, ...] -> [grad_updates_per_step, batch_size, ...]
            transitions = jax.tree_util.tree_map(
                lambda x: jnp.reshape(x, (self.grad_updates_per_step, -1) + x.shape[1:]), transitions)
            (training, _), metrics = jax.lax.scan(sgd_step, (training, training_key), transitions)
            metrics["buffer_current_size"] = self.replay_buffer.size(buffer_state)
            return (training, env_state, buffer_state, next_key), metrics

        def prefill(state: RunState, key: jax.Array) -> RunState:
            def step(carry, _):
                training, env_state, buffer_state, k = carry
                k, next_k = jax.random.split(k)
                training, env_state, buffer_state = experience(training, env_state, buffer_state, k)
                return (training, env_state, buffer_state, next_k), ()
            (training, env_state, buffer_state, _), _ = jax.lax.scan(
                step, (state.training, state.env_state, state.buffer_state, key), (), length=self.prefill_steps)
            return state.replace(training=training, env_state=env_state, buffer_state=buffer_state)

        def epoch(state: RunState) -> Tuple[RunState, Dict]:
            epoch_key, next_key = jax.random.split(state.key)
            epoch_key = jax.random.split(epoch_key, 1)[0]   # brax's per-device key, one device
            (training, env_state, buffer_state, _), metrics = jax.lax.scan(
                training_step, (state.training, state.env_state, state.buffer_state, epoch_key), (),
                length=self.steps_per_epoch)
            metrics = jax.tree_util.tree_map(jnp.mean, metrics)
            return state.replace(training=training, env_state=env_state, buffer_state=buffer_state, key=next_key,
                                 epoch=state.epoch + 1), metrics
        # MJX on a CPU compiles without XLA's fusion emitters (envs.mjx_import); None elsewhere.
        options = getattr(env, "compiler_options", None)
        self._prefill = jax.jit(prefill, donate_argnums=(0,), compiler_options=options)
        self._epoch = jax.jit(epoch, donate_argnums=(0,), compiler_options=options)
        self._reset = jax.jit(self.env.reset, compiler_options=options)
        self._running_statistics = running_statistics

        eval_envs = int(h["num_eval_envs"])
        self.evaluator = acting.Evaluator(
            wrapped(brax_envs.training.wrap, eval_envs, eval_key),
            functools.partial(self.make_policy, deterministic=bool(h["deterministic_eval"])),
            num_eval_envs=eval_envs, episode_length=episode_length, action_repeat=repeat, key=eval_key)
        # The evaluator donates its last eval state to the next evaluation: committed like the
        # parameters, its first evaluation compiles the program all later ones run.
        self.evaluator._eval_state_to_donate = _as_restored(self.evaluator._eval_state_to_donate)

    def init(self) -> RunState:
        """The run before its first epoch: brax's initial parameters and Adam states, fresh
        envs, and the replay buffer after brax's prefill of min_replay_size env steps (rounded
        up to whole actor steps of num_envs)."""
        from brax.training import types
        from brax.training.acme import specs
        from brax.training.agents.sac.train import TrainingState
        log_alpha = jnp.asarray(0.0, dtype=jnp.float32)
        policy_params = self.networks.policy_network.init(self._key_policy)
        q_params = self.networks.q_network.init(self._key_q)
        obs_spec = specs.Array((self.observation_size,), jnp.dtype("float32"))
        zero = types.UInt64(hi=0, lo=0)
        training = TrainingState(
            policy_optimizer_state=self.policy_optimizer.init(policy_params), policy_params=policy_params,
            q_optimizer_state=self.q_optimizer.init(q_params), q_params=q_params, target_q_params=q_params,
            gradient_steps=zero, env_steps=zero, alpha_optimizer_state=self.alpha_optimizer.init(log_alpha),
            alpha_params=log_alpha, normalizer_params=self._running_statistics.init_state(obs_spec))
        state = _as_restored(RunState(
            training=training, env_state=self._reset(self._key_envs),
            buffer_state=self.replay_buffer.init(self._key_buffer), key=self._local_key, eval_key=self._eval_key,
            epoch=jnp.zeros((), jnp.int32)))
        return _as_restored(self._prefill(state, self._prefill_key))

    def params(self, state: RunState) -> Tuple:
        t = state.training
        return t.normalizer_params, t.policy_params

    def env_steps(self, state: RunState) -> int:
        """Env steps trained, the prefill's included (sac.training_plan's count)."""
        return self.prefill_steps * self.env_steps_per_step + self.env_steps_per_epoch * int(state.epoch)

    def gradient_updates(self, state: RunState) -> int:
        return int(state.epoch) * self.steps_per_epoch * self.grad_updates_per_step
