"""Throughput of the NetAIF loop against the bare env and bare MJX physics, in one process.

    python scripts/benchmarks/bench_netaif.py --envs 4096 16384 --iterations 200 --out bench.json

For each batch size, three compiled programs over the same per-env models and start state:
  bare:    vmapped mjx.step, n_substeps per control step (the physical ceiling);
  env:     the ValveEnv step with zero actions;
  law:     control law + env step, command = clip(error) (splits the loop's overhead into
           control law and network);
  netaif:  control law + NetAIF network step + env step (the real loop);
  replay:  bare mjx.step again, but replaying the actuator commands the NetAIF loop produced
           (recorded once, untimed). MJX's constraint solver stops early when it converges
           (a while_loop, which under vmap runs until the slowest env is done), so physics of
           a moving, grasping arm costs more per step than physics of an idle one. `replay`
           is the ceiling on the same trajectory: netaif/replay is the loop's own overhead.
  bare_fixed, replay_fixed (opt-in): the same two with the solver's early exit off
           (opt.tolerance = 0), to check that the exit is what separates them.
Each is timed over `--repeats` runs after a warm-up. Ratios are within one process, so they
hold on a noisy machine. Also reports XLA's FLOP estimates per iteration (pre-fusion).
"""

from __future__ import annotations

import argparse
import functools
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

from netaif_jax import runtime  # noqa: E402

PROGRAMS = ("bare", "env", "law", "netaif", "replay", "bare_fixed", "replay_fixed")


def _time(fn, *args, repeats: int) -> float:
    import jax
    jax.block_until_ready(fn(*args))  # warm-up run (after compile)
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn(*args))
        best = min(best, time.perf_counter() - start)
    return best


MJX_ONLY = ("bare", "replay")   # programs of bare mjx.step


def check_which(which, backend: str) -> None:
    """Refuses, before compiling, programs the backend does not have (bare mjx.step on native)."""
    from envs.config_util import fail
    from envs.valve.physics import resolve_backend
    if resolve_backend(backend) != "mjx" and set(which) & set(MJX_ONLY):
        fail("which", list(which), f"{', '.join(sorted(set(which) & set(MJX_ONLY)))} time bare mjx.step, which "
             f"backend {backend!r} does not run; use --backend mjx or leave them out (--which env law netaif)")


def bench_size(n_envs: int, iterations: int, repeats: int, shape: str, case: str, deviation: float,
               which: tuple = ("bare", "env", "law", "netaif", "replay"),
               physics_preset: str = None, backend: str = "mjx") -> dict:
    """Times the programs named in `which` (bare, env, law, netaif, replay) at one batch size,
    under `physics_preset` (envs/valve/config.py's PHYSICS_PRESETS; None: the default), on
    `backend` ("mjx"; "mujoco" runs env, law and netaif only: bare and replay are mjx.step)."""
    import jax
    import jax.numpy as jnp
    from envs.mjx_import import mjx
    from netaif_jax import control_laws, metrics, rollout
    from netaif_jax.config import RunConfig

    check_which(which, backend)
    run = RunConfig().replace(**{"env.shape": shape, "env.case": case, "env.deviation": deviation,
                                 "envs": n_envs, "iterations": iterations, "chunk": iterations,
                                 "env.backend": backend})
    if physics_preset is not None:
        run = run.replace(**{"env.scene.physics_preset": physics_preset})
    experiment = rollout.Experiment(run)
    env = experiment.env
    n_sub = run.env.scene.n_substeps
    key = jax.random.PRNGKey(0)
    compile_s = {}
    setup_start = time.perf_counter()

    start = time.perf_counter()
    init = jax.jit(experiment.init).lower(key).compile()
    params, carry = init(key)
    compile_s["init"] = time.perf_counter() - start
    models, in_axes = experiment.models(carry.model_keys, carry.shape_ids)  # eager: in_axes must stay Python ints

    def bare(data, physics=models):
        step = jax.vmap(mjx.step, in_axes=(in_axes, 0))
        return jax.lax.scan(lambda d, _: (step(physics, d), None), data, None, length=iterations * n_sub)[0]

    def env_only(state):
        step = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))
        zeros = jnp.zeros((n_envs, env.action_size))
        return jax.lax.scan(lambda s, _: (step(models, s, zeros), None), state, None, length=iterations)[0]

    def law_only(carry):
        def one(c, _):
            error, law_state = jax.vmap(
                lambda m, s, p: control_laws.error(env, m, s, p, run.control_law), in_axes=(in_axes, 0, 0))(
                models, c.env_state, c.law_state)
            state = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))(models, c.env_state, jnp.clip(error, -1, 1))
            return c.replace(env_state=state, law_state=law_state), None
        return jax.lax.scan(one, carry, None, length=iterations)[0]

    def netaif(params, carry):
        return experiment.advance(params, carry, iterations)[0]

    def record_ctrl(params, carry):
        def one(c, _):
            c = experiment.iterate(params, c, models, in_axes)[0]
            return c, c.env_state.pipeline_state.ctrl
        return jax.lax.scan(one, carry, None, length=iterations)[1]              # [iterations, B, nu]

    def replay(data, ctrl_sequence, physics=models):
        step = jax.vmap(mjx.step, in_axes=(in_axes, 0))

        def one(d, ctrl):
            d = d.replace(ctrl=ctrl)
            return jax.lax.fori_loop(0, n_sub, lambda _, x: step(physics, x), d), None
        return jax.lax.scan(one, data, ctrl_sequence)[0]

    # Why replay costs more than idle physics: with the solver's early exit turned off
    # (opt.tolerance = 0: no stop on convergence, so solver and line search run to their limits),
    # idle and replayed physics should cost the same if the exit is the whole difference.
    fixed_models = models.replace(opt=models.opt.replace(tolerance=jnp.zeros_like(models.opt.tolerance)))

    bare_fixed = functools.partial(bare, physics=fixed_models)
    replay_fixed = functools.partial(replay, physics=fixed_models)

    ctrl_sequence = jax.jit(record_ctrl)(params, carry) if {"replay", "replay_fixed"} & set(which) else None
    programs = {}
    data0 = carry.env_state.pipeline_state
    for name, fn, args in (("bare", bare, (data0,)),
                           ("env", env_only, (carry.env_state,)),
                           ("law", law_only, (carry,)),
                           ("netaif", netaif, (params, carry)),
                           ("replay", replay, (data0, ctrl_sequence)),
                           ("bare_fixed", bare_fixed, (data0,)),
                           ("replay_fixed", replay_fixed, (data0, ctrl_sequence))):
        if name not in which:
            continue
        start = time.perf_counter()
        programs[name] = (jax.jit(fn).lower(*args), args)
        compile_s[name] = time.perf_counter() - start      # tracing + lowering (Python, serial)

    # XLA compiles in parallel threads (it releases the GIL): on a GPU host this turns ~5 x 20 s
    # of serial compiles into about the longest one. Each program's figure is its tracing plus
    # its own compile, measured in its thread (so slightly inflated by the others).
    def compile_one(name):
        start = time.perf_counter()
        compiled = programs[name][0].compile()
        return name, compiled, time.perf_counter() - start

    from concurrent.futures import ThreadPoolExecutor
    start = time.perf_counter()
    with ThreadPoolExecutor(max_workers=len(programs)) as pool:
        for name, compiled, seconds in pool.map(compile_one, list(programs)):
            programs[name] = (compiled, programs[name][1])
            compile_s[name] += seconds
    compile_s["parallel_compile_wall"] = time.perf_counter() - start

    result = {"envs": n_envs, "iterations": iterations, "n_substeps": n_sub, "compile_s": compile_s,
              "physics_preset": run.env.scene.physics_preset,
              "solver": {k: getattr(run.env.scene, k) for k in ("sim_dt_s", "solver_iterations", "ls_iterations",
                                                                 "solver_tolerance", "cone", "impratio")},
              "setup_wall_s": time.perf_counter() - setup_start}   # init, recording, every compile
    for name, (compiled, args) in programs.items():
        seconds = _time(compiled, *args, repeats=repeats)
        result[f"{name}_physics_steps_per_s"] = n_envs * iterations * n_sub / seconds
        result[f"{name}_control_steps_per_s"] = n_envs * iterations / seconds
        result[f"{name}_s"] = seconds
    sps = {name: result[f"{name}_physics_steps_per_s"] for name in programs}
    for top, bottom in (("env", "bare"), ("netaif", "env"), ("law", "env"), ("netaif", "law"),
                        ("netaif", "bare"), ("replay", "bare"), ("netaif", "replay"),
                        ("replay_fixed", "bare_fixed"), ("bare_fixed", "bare")):
        if top in sps and bottom in sps:                   # only the pairs whose programs ran
            result[f"{top}_over_{bottom}"] = sps[top] / sps[bottom]
    result["network"] = experiment.topology.counts()
    if "netaif" not in which:
        return result
    flops_total = metrics.compiled_flops(programs["netaif"][0]) / n_envs
    result["flops_per_iteration"] = {
        "netaif_loop": flops_total,
        "network": experiment.network_flops_per_iteration(params, carry),
        "estimate": "XLA cost analysis (pre-fusion); a scan body is counted once",
    }
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, nargs="+", default=[4096, 16384])
    parser.add_argument("--iterations", type=int, default=200)
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--shape", default="mixed")
    parser.add_argument("--case", default="A")
    parser.add_argument("--deviation", type=float, default=0.75)
    parser.add_argument("--out", default=None)
    parser.add_argument("--which", nargs="+", default=["bare", "env", "law", "netaif", "replay"], choices=PROGRAMS,
                        help="programs to time (see above)")
    args = parser.parse_args(argv)
    runtime.configure()
    import jax
    import mujoco
    rows = []
    for n in args.envs:
        row = bench_size(n, args.iterations, args.repeats, args.shape, args.case, args.deviation,
                         tuple(args.which))
        rows.append(row)
        line = f"envs {n:>6}: " + "  ".join(f"{name} {row[f'{name}_physics_steps_per_s']:,.0f}" for name in args.which)
        line += " physics steps/s | " + "  ".join(f"{k.replace('_over_', '/')} {v:.3f}" for k, v in row.items()
                                                   if "_over_" in k)
        print(line, flush=True)
    report = {"device": jax.devices()[0].device_kind, "platform": jax.devices()[0].platform,
              "jax": jax.__version__, "mujoco": mujoco.__version__,
              "date": time.strftime("%Y-%m-%d"), "shape": args.shape, "case": args.case,
              "deviation": args.deviation, "rows": rows}
    if args.out:
        with open(args.out, "w") as f:
            json.dump(report, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
