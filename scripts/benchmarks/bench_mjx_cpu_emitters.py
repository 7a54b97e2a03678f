"""XLA's CPU fusion emitters on and off, one NetAIF chunk program, in one process.

    python scripts/benchmarks/bench_mjx_cpu_emitters.py [--backend mjx] [--envs 12] [--iterations 100]

Lowers the default run's chunk program once, compiles it twice (XLA's defaults, and
envs.mjx_import.MJX_CPU_COMPILER_OPTIONS), then times both alternately from the same initial
carry. Prints one JSON line: compile seconds, control steps/s per repeat, the ratio of the
medians (options / defaults), and whether the two end in the same valve angles bit for bit.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--backend", default="mjx", choices=("mjx", "mujoco"))
    parser.add_argument("--envs", type=int, default=12)
    parser.add_argument("--iterations", type=int, default=100)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    from netaif_jax import runtime
    runtime.configure(cache_dir="off")   # both compiles measured, never loaded
    import jax
    from envs.mjx_import import MJX_CPU_COMPILER_OPTIONS
    from netaif_jax import rollout
    from netaif_jax.config import RunConfig
    run = RunConfig(envs=args.envs, iterations=args.iterations, chunk=args.iterations, trace_every=0,
                    seed=7).replace(**{"env.shape": "mixed", "env.backend": args.backend})
    experiment = rollout.Experiment(run)
    key = jax.random.PRNGKey(7)
    template = experiment.template()
    init_lowered = jax.jit(experiment.init).lower(key, template)
    init = init_lowered.compile(compiler_options=experiment.env.compiler_options)
    params, carry = init_lowered.out_info
    lowered = jax.jit(lambda p, c: experiment.advance(p, c, run.chunk)).lower(params, carry)
    programs, compile_s = {}, {}
    for name, options in (("xla_defaults", None), ("without_fusion_emitters", MJX_CPU_COMPILER_OPTIONS)):
        start = time.perf_counter()
        programs[name] = lowered.compile(compiler_options=options)
        compile_s[name] = round(time.perf_counter() - start, 1)
    speeds = {name: [] for name in programs}
    angles = {}
    for _ in range(args.repeats):
        for name, advance in programs.items():
            p, c = init(key, template)
            jax.block_until_ready(c)
            start = time.perf_counter()
            c, out = advance(p, c)
            jax.block_until_ready(out)
            speeds[name].append(args.envs * args.iterations / (time.perf_counter() - start))
            angles[name] = np.asarray(c.env_state.info["valve_angle_rad"])
    ratio = float(np.median(speeds["without_fusion_emitters"]) / np.median(speeds["xla_defaults"]))
    print(json.dumps({"backend": args.backend, "envs": args.envs, "iterations": args.iterations,
                      "compile_s": compile_s,
                      "control_steps_per_s": {k: [round(v, 1) for v in vs] for k, vs in speeds.items()},
                      "ratio_without_over_defaults": round(ratio, 2),
                      "same_final_angles": bool(np.array_equal(angles["xla_defaults"],
                                                               angles["without_fusion_emitters"])),
                      "jax": jax.__version__, "device": str(jax.devices()[0])}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
