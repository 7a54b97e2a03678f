"""Process-wide JAX settings for the CLI, scripts and tests: the persistent compile cache.

Call `configure()` before the first jax computation. It never changes numerics.
"""

from __future__ import annotations

import os

DEFAULT_CACHE_DIR = os.path.join(os.path.expanduser("~"), ".cache", "netaif_jax", "xla")


def configure(cache_dir: str | None = None, min_compile_time_s: float = 0.5) -> str:
    """Enables JAX's persistent compilation cache (env NETAIF_JAX_CACHE overrides the folder).

    MJX programs take ~20 s to compile on a CPU; the cache turns every later run of the same
    program into a ~1 s load. Returns the cache folder ('' when disabled with NETAIF_JAX_CACHE=off).
    """
    cache_dir = cache_dir or os.environ.get("NETAIF_JAX_CACHE", DEFAULT_CACHE_DIR)
    import jax
    if cache_dir == "off":
        return ""
    os.makedirs(cache_dir, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_compile_time_s)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return cache_dir
