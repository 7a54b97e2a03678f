"""netaif-jax: Network-based Active Inference (NetAIF) as vmapped JAX pytrees on MJX valve envs.

topology.py (static wiring as padded masks), network.py (params/state and Algorithm 1's
step), control_laws.py (error vectors from env state), rollout.py (env + network, scanned
and vmapped), metrics.py, cli.py. The env is known only through its reset/step interface.
"""

__version__ = "0.1.0"
