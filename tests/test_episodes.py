"""Training for a disturbance-trained policy (issue 45): the env's `disturbance_draw` and the
loops' fresh training episodes (baselines/agents/episodes.py), on the real scene (native)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.config_util import ConfigError
from envs.valve import perturbation
from envs.valve.config import DisturbanceConfig, ValveConfig

LEVELS = DisturbanceConfig(location_circle_amplitude_m=0.05, orientation_circle_amplitude_deg=20.0,
                           location_walk_speed_m_s=0.2, orientation_walk_speed_deg_s=20.0,
                           location_noise_m=0.1, orientation_noise_deg=20.0)


def test_one_row_draws_one_table_5_6_row_per_env_at_a_random_level():
    env = envs.make("valve", ValveConfig(shape="square", backend="mujoco", disturbance=LEVELS,
                                         disturbance_draw="one_row"))
    state = jax.jit(jax.vmap(env.reset))(jax.random.split(jax.random.PRNGKey(0), 96))
    gain = np.asarray(state.info["experiment"]["disturbance_gain"])       # [96, 6]
    stages = np.asarray(state.info["experiment"]["filter_stages"])        # [96, 2]
    assert ((gain > 0).sum(axis=1) <= 1).all() and gain.max() <= 1.0
    rows = np.where((gain > 0).any(axis=1), gain.argmax(axis=1), len(perturbation.SCALED_FIELDS))
    assert set(rows) == set(range(7))                                   # six rows and "none", all drawn
    noise = rows >= perturbation.SCALED_FIELDS.index("location_noise_m")
    noise &= rows < len(perturbation.SCALED_FIELDS)
    assert not stages[~noise].any()                                     # motion rows and none: no filter
    cases = {tuple(s) for s in stages[noise]}
    assert cases == {(0.0, 0.0), (1.0, 0.0), (1.0, 1.0)}                 # filter cases A, B and C
    assert np.isfinite(np.asarray(state.obs)).all()
    with pytest.raises(ConfigError, match="disturbance_draw"):
        ValveConfig(disturbance_draw="two_rows")
    plain = envs.make("valve", ValveConfig(shape="square", backend="mujoco", disturbance=LEVELS))
    assert "experiment" not in jax.eval_shape(plain.reset, jax.random.PRNGKey(0)).info   # off by default


@pytest.mark.parametrize("fresh", [False, True])
def test_fresh_episodes_draw_new_goals_where_brax_s_reset_repeats_the_first(fresh):
    from brax.envs import training as brax_training
    from baselines.agents import episodes
    env = envs.make("valve", ValveConfig(shape="square", backend="mujoco", target_spread_deg=30.0,
                                         target_random_direction=True))
    wrap = episodes.fresh_episodes_wrap if fresh else brax_training.wrap
    wrapped = wrap(env, episode_length=3, action_repeat=1)

    @jax.jit
    def rollout(key):
        state = wrapped.reset(jax.random.split(key, 4))

        def step(s, _):
            s = wrapped.step(s, jnp.zeros((4, env.action_size)))
            return s, (s.info["target_angle_rad"], s.info["time_s"], s.info["truncation"], s.done)
        first = state.info["target_angle_rad"]
        _, (targets, times, truncation, done) = jax.lax.scan(step, state, (), length=7)
        return first, targets, times, truncation, done
    first, targets, times, truncation, done = (np.asarray(x) for x in rollout(jax.random.PRNGKey(3)))
    # Episodes of 3 steps: steps 3 and 6 finish them (done and truncation kept, as brax's).
    np.testing.assert_array_equal(done[:, 0], [0, 0, 1, 0, 0, 1, 0])
    np.testing.assert_array_equal(truncation[:, 0], [0, 0, 1, 0, 0, 1, 0])
    if fresh:
        assert (targets[2] != first).all() and (targets[5] != targets[2]).all()   # a new goal per episode
        np.testing.assert_allclose(times[2], 0.0)                               # the env's clock restarts
        np.testing.assert_allclose(times[3], env.config.scene.ctrl_dt_s, rtol=1e-5)
    else:
        assert (targets == first).all()                                         # one goal for the run
        np.testing.assert_allclose(times[-1], 7 * env.config.scene.ctrl_dt_s, rtol=1e-5)
