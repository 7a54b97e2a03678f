"""Throughput of the valve environment: bare MJX physics vs the env wrapper, per batch size.

For each batch size, in one process:
  1. bare physics: a jitted lax.scan of `jax.vmap(mjx.step, in_axes=(in_axes, 0))(models, data)`
     over steps * n_substeps physics steps, from the env's reset data;
  2. the env wrapper: a jitted lax.scan of the batched `env.step_with` with zero actions over
     `steps` control steps (each n_substeps physics steps), from the env's reset state.
Both are compiled (warm-up) first, then timed over 3 repeats with block_until_ready.
Throughput is physics steps per second summed over the batch: envs * physics steps / s.

The per-env model leaves that carry a batch axis are passed to both programs as arguments,
the rest are closed over as constants (as brax and Playground do); both programs see the
models the same way, so the ratio env/bare is the cost of the wrapper alone.

    python scripts/bench_env.py --envs 4096 16384 --steps 200 --out bench.json
    python scripts/bench_env.py --envs 8 --steps 10          # CPU smoke check
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time

REPEATS = 3


def parse_args(argv=None):
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--envs", type=int, nargs="+", default=[4096, 16384], help="batch sizes")
    p.add_argument("--steps", type=int, default=200, help="control steps per timed rollout")
    p.add_argument("--shape", default="mixed", help="square, triangle, circle or mixed")
    p.add_argument("--case", default="A", help="randomization case: default, A, B or C")
    p.add_argument("--deviation", type=float, default=0.75)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--out", default=None, help="optional JSON output path")
    return p.parse_args(argv)


def _split_models(models, in_axes):
    """(batched leaves, rebuild(batched leaves) -> models): only batched leaves get traced."""
    import jax
    leaves, treedef = jax.tree_util.tree_flatten(models)
    axes = treedef.flatten_up_to(in_axes)
    batched_idx = [i for i, ax in enumerate(axes) if ax == 0]
    constants = [None if ax == 0 else leaf for leaf, ax in zip(leaves, axes)]

    def rebuild(batched_leaves):
        full = list(constants)
        for i, leaf in zip(batched_idx, batched_leaves):
            full[i] = leaf
        return jax.tree_util.tree_unflatten(treedef, full)

    return [leaves[i] for i in batched_idx], rebuild


def _time(fn, *args):
    """(compile+first-run seconds, [REPEATS run seconds], last output) of a jitted fn."""
    import jax
    start = time.perf_counter()
    out = jax.block_until_ready(fn(*args))
    warmup = time.perf_counter() - start
    times = []
    for _ in range(REPEATS):
        start = time.perf_counter()
        out = jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - start)
    return warmup, times, out


def bench_one(env, n_envs: int, steps: int, seed: int) -> dict:
    import jax
    import jax.numpy as jnp
    from envs.mjx_import import mjx

    n_sub = env.config.scene.n_substeps
    key = jax.random.PRNGKey(seed)
    model_key, reset_key = jax.random.split(key)
    models, in_axes = env.randomize(jax.random.split(model_key, n_envs))
    batched_leaves, rebuild = _split_models(models, in_axes)

    reset = jax.jit(lambda leaves, keys: jax.vmap(env.reset_with, in_axes=(in_axes, 0))(rebuild(leaves), keys))
    start = time.perf_counter()
    state0 = jax.block_until_ready(reset(batched_leaves, jax.random.split(reset_key, n_envs)))
    reset_s = time.perf_counter() - start

    physics_steps = steps * n_sub

    @jax.jit
    def bare(leaves, data):
        m = rebuild(leaves)
        step = jax.vmap(mjx.step, in_axes=(in_axes, 0))
        data, _ = jax.lax.scan(lambda d, _: (step(m, d), None), data, None, length=physics_steps)
        return data

    @jax.jit
    def wrapped(leaves, state):
        m = rebuild(leaves)
        step = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))
        actions = jnp.zeros((n_envs, env.action_size))
        state, _ = jax.lax.scan(lambda s, _: (step(m, s, actions), None), state, None, length=steps)
        return state

    bare_warm, bare_times, _ = _time(bare, batched_leaves, state0.pipeline_state)
    env_warm, env_times, final = _time(wrapped, batched_leaves, state0)
    work = n_envs * physics_steps
    bare_sps = work / statistics.median(bare_times)
    env_sps = work / statistics.median(env_times)
    failed = int(jnp.sum(final.info["failed"] > 0))
    return {
        "envs": n_envs, "control_steps": steps, "physics_steps": physics_steps, "n_substeps": n_sub,
        "reset_compile_and_run_s": reset_s,
        "bare_warmup_s": bare_warm, "bare_times_s": bare_times, "bare_physics_steps_per_s": bare_sps,
        "env_warmup_s": env_warm, "env_times_s": env_times, "env_physics_steps_per_s": env_sps,
        "env_control_steps_per_s": n_envs * steps / statistics.median(env_times),
        "ratio_env_over_bare": env_sps / bare_sps,
        "env_failed_envs": failed,
    }


def main(argv=None) -> int:
    args = parse_args(argv)
    from envs.config_util import ConfigError, check_positive_int
    from envs.valve.config import ValveConfig
    try:  # validate before importing jax or compiling anything
        config = ValveConfig(shape=args.shape, case=args.case, deviation=args.deviation)
        check_positive_int("steps", args.steps)
        for n in args.envs:
            check_positive_int("envs", n)
    except ConfigError as error:
        print(f"bench_env: error: {error}", file=sys.stderr)
        return 2

    from netaif_jax import runtime
    runtime.configure()
    import importlib.metadata
    import envs.mjx_import  # noqa: F401  first: keeps mjx's 'Failed to import warp' off stdout
    import jax
    import mujoco
    import envs

    device = jax.devices()[0]
    try:
        mjx_version = importlib.metadata.version("mujoco-mjx")
    except importlib.metadata.PackageNotFoundError:
        mjx_version = "unknown"
    info = {
        "device_kind": device.device_kind, "platform": device.platform, "n_devices": jax.device_count(),
        "jax_version": jax.__version__, "mujoco_version": mujoco.__version__, "mjx_version": mjx_version,
        "shape": args.shape, "case": args.case, "deviation": args.deviation, "repeats": REPEATS,
    }
    print(f"device: {info['device_kind']} ({info['platform']}, {info['n_devices']} device(s)); "
          f"jax {info['jax_version']}, mujoco {info['mujoco_version']}, mujoco-mjx {mjx_version}")
    print(f"valve env: shape={args.shape} case={args.case} deviation={args.deviation}, "
          f"{args.steps} control steps x {config.scene.n_substeps} substeps, median of {REPEATS}")

    env = envs.make("valve", config)
    results = []
    header = (f"{'envs':>7} {'bare phys/s':>14} {'env phys/s':>14} {'env/bare':>9} "
              f"{'bare s':>8} {'env s':>8} {'warm-up bare/env s':>19}")
    print(header)
    print("-" * len(header))
    for n in args.envs:
        r = bench_one(env, n, args.steps, args.seed)
        results.append(r)
        print(f"{n:>7} {r['bare_physics_steps_per_s']:>14,.0f} {r['env_physics_steps_per_s']:>14,.0f} "
              f"{r['ratio_env_over_bare']:>9.3f} {statistics.median(r['bare_times_s']):>8.3f} "
              f"{statistics.median(r['env_times_s']):>8.3f} "
              f"{r['bare_warmup_s']:>9.1f}/{r['env_warmup_s']:<9.1f}", flush=True)
        if r["env_failed_envs"]:
            print(f"  warning: {r['env_failed_envs']} of {n} envs marked failed under zero actions")

    if args.out:
        with open(args.out, "w") as f:
            json.dump({**info, "results": results}, f, indent=2)
        print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
