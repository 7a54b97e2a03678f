"""The native step's host call as a named XLA FFI target (envs/ffi_callback.py): it computes what
the Python function computes, batches under vmap, raises the function's error, and, unlike
jax.pure_callback, its programs reach the persistent compilation cache and load in a new process."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from envs import ffi_callback


def _affine(args, results):
    x, y = args
    results[0][...] = 2.0 * x + y
    results[1][...] = x.sum(axis=-1, keepdims=True)


def _call(x, y):
    name = ffi_callback.register("netaif_test_affine", _affine)
    shapes = (jax.ShapeDtypeStruct(x.shape, x.dtype), jax.ShapeDtypeStruct(x.shape[:-1] + (1,), x.dtype))
    return jax.ffi.ffi_call(name, shapes, vmap_method="broadcast_all")(x, y)


def test_a_host_function_runs_as_a_target_alone_and_under_vmap():
    x = np.arange(6, dtype=np.float32).reshape(2, 3)
    y = np.ones((2, 3), np.float32)
    out, total = jax.jit(_call)(x, y)
    np.testing.assert_array_equal(out, 2 * x + y)
    np.testing.assert_array_equal(total, x.sum(-1, keepdims=True))
    batch = np.stack([x, x + 10])                         # [2, 2, 3]; y broadcast over the batch
    out_b, total_b = jax.jit(jax.vmap(_call, in_axes=(0, None)))(batch, y)
    np.testing.assert_array_equal(out_b, 2 * batch + y)
    np.testing.assert_array_equal(total_b, batch.sum(-1, keepdims=True))


def test_an_exception_in_the_host_function_raises_from_the_call_and_the_target_still_works():
    def picky(args, results):
        if (args[0] < 0).any():
            raise ValueError("negative input")
        results[0][...] = np.sqrt(args[0])
    name = ffi_callback.register("netaif_test_picky", picky)
    run = jax.jit(lambda x: jax.ffi.ffi_call(name, jax.ShapeDtypeStruct(x.shape, x.dtype))(x))
    with pytest.raises(Exception, match="netaif_test_picky: ValueError: negative input"):
        jax.block_until_ready(run(-jnp.ones(3)))
    np.testing.assert_allclose(run(jnp.full(3, 4.0)), 2.0)


def test_the_native_targets_are_named_by_the_model_so_equal_envs_share_them():
    import envs
    a = envs.make("valve", backend="mujoco", shape="square").physics
    b = envs.make("valve", backend="mujoco", shape="square").physics
    c = envs.make("valve", backend="mujoco", shape="triangle").physics
    assert a._step_target == b._step_target and a._step_target.startswith("netaif_native_step_")
    assert c._step_target != a._step_target


PROGRAM = textwrap.dedent("""
    import sys
    from netaif_jax import runtime
    runtime.configure(min_compile_time_s=0.0)
    import jax, jax.numpy as jnp
    from jax import monitoring
    hits = []
    monitoring.register_event_listener(lambda event, **_: hits.append(event) if event.endswith("cache_hits") else None)
    import envs
    env = envs.make("valve", backend="mujoco", shape="square")
    state = jax.jit(env.reset)(jax.random.PRNGKey(0))
    step = jax.jit(env.step)
    for _ in range(3):
        state = step(state, jnp.full(7, 0.1))
    print(f"hits={len(hits)} angle={float(state.obs[0]):.9f}")
""")


def test_a_native_program_loads_from_the_persistent_cache_in_a_new_process(tmp_path):
    """jax writes no program with a pure_callback to the persistent cache; with the FFI target the
    second process finds the step program there, and steps the same."""
    env = dict(os.environ, NETAIF_JAX_CACHE=str(tmp_path / "cache"))
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    runs = [subprocess.run([sys.executable, "-c", PROGRAM], env=env, cwd=root, capture_output=True, text=True,
                           timeout=300) for _ in range(2)]
    for r in runs:
        assert r.returncode == 0, r.stderr[-2000:]
    first, second = (r.stdout.strip().splitlines()[-1] for r in runs)
    hits = [int(line.split()[0].split("=")[1]) for line in (first, second)]
    assert hits[1] >= hits[0] + 2, (first, second)   # the reset and the step program came from the cache
    assert first.split()[1] == second.split()[1]
