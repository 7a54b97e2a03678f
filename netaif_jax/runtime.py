"""Process-wide JAX settings for the CLI, scripts and tests: the persistent compile cache and,
on request, exact CPU arithmetic.

Call `configure()` before the first jax computation. By default it never changes numerics;
`exact=True` does (see EXACT_CPU_FLAGS), and never overrides a flag the user set in XLA_FLAGS.
"""

from __future__ import annotations

import os
import re
import sys

DEFAULT_CACHE_DIR = os.path.join(os.path.expanduser("~"), ".cache", "netaif_jax", "xla")

# Exact mode: no fused multiply-add on the CPU. XLA's CPU compiler lets LLVM contract every
# a*b+c it sees inside one fused kernel into an FMA (one rounding instead of two), and which
# mul/add pairs share a kernel depends on fusion decisions, which depend on array shapes. So a
# block of 2 envs and a batch of 8 round differently (measured: 0.007 deg apart after 20 NetAIF
# iterations on 8 envs). Capping the ISA at AVX (no FMA3) removes contraction altogether; then
# the single-device programs for 2 and for 8 envs agree bit for bit, which is what makes a
# sharded batch (rollout.DeviceBlocks) equal a single device. Cost: ~12% CPU throughput (8
# envs, 2-core AMD EPYC), and CPU numbers differ from the default mode by float rounding
# (amplified by contact). GPU programs are unaffected (these are CPU-only flags).
EXACT_CPU_FLAGS = {"xla_cpu_max_isa": "AVX"}
EXACT_ENV = "NETAIF_JAX_EXACT"


def _add_xla_flags(flags: dict) -> None:
    """Appends --name=value to XLA_FLAGS for every name the user has not set there already."""
    current = os.environ.get("XLA_FLAGS", "")
    present = set(re.findall(r"--([A-Za-z0-9_]+)", current))
    extra = [f"--{name}={value}" for name, value in flags.items() if name not in present]
    if extra:
        os.environ["XLA_FLAGS"] = " ".join([current] + extra).strip()


def exact_requested() -> bool:
    return os.environ.get(EXACT_ENV, "").strip().lower() in ("1", "true", "yes", "on")


def configure(cache_dir: str | None = None, min_compile_time_s: float = 0.5,
              exact: bool | None = None) -> str:
    """Enables JAX's persistent compilation cache (env NETAIF_JAX_CACHE overrides the folder).

    MJX programs take ~20 s to compile on a CPU; the cache turns every later run of the same
    program into a ~1 s load. exact (default: env NETAIF_JAX_EXACT=1): EXACT_CPU_FLAGS, so a
    batch sharded over several CPU devices equals one device bit for bit; it must be chosen
    before jax creates its CPU backend (the first computation), else this raises.
    Returns the cache folder ('' when disabled with NETAIF_JAX_CACHE=off).
    """
    exact = exact_requested() if exact is None else exact
    # MuJoCo picks its GL backend once, when it is imported: headless EGL (GPU drivers or
    # Mesa's software EGL) unless the user chose, but only where libEGL loads. With
    # MUJOCO_GL=egl and no libEGL, `import mujoco` itself fails (PyOpenGL raises while
    # importing), which would take every command down, not just the pictures. A context is
    # made only when a picture is rendered (envs/valve/render.py).
    if sys.platform.startswith("linux") and "MUJOCO_GL" not in os.environ and egl_loadable():
        os.environ["MUJOCO_GL"] = "egl"
    if exact:
        from jax._src import xla_bridge
        if xla_bridge.backends_are_initialized() and not is_exact():
            raise RuntimeError("exact CPU mode must be configured before the first jax computation "
                               f"(set {EXACT_ENV}=1 or call runtime.configure(exact=True) first)")
        _add_xla_flags(EXACT_CPU_FLAGS)
    cache_dir = cache_dir or os.environ.get("NETAIF_JAX_CACHE", DEFAULT_CACHE_DIR)
    import jax
    if cache_dir == "off":
        return ""
    os.makedirs(cache_dir, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", cache_dir)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", min_compile_time_s)
    jax.config.update("jax_persistent_cache_min_entry_size_bytes", 0)
    return cache_dir


def egl_loadable() -> bool:
    """Whether this machine has a libEGL that loads (so MUJOCO_GL=egl cannot break imports)."""
    import ctypes
    import ctypes.util
    name = ctypes.util.find_library("EGL")
    if not name:
        return False
    try:
        ctypes.CDLL(name)
    except OSError:
        return False
    return True


def is_exact() -> bool:
    """Whether this process's XLA_FLAGS carry the exact-mode CPU flags."""
    current = os.environ.get("XLA_FLAGS", "")
    return all(re.search(rf"--{name}={value}\b", current) for name, value in EXACT_CPU_FLAGS.items())


def initialize_distributed() -> tuple:
    """jax.distributed.initialize from the environment. Returns (process_id, num_processes).

    JAX_COORDINATOR_ADDRESS (host:port of process 0), JAX_NUM_PROCESSES and JAX_PROCESS_ID,
    when set, are passed on; otherwise JAX detects its cluster (Slurm: srun sets everything).
    Call it after configure() and before any jax computation. See docs/distributed.md.
    """
    import jax
    kwargs = {}
    if os.environ.get("JAX_NUM_PROCESSES"):
        kwargs["num_processes"] = int(os.environ["JAX_NUM_PROCESSES"])
    if os.environ.get("JAX_PROCESS_ID"):
        kwargs["process_id"] = int(os.environ["JAX_PROCESS_ID"])
    # A hung peer must fail the job, not block it forever (JAX's default waits 5 minutes).
    timeout_s = int(os.environ.get("NETAIF_JAX_DISTRIBUTED_TIMEOUT_S", "300"))
    jax.distributed.initialize(initialization_timeout=timeout_s, **kwargs)
    return jax.process_index(), jax.process_count()


def machine() -> str:
    """What ran this process, in words: the accelerator's kind, or the CPU model and the cores
    this process may use (its affinity), e.g. "AMD EPYC 9R14, 2 cores"."""
    import os
    import jax
    device = jax.devices()[0]
    if device.platform != "cpu":
        return device.device_kind
    model = "CPU"
    try:
        with open("/proc/cpuinfo") as f:
            model = next((line.split(":", 1)[1].strip() for line in f if line.startswith("model name")), model)
    except OSError:
        pass
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    return f"{model}, {cores} cores"
