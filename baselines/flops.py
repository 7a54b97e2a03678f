"""XLA's FLOP estimate of one call of a learner function, and zero batches to trace it on.

Shared by the agents' cost models (baselines/agents/) and models.training_flops. Naive,
pre-fusion counts; a scan body is counted once.
"""

from __future__ import annotations

from typing import Tuple

import jax
import jax.numpy as jnp


def of_call(fn, *args) -> float:
    """XLA's FLOP estimate of one call of `fn(*args)` (naive, pre-fusion; scans counted once)."""
    from netaif_jax.metrics import compiled_flops
    return compiled_flops(jax.jit(fn).lower(*args).compile())


def zero_transitions(observation_size: int, action_size: int, leading: Tuple[int, ...], distribution_size: int = 0):
    """Zero brax Transitions [*leading] with the extras brax's PPO loss (distribution_size > 0)
    or SAC loss reads."""
    from brax.training.types import Transition
    zeros = lambda *tail: jnp.zeros(leading + tail)
    policy_extras = ({"log_prob": zeros(), "raw_action": zeros(action_size),
                      "distribution_params": zeros(distribution_size)} if distribution_size else {})
    return Transition(observation=zeros(observation_size), action=zeros(action_size), reward=zeros(),
                      discount=jnp.ones(leading), next_observation=zeros(observation_size),
                      extras={"state_extras": {"truncation": zeros()}, "policy_extras": policy_extras})
