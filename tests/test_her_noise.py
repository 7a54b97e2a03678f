"""HER relabelling on a hand-made transition batch, and the annealed OU noise process."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from brax.training.types import Transition

from baselines import her, noise
from envs.valve.config import ValveConfig
from envs.valve.env import OBSERVATION_SIZE


def _batch():
    """Two transitions: goal -45 deg; the valve reached -10 deg and -30 deg at the step's end."""
    obs = jnp.zeros((2, OBSERVATION_SIZE))
    goal = math.radians(-45.0)
    achieved_before = jnp.radians(jnp.array([-8.0, -28.0]))
    achieved_after = jnp.radians(jnp.array([-10.0, -30.0]))
    obs = her.with_goal(obs.at[:, her.ACHIEVED].set(achieved_before[:, None]), jnp.full(2, goal))
    next_obs = her.with_goal(obs.at[:, her.ACHIEVED].set(achieved_after[:, None]), jnp.full(2, goal))
    effort = jnp.array([-0.001, -0.002])
    config = ValveConfig()
    reward = -jnp.abs(jnp.array([-35.0, -15.0])) / 45.0 + effort  # env's dense reward for the old goal
    return Transition(observation=obs, action=jnp.zeros((2, 7)), reward=reward, discount=jnp.ones(2),
                      next_observation=next_obs, extras={}), effort, config


def test_relabelled_goal_is_the_achieved_angle_and_reward_follows():
    batch, effort, config = _batch()
    out = her.relabel(batch, jax.random.PRNGKey(0), config, probability=1.0)
    np.testing.assert_allclose(out.observation[:, her.GOAL][:, 0], np.radians([-10.0, -30.0]), rtol=1e-6)
    np.testing.assert_allclose(out.next_observation[:, her.GOAL][:, 0], np.radians([-10.0, -30.0]), rtol=1e-6)
    # Errors recomputed as goal - achieved: 0 after the step, -2 deg before it.
    np.testing.assert_allclose(out.next_observation[:, her.ERROR][:, 0], [0.0, 0.0], atol=1e-7)
    np.testing.assert_allclose(np.degrees(out.observation[:, her.ERROR][:, 0]), [-2.0, -2.0], atol=1e-5)
    # Achieved the new goal exactly: the goal term is 0, only the effort term remains.
    np.testing.assert_allclose(out.reward, effort, atol=1e-6)


def test_relabel_probability_zero_changes_nothing_and_sparse_reward_uses_tolerance():
    batch, effort, config = _batch()
    same = her.relabel(batch, jax.random.PRNGKey(0), config, probability=0.0)
    for a, b in zip(jax.tree_util.tree_leaves(same), jax.tree_util.tree_leaves(batch)):
        np.testing.assert_allclose(a, b, atol=1e-6)
    sparse = ValveConfig(reward="sparse")
    batch = batch._replace(reward=jnp.array([-1.0, -1.0]))   # both far from -45: sparse -1
    out = her.relabel(batch, jax.random.PRNGKey(0), sparse, probability=1.0)
    np.testing.assert_allclose(out.reward, [0.0, 0.0])       # relabelled: success


def test_shaped_reward_relabels_its_goal_term_and_keeps_the_shaping():
    """HER swaps only the goal term: shaped's bonuses follow the new goal, its costs stay."""
    from envs.valve.env import angle_reward
    batch, effort, _ = _batch()
    shaped = ValveConfig(reward="shaped")
    costs = jnp.array([-0.05, -0.3])                        # shaping + effort of the stored step
    old_goal_term = angle_reward(jnp.array([35.0, 15.0]), shaped)
    batch = batch._replace(reward=old_goal_term + costs)
    out = her.relabel(batch, jax.random.PRNGKey(0), shaped, probability=1.0)
    # Reached exactly: the goal term is the full near bonus plus the success bonus.
    at_goal = shaped.shaping.near_bonus + shaped.shaping.success_bonus
    np.testing.assert_allclose(out.reward, at_goal + costs, rtol=1e-5)


def test_ou_noise_is_mean_reverting_and_its_scale_anneals():
    config = noise.OUConfig(theta=0.2, sigma_start=0.4, sigma_end=0.1, anneal_steps=100)
    assert float(noise.sigma(config, 0)) == pytest.approx(0.4)
    assert float(noise.sigma(config, 50)) == pytest.approx(0.25)
    assert float(noise.sigma(config, 1000)) == pytest.approx(0.1)
    # Without diffusion (sigma 0) the process decays geometrically towards 0.
    quiet = noise.OUConfig(theta=0.2, sigma_start=0.0, sigma_end=0.0, anneal_steps=1)
    x = noise.step(quiet, jnp.ones(3), jax.random.PRNGKey(0), 0)
    np.testing.assert_allclose(x, 0.8 * np.ones(3), rtol=1e-6)
    # Stationary spread: sd = sigma / sqrt(2 theta - theta^2) for this discretisation.
    keys = jax.random.split(jax.random.PRNGKey(1), 20000)

    def body(x, key):
        x = noise.step(config, x, key, 1000)
        return x, x
    _, xs = jax.lax.scan(body, jnp.zeros(()), keys)
    expected_sd = 0.1 / math.sqrt(2 * 0.2 - 0.2 ** 2)
    assert float(jnp.std(xs[2000:])) == pytest.approx(expected_sd, rel=0.1)
    assert float(jnp.abs(jnp.mean(xs[2000:]))) < 0.05
    np.testing.assert_array_equal(noise.perturb(jnp.array([0.9, -0.9]), jnp.array([0.5, -0.5])), [1.0, -1.0])


def test_sac_her_replay_seam_relabels_what_brax_sac_samples():
    """Inside rl._her_replay, the queue class brax's sac.train builds relabels every sampled
    batch (the seam sac-her trains through; the whole sac-her run is in the `slow` set), and
    the original class is back afterwards."""
    from brax.training.agents.sac import train as sac_train
    from baselines import rl
    batch, effort, config = _batch()
    original = sac_train.replay_buffers.UniformSamplingQueue
    with rl._her_replay(config, 1.0):
        queue_class = sac_train.replay_buffers.UniformSamplingQueue
        assert queue_class is not original
        one = jax.tree_util.tree_map(lambda x: x[0], batch)
        buffer = queue_class(max_replay_size=8, dummy_data_sample=one, sample_batch_size=2)
        state = buffer.insert(buffer.init(jax.random.PRNGKey(0)), batch)
        state, sampled = buffer.sample(state)
    assert sac_train.replay_buffers.UniformSamplingQueue is original
    # Whatever rows were drawn, each now has its achieved angle as goal and succeeds.
    np.testing.assert_allclose(sampled.observation[:, her.GOAL][:, 0],
                               sampled.next_observation[:, her.ACHIEVED][:, 0], rtol=1e-6)
    np.testing.assert_allclose(sampled.next_observation[:, her.ERROR][:, 0], 0.0, atol=1e-7)
    assert np.all(np.isin(np.round(np.asarray(sampled.reward), 6), np.round(np.asarray(effort), 6)))
