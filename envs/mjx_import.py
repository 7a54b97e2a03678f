"""Imports mujoco.mjx quietly, and names the XLA options MJX's programs compile with on a CPU.

mjx 3.17 prints 'Failed to import warp' on stdout when the optional warp backend is absent,
which would corrupt the CLI's --json output.
"""

import contextlib
import io
import os
import re

with contextlib.redirect_stdout(io.StringIO()):
    from mujoco import mjx  # noqa: F401

__all__ = ["mjx", "MJX_CPU_COMPILER_OPTIONS", "compiler_options"]

# XLA's CPU fusion emitters (on by default in jax 0.10.2) make MJX's step programs about 13x
# slower to run and 30% slower to compile on a CPU: the 12-env, 100-step turn rollout of the
# tests runs in 17 s with them and 1.3 s without, and compiles in 56 s against 40 s
# (2-core AMD EPYC; BENCHMARKS.md, "MJX on a CPU"). The legacy emitters give the same
# program other kernels, so MJX numbers on a CPU differ from the fusion emitters' by float
# rounding (amplified by contact); native MuJoCo's programs are left alone, because they run
# no faster without the emitters and RL training there would round differently mid-run.
MJX_CPU_COMPILER_OPTIONS = {"xla_cpu_use_fusion_emitters": False}


def compiler_options(backend: str):
    """XLA options (`jax.jit(..., compiler_options=...)`) for a program that steps `backend`
    physics: MJX_CPU_COMPILER_OPTIONS for "mjx" on a CPU, else None (XLA's defaults). A user
    who sets xla_cpu_use_fusion_emitters in XLA_FLAGS keeps their choice."""
    import jax
    if backend != "mjx" or jax.default_backend() != "cpu":
        return None
    user_set = set(re.findall(r"--([A-Za-z0-9_]+)", os.environ.get("XLA_FLAGS", "")))
    options = {k: v for k, v in MJX_CPU_COMPILER_OPTIONS.items() if k not in user_set}
    return options or None
