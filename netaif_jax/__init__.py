"""netaif-jax: Network-based Active Inference (NetAIF) as vmapped JAX pytrees on MJX valve envs.

The core: topology.py (static wiring as padded masks), network.py (params/state and
Algorithm 1's step), control_laws.py (error vectors from env state), rollout.py (env +
network, scanned and vmapped), metrics.py. The env is known only through its reset/step
interface. For scripts: `netaif_jax.run(...)` (api.py), `sweeps.sweep(...)`,
`baselines.train(...)`, `netaif_jax.export_controller(...)`.
"""

__version__ = "0.1.0"


def __getattr__(name):
    # Lazy: `import netaif_jax` stays cheap (no JAX) until an entry point is used.
    if name in ("run", "RunResult", "resolve_config"):
        from netaif_jax import api
        return getattr(api, name)
    if name == "RunConfig":
        from netaif_jax.config import RunConfig
        return RunConfig
    if name in ("export_controller", "load_controller"):
        from netaif_jax import cli_deploy
        return getattr(cli_deploy, name)
    raise AttributeError(f"module 'netaif_jax' has no attribute {name!r}")
