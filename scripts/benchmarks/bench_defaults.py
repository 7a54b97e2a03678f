"""NetAIF loop speed of the library defaults against another config, in one process (native on
a CPU), alternating the two so machine noise falls on both.

    python scripts/benchmarks/bench_defaults.py --before docs/reliability/defaults_before_issue24.json \
        [--envs 1024 --iterations 400 --repeats 2]

Prints control steps/s (envs x iterations / wall, compile excluded) per repeat and the ratio
of the medians (defaults / before).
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
    parser.add_argument("--before", required=True, help="RunConfig JSON to compare the defaults with")
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--iterations", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=2)
    args = parser.parse_args()
    from netaif_jax import runtime
    runtime.configure()
    import jax
    from netaif_jax import rollout
    from netaif_jax.config import RunConfig
    sizes = dict(envs=args.envs, iterations=args.iterations, chunk=args.iterations // 2, trace_every=0, seed=7)
    runs = {"before": RunConfig.from_json(open(args.before).read()).replace(**sizes),
            "defaults": RunConfig(**sizes)}
    runs = {k: r.replace(**{"env.shape": "mixed"}) for k, r in runs.items()}
    programs = {k: rollout.Experiment(r).compile(jax.random.PRNGKey(7))[:2] for k, r in runs.items()}
    speeds = {k: [] for k in runs}
    for _ in range(args.repeats):
        for name, (init_fn, advance) in programs.items():
            params, carry = init_fn(jax.random.PRNGKey(7))
            jax.block_until_ready(carry)
            start = time.perf_counter()
            for _ in range(2):
                carry, out = advance(params, carry)
            jax.block_until_ready(out)
            speeds[name].append(args.envs * args.iterations / (time.perf_counter() - start))
    ratio = float(np.median(speeds["defaults"]) / np.median(speeds["before"]))
    print(json.dumps({"control_steps_per_s": {k: [round(v) for v in vs] for k, vs in speeds.items()},
                      "ratio_defaults_over_before": round(ratio, 3), "device": str(jax.devices()[0]),
                      "backend": rollout.Experiment(runs["defaults"]).run.env.backend}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
