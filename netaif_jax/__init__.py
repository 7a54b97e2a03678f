"""netaif-jax: Network-based Active Inference (NetAIF) as vmapped JAX pytrees on MJX valve envs.

The core: topology.py (static wiring as padded masks), network.py (params/state and
Algorithm 1's step), control_laws.py (error vectors from env state), rollout.py (env +
network, scanned and vmapped), metrics.py, checkpoint/export/deploy. The env is known only
through its reset/step interface; nothing here imports baselines/, sweeps/ or experiments/
(the layers above it). For scripts: `netaif_jax.run(...)`, `netaif_jax.export_controller(...)`
and `netaif_jax.load_controller(...)` (api.py).
"""

__version__ = "0.1.0"


def __getattr__(name):
    # Lazy: `import netaif_jax` stays cheap (no JAX) until an entry point is used.
    if name in ("run", "RunResult", "resolve_config", "export_controller", "load_controller"):
        from netaif_jax import api
        return getattr(api, name)
    if name == "RunConfig":
        from netaif_jax.config import RunConfig
        return RunConfig
    raise AttributeError(f"module 'netaif_jax' has no attribute {name!r}")
