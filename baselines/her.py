"""Hindsight experience replay for the valve task: relabel goals with achieved valve angles.

The goal (target angle) and the error to it are part of the flat observation
(envs/valve/env.py OBSERVATION_FIELDS), and the goal reward is a function of (achieved,
desired) only (`angle_reward`), so a stored transition can be given a new goal without
touching the physics. This module holds just that relabelling, as a pure function over a
batch of brax `Transition`s, and brax's replay buffer that applies it at sampling time
(`HindsightQueue`).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.training import replay_buffers

from envs.valve.config import ValveConfig
from envs.valve.env import angle_reward, observation_slice

GOAL = observation_slice("target_angle_rad")
ACHIEVED = observation_slice("observed_valve_angle_rad")
ERROR = observation_slice("observed_angle_error_rad")
DEFAULT_PROBABILITY = 0.8   # the fraction of a sampled batch given hindsight goals


def with_goal(observation: jax.Array, goal_rad: jax.Array) -> jax.Array:
    """Observation [..., D] with its goal set to goal_rad [...] and the angle error recomputed."""
    achieved = observation[..., ACHIEVED][..., 0]
    observation = observation.at[..., GOAL].set(goal_rad[..., None])
    return observation.at[..., ERROR].set((goal_rad - achieved)[..., None])


def relabel(transitions, key: jax.Array, config: ValveConfig, probability: float = DEFAULT_PROBABILITY):
    """Gives a fraction `probability` of a transition batch [B] a hindsight goal.

    The new goal is the angle the valve reached at the end of the transition (the 'final
    state' of that step), so the relabelled transition succeeds by construction; the reward
    becomes angle_reward(|new goal - achieved|) and the effort term is kept as it was.
    """
    achieved_next = transitions.next_observation[..., ACHIEVED][..., 0]
    old_goal = transitions.observation[..., GOAL][..., 0]
    use = jax.random.uniform(key, old_goal.shape) < probability
    goal = jnp.where(use, achieved_next, old_goal)
    old_term = angle_reward(jnp.abs(jnp.degrees(old_goal - achieved_next)), config)
    new_term = angle_reward(jnp.abs(jnp.degrees(goal - achieved_next)), config)
    reward = transitions.reward - old_term + new_term
    return transitions._replace(observation=with_goal(transitions.observation, goal),
                                next_observation=with_goal(transitions.next_observation, goal),
                                reward=reward)


class HindsightQueue(replay_buffers.UniformSamplingQueue):
    """brax's UniformSamplingQueue whose every sampled batch [sample_batch_size] is relabelled.

    The stored transitions stay as the env gave them (their own goals); each sample draws
    its hindsight goals afresh, from a key folded off the buffer's own key chain (which
    `sample` has already advanced), so the buffer state alone decides the batch.
    """

    def __init__(self, max_replay_size: int, dummy_data_sample, sample_batch_size: int, *,
                 config: ValveConfig, probability: float = DEFAULT_PROBABILITY):
        super().__init__(max_replay_size, dummy_data_sample, sample_batch_size)
        self.config, self.probability = config, float(probability)

    def sample_internal(self, buffer_state):
        buffer_state, batch = super().sample_internal(buffer_state)
        key = jax.random.fold_in(buffer_state.key, 1)
        return buffer_state, relabel(batch, key, self.config, self.probability)
