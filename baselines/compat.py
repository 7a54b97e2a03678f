"""The compatibility shim between brax 0.14.2 and jax >= 0.10. Nothing else lives here.

brax's PPO/SAC trainers call `jax.device_put_replicated`, which jax 0.10 removed from the
public namespace (the fix is upstream, in no brax release yet). The implementation still
exists in `jax._src.api`; `install()` re-exports it, and does nothing on a jax that has it.
(brax's own trainers run only where rl.train times them; the runs themselves train through
baselines/agents/ppo_loop.py and sac_loop.py, which use neither pmap nor replication.)
"""

from __future__ import annotations

import jax


def install() -> bool:
    """Installs the shim where needed. Returns True if it was needed."""
    if hasattr(jax, "device_put_replicated"):
        return False
    from jax._src import api
    jax.device_put_replicated = api.device_put_replicated
    return True
