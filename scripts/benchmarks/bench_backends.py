"""NetAIF control steps per second on each physics backend, in one process, at several batch sizes.

    python scripts/benchmarks/bench_backends.py --sizes 64 1024 4096 --iterations 10 --out docs/backends/bench_cpu.json

For every size, each backend compiles the NetAIF loop (rollout.Experiment: control law,
network and env, the library defaults, mixed shapes) and then runs the same first
`--iterations` iterations from the same init (MJX: `--mjx-iterations`, the first of them),
timed after compiling; the ratio is native
MuJoCo over MJX in the same process (machines are noisy: compare ratios, not absolute
numbers across runs). Rows are written as they finish and a rerun skips sizes already in
--out. Prints a markdown table.
"""

from __future__ import annotations

import argparse
import datetime
import json
import os
import platform
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))


def measure(backend: str, envs: int, iterations: int) -> dict:
    import jax
    from netaif_jax import rollout
    from netaif_jax.config import RunConfig
    run = RunConfig().replace(envs=envs, iterations=iterations, chunk=iterations,
                              **{"env.shape": "mixed", "env.backend": backend})
    experiment = rollout.Experiment(run)
    key = jax.random.PRNGKey(run.seed)
    init_fn, advance_fn, compile_s = experiment.compile(key)
    params, carry = jax.block_until_ready(init_fn(key))
    start = time.perf_counter()
    carry, outputs = jax.block_until_ready(advance_fn(params, carry))
    wall_s = time.perf_counter() - start
    import numpy as np
    return {"backend": backend, "envs": envs, "iterations": iterations, "compile_s": compile_s, "wall_s": wall_s,
            "control_steps_per_s": envs * iterations / wall_s,
            "median_error_deg_after": float(np.median(np.asarray(outputs.error_deg[-1])))}


def markdown(rows) -> str:
    lines = ["| envs | iterations (native / MJX) | native MuJoCo control steps/s | MJX control steps/s | native / MJX "
             "| compile native / MJX (s) |", "| ---: | ---: | ---: | ---: | ---: | ---: |"]
    sizes = sorted({r["envs"] for r in rows})
    for n in sizes:
        by = {r["backend"]: r for r in rows if r["envs"] == n}
        if set(by) != {"mujoco", "mjx"}:
            continue
        native, mjx = by["mujoco"], by["mjx"]
        lines.append(f"| {n:,} | {native['iterations']} / {mjx['iterations']} | {native['control_steps_per_s']:,.0f} "
                     f"| {mjx['control_steps_per_s']:,.1f} | {native['control_steps_per_s'] / mjx['control_steps_per_s']:,.0f}x "
                     f"| {native['compile_s']:.1f} / {mjx['compile_s']:.1f} |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sizes", type=int, nargs="+", default=[64, 1024, 4096])
    parser.add_argument("--iterations", type=int, default=10, help="timed iterations from init")
    parser.add_argument("--mjx-iterations", dest="mjx_iterations", type=int, default=None,
                        help="MJX's timed iterations (default --iterations; MJX on a CPU takes minutes per "
                             "iteration at 4,096 envs)")
    parser.add_argument("--out", default=os.path.join("docs", "backends", "bench_cpu.json"))
    args = parser.parse_args()
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import mujoco
    record = {"rows": []}
    if os.path.exists(args.out):
        with open(args.out) as f:
            record = json.load(f)
    record.update(date=datetime.date.today().isoformat(), device=jax.devices()[0].device_kind,
                  processor=platform.processor() or platform.machine(), cores=os.cpu_count(),
                  versions={"jax": jax.__version__, "mujoco": mujoco.__version__}, command=" ".join(sys.argv))
    done = {(r["backend"], r["envs"]) for r in record["rows"]}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    for envs in args.sizes:
        for backend in ("mujoco", "mjx"):
            if (backend, envs) in done:
                continue
            iterations = args.mjx_iterations if backend == "mjx" and args.mjx_iterations else args.iterations
            row = measure(backend, envs, iterations)
            print(f"{backend:6s} {envs:6d} envs: {row['control_steps_per_s']:12,.1f} control steps/s "
                  f"(compile {row['compile_s']:.1f} s, {row['wall_s']:.1f} s for {iterations} iterations)",
                  flush=True)
            record["rows"].append(row)
            with open(args.out + ".tmp", "w") as f:
                json.dump(record, f, indent=1)
            os.replace(args.out + ".tmp", args.out)
    print(markdown(record["rows"]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
