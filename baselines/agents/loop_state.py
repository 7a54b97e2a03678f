"""What both RL loops (ppo_loop, sac_loop) share: the state as a restored one holds it (so a fresh
run and a restored one run the same compiled programs), and the driver-facing methods."""

from __future__ import annotations

import time
from typing import Dict, Tuple

import jax
import jax.numpy as jnp
import numpy as np


class EpochsAndEvaluation:
    """The part of a loop's interface that is the same for PPO and SAC. A loop sets _epoch (the
    jitted epoch, state donated), evaluator (brax's acting.Evaluator), env_steps_per_epoch, and
    defines params(state); its RunState has `eval_key` and `epoch`."""

    def epoch(self, state) -> Tuple[object, Dict]:
        """One epoch of training steps. The input state is donated (do not reuse it)."""
        start = time.perf_counter()
        state, metrics = self._epoch(state)
        metrics = {f"training/{k}": float(v) for k, v in metrics.items()}
        seconds = time.perf_counter() - start
        metrics.update({"training/sps": self.env_steps_per_epoch / seconds, "training/epoch_s": seconds})
        return state, metrics

    def evaluate(self, state) -> Tuple[object, Dict]:
        """brax's evaluator on num_eval_envs fresh episodes; its key advances inside the state."""
        self.evaluator._key = state.eval_key
        metrics = self.evaluator.run_evaluation(self.params(state), {})
        return state.replace(eval_key=self.evaluator._key), {k: float(np.asarray(v)) for k, v in metrics.items()}

    def epochs_done(self, state) -> int:
        return int(state.epoch)


def as_restored(tree):
    """Every leaf as orbax restores it: its dtype fixed (orbax keeps no weak types) and
    committed to the default device (orbax places each array explicitly), so a fresh and a
    restored state hit the same compiled programs (jit keys on both); and copied, so no two
    leaves share a buffer (brax starts the target critic as the critic itself, and one buffer
    cannot be donated twice)."""
    device = jax.devices()[0]
    return jax.tree_util.tree_map(
        lambda x: jax.device_put(jnp.array(x, dtype=jnp.asarray(x).dtype, copy=True), device), tree)
