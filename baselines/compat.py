"""The compatibility shims between brax 0.14.2 and jax >= 0.10. Nothing else lives here.

1. brax's PPO/SAC trainers call `jax.device_put_replicated`, which jax 0.10 removed from the
   public namespace (the fix is upstream, in no brax release yet). The implementation still
   exists in `jax._src.api`; `install()` re-exports it, and does nothing on a jax that has it.
2. brax's SAC evaluates the restored state before training (sac/train.py, when num_evals > 1)
   through `_unpmap`, which reads `.addressable_shards`; its own `restore_checkpoint_path` loads
   NumPy arrays, which have none, so every resumed SAC segment failed there. `install()` wraps
   `_unpmap` to take the first device's copy of a NumPy array the same way.
"""

from __future__ import annotations

import jax
import numpy as np


def install() -> bool:
    """Installs both shims where needed. Returns True if the first one was needed."""
    _install_sac_unpmap()
    if hasattr(jax, "device_put_replicated"):
        return False
    from jax._src import api
    jax.device_put_replicated = api.device_put_replicated
    return True


def _install_sac_unpmap() -> None:
    from brax.training.agents.sac import train as sac_train
    original = getattr(sac_train, "_unpmap", None)
    if original is None or getattr(original, "_netaif_shim", False):
        return

    def unpmap(tree):
        # [devices, ...] -> [...]: brax's own way for jax arrays, index 0 for NumPy ones.
        if any(isinstance(x, np.ndarray) for x in jax.tree_util.tree_leaves(tree)):
            return jax.tree_util.tree_map(
                lambda x: np.asarray(x)[0] if isinstance(x, np.ndarray) else x.addressable_shards[0].data.squeeze(0),
                tree)
        return original(tree)

    unpmap._netaif_shim = True
    sac_train._unpmap = unpmap
