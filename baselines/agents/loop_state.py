"""What both RL loops (ppo_loop, sac_loop) do to a state so that a fresh run and a restored one
run the same compiled programs."""

from __future__ import annotations

import jax
import jax.numpy as jnp


def as_restored(tree):
    """Every leaf as orbax restores it: its dtype fixed (orbax keeps no weak types) and
    committed to the default device (orbax places each array explicitly), so a fresh and a
    restored state hit the same compiled programs (jit keys on both); and copied, so no two
    leaves share a buffer (brax starts the target critic as the critic itself, and one buffer
    cannot be donated twice)."""
    device = jax.devices()[0]
    return jax.tree_util.tree_map(
        lambda x: jax.device_put(jnp.array(x, dtype=jnp.asarray(x).dtype, copy=True), device), tree)
