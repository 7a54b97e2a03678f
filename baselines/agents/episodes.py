"""Training episodes that start afresh: brax's training wrap with a reset that draws a new episode.

brax's AutoResetWrapper restarts a finished env from its *first* state (`first_pipeline_state`,
`first_obs`) and keeps its `info`, so everything the valve env draws at reset (the goal under
goal randomization, a `disturbance_draw` row and level, the sensor-noise keys) is drawn once
per env for the whole run, and what the env carries in `info` (time, the valve's walk offset,
the filter's estimate) runs on across episodes: a random walk of 2 mm per step drifts without
bound over a run of many episodes. `fresh_episodes_wrap` is brax's `envs.training.wrap` with
that last layer replaced by `FreshAutoReset`: a finished env is reset with a new key, and its
physics, observation and every `info` entry the env's own reset makes are the new episode's,
while the episode bookkeeping of brax's EpisodeWrapper (steps, truncation, episode metrics) is
kept, so learners read the finished step exactly as with brax's wrapper.

The reset runs under `lax.cond` only on steps where some env finished (every episode_length
steps when episodes end together), so other steps cost what they cost before.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Wrapper

FRESH_KEY = "fresh_episode_key"   # info: each env's key chain for its next episode [envs, 2]


def fresh_episodes_wrap(env, episode_length: int, action_repeat: int, randomization_fn=None):
    """A `wrap_env_fn(env, episode_length, action_repeat, randomization_fn)` for the loops:
    brax's domain-randomization (or plain) vmap and episode wrappers, then FreshAutoReset."""
    from brax.envs.wrappers import training as wrappers
    own_keys = tuple(jax.eval_shape(env.reset, jax.random.PRNGKey(0)).info)   # what the env's reset makes
    inner = (wrappers.DomainRandomizationVmapWrapper(env, randomization_fn) if randomization_fn
             else wrappers.VmapWrapper(env))
    return FreshAutoReset(wrappers.EpisodeWrapper(inner, episode_length, action_repeat), own_keys)


class FreshAutoReset(Wrapper):
    """Resets a finished env with a new key (see the module docstring). own_keys: the info
    entries the raw env's reset makes, which a new episode replaces."""

    def __init__(self, env, own_keys):
        super().__init__(env)
        self.own_keys = tuple(own_keys)

    def reset(self, rng: jax.Array):
        state = self.env.reset(rng)
        state.info[FRESH_KEY] = jax.vmap(lambda k: jax.random.fold_in(k, 1))(rng)
        return state

    def step(self, state, action: jax.Array):
        if "steps" in state.info:   # as brax's AutoResetWrapper: a finished episode's count restarts
            state.info.update(steps=jnp.where(state.done, jnp.zeros_like(state.info["steps"]), state.info["steps"]))
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        return jax.lax.cond(jnp.any(state.done > 0), self._renew, lambda s: s, state)

    def _renew(self, state):
        keys = jax.vmap(jax.random.split)(state.info[FRESH_KEY])    # [envs, 2, 2]
        fresh = self.env.reset(keys[:, 1])
        done = state.done > 0

        def where(new, old):
            return jnp.where(jnp.reshape(done, done.shape + (1,) * (old.ndim - 1)), new, old)
        info = dict(state.info)
        for key in self.own_keys:
            info[key] = jax.tree_util.tree_map(where, fresh.info[key], state.info[key])
        info[FRESH_KEY] = where(keys[:, 0], state.info[FRESH_KEY])
        return state.replace(pipeline_state=jax.tree_util.tree_map(where, fresh.pipeline_state, state.pipeline_state),
                             obs=where(fresh.obs, state.obs), info=info)
