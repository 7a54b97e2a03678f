"""CPU start-up of a NetAIF run: where the time goes, and what XLA CPU flags change.

    python scripts/benchmarks/bench_cpu_start.py phases                 # one process, warm or cold cache
    python scripts/benchmarks/bench_cpu_start.py flags --out flags.json # one fresh process per XLA_FLAGS
    python scripts/benchmarks/bench_cpu_start.py cache --out cache.json # the persistent cache, process to process

phases: times each step of rollout.Experiment.compile separately (imports, Experiment(),
tracing/lowering init, compiling it, tracing/lowering the chunk program, compiling it, one
chunk) at 8 envs, with the persistent cache as configured (NETAIF_JAX_CACHE=off: cold).
flags: for each XLA_FLAGS variant, a fresh process with the cache off compiles and times the
chunk program (40 iterations) at 16 and 128 envs; the final mean error is printed so a
variant that changes numerics shows it.
cache: `netaif run --envs 3072 --iterations 100` (the default run at 3,072 envs, 100 iterations)
three times in fresh processes: with the cache off, then twice with one new cache folder. The
compile seconds each summary.json records show what the cache saves a second process.
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)

VARIANTS = ("", "--xla_llvm_disable_expensive_passes=true", "--xla_cpu_multi_thread_eigen=false",
            "--xla_backend_optimization_level=0")


def phases(envs: int = 8, iterations: int = 20) -> dict:
    out = {}
    start = time.perf_counter()
    from netaif_jax import runtime
    runtime.configure()
    import jax
    from netaif_jax import rollout
    from netaif_jax.config import RunConfig
    out["imports"] = time.perf_counter() - start

    def timed(name, fn):
        t = time.perf_counter()
        value = fn()
        out[name] = time.perf_counter() - t
        return value

    run = RunConfig().replace(**{"envs": envs, "iterations": iterations, "chunk": iterations})
    experiment = timed("experiment", lambda: rollout.Experiment(run))
    key = jax.random.PRNGKey(0)
    template = experiment.template()
    init_lowered = timed("init_lower", lambda: jax.jit(experiment.init).lower(key, template))
    init = timed("init_compile", init_lowered.compile)
    params, carry = init_lowered.out_info
    advance_lowered = timed("chunk_lower", lambda: jax.jit(
        lambda p, c: experiment.advance(p, c, iterations)).lower(params, carry))
    advance = timed("chunk_compile", advance_lowered.compile)

    def one_chunk():
        p, c = init(key, template)
        return jax.block_until_ready(advance(p, c))
    timed("run_one_chunk", one_chunk)
    return out


def flags_child(envs_list=(16, 128), iterations: int = 40) -> dict:
    os.environ["NETAIF_JAX_CACHE"] = "off"
    from netaif_jax import runtime
    runtime.configure()
    import jax
    from netaif_jax import rollout
    from netaif_jax.config import RunConfig
    out = {"flags": os.environ.get("XLA_FLAGS", "")}
    for envs in envs_list:
        run = RunConfig().replace(**{"env.shape": "mixed", "envs": envs, "iterations": iterations, "chunk": iterations})
        experiment = rollout.Experiment(run)
        key = jax.random.PRNGKey(0)
        start = time.perf_counter()
        init_fn, advance, _ = experiment.compile(key)
        out[f"compile_s_{envs}"] = time.perf_counter() - start
        params, carry = init_fn(key)
        jax.block_until_ready(advance(params, carry))
        best = float("inf")
        for _ in range(2):
            start = time.perf_counter()
            final, _ = advance(params, carry)
            jax.block_until_ready(final)
            best = min(best, time.perf_counter() - start)
        out[f"env_iterations_per_s_{envs}"] = envs * iterations / best
        out[f"mean_final_error_deg_{envs}"] = float(abs(final.env_state.info["angle_error_deg"]).mean())
    return out


def cache(envs: int = 3072, iterations: int = 100) -> dict:
    import tempfile
    folder = tempfile.mkdtemp(prefix="netaif_cache_bench_")
    rows = []
    for label, cache_dir in (("cache off", "off"), ("first process, empty cache", os.path.join(folder, "xla")),
                             ("second process, same cache", os.path.join(folder, "xla"))):
        out = os.path.join(folder, f"run{len(rows)}")
        start = time.perf_counter()
        subprocess.run([sys.executable, "-m", "experiments.cli", "run", "--envs", str(envs), "--iterations",
                        str(iterations), "--quiet", "--out", out], cwd=ROOT, check=True,
                       env={**os.environ, "NETAIF_JAX_CACHE": cache_dir}, capture_output=True)
        with open(os.path.join(out, "summary.json")) as f:
            summary = json.load(f)
        rows.append({"process": label, "compile_s": round(summary["compile_s"], 2),
                     "wall_s": round(summary["wall_s"], 2), "process_s": round(time.perf_counter() - start, 1)})
        print(json.dumps(rows[-1]), flush=True)
    return {"envs": envs, "iterations": iterations, "rows": rows}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("what", choices=("phases", "flags", "cache", "_flags_child"))
    parser.add_argument("--timeout-s", type=float, default=600)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    if args.what == "phases":
        result = phases()
        for name, seconds in result.items():
            print(f"{name:>15}: {seconds:6.1f} s")
    elif args.what == "cache":
        result = cache()
    elif args.what == "_flags_child":
        print("FLAGS_ROW " + json.dumps(flags_child()), flush=True)
        return 0
    else:
        result = {"variants": []}
        for flags in VARIANTS:
            env = {**os.environ, "XLA_FLAGS": flags}
            try:
                done = subprocess.run([sys.executable, os.path.abspath(__file__), "_flags_child"], env=env,
                                      capture_output=True, text=True, timeout=args.timeout_s)
                rows = [line[10:] for line in done.stdout.splitlines() if line.startswith("FLAGS_ROW ")]
                row = json.loads(rows[0]) if rows else {"flags": flags, "failed": done.stderr[-500:]}
            except subprocess.TimeoutExpired:
                row = {"flags": flags, "failed": f"did not finish in {args.timeout_s:.0f} s"}
            result["variants"].append(row)
            print(json.dumps(row), flush=True)
    if args.out:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
