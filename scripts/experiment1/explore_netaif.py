"""Runs a list of NetAIF option variants on the same batch and prints one comparison table.

    python scripts/experiment1/explore_netaif.py --envs 1024 --iterations 2000 --variants variants.json --out DIR

Each variant is a dict of RunConfig overrides (dotted keys). One compile per variant; the
results (per-shape error, accuracy, converged fraction) go to DIR/explore.json.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

from netaif_jax import runtime  # noqa: E402


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--envs", type=int, default=1024)
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--shape", default="mixed")
    parser.add_argument("--variants", required=True, help="JSON file: {name: {dotted.key: value}}")
    parser.add_argument("--sweep-best", dest="sweep_best", default=None,
                        help="a `netaif sweep` output folder: its best configuration is added as a variant")
    parser.add_argument("--out", default="runs/explore")
    args = parser.parse_args()
    runtime.configure()
    import jax
    from netaif_jax import metrics, rollout
    from netaif_jax.config import RunConfig

    with open(args.variants) as f:
        variants = json.load(f)
    if args.sweep_best:
        from sweeps.strategies import decode
        with open(os.path.join(args.sweep_best, "sweep.json")) as f:
            best = json.load(f)["summary"]["best"]["overrides"]
        # The batch, budget and shape are this script's; the configuration is the sweep's.
        variants["sweep_best"] = {k: decode(v) for k, v in best.items()
                                  if k not in ("envs", "iterations", "chunk", "env.shape", "seed")}
    os.makedirs(args.out, exist_ok=True)
    rows = {}
    for name, overrides in variants.items():
        run = RunConfig().replace(**{"env.shape": args.shape, "envs": args.envs,
                                     "iterations": args.iterations, "chunk": 500, **overrides})
        start = time.perf_counter()
        result = rollout.run_chunks(rollout.Experiment(run), jax.random.PRNGKey(run.seed))
        summary = metrics.summarize_by_shape(result, run.env.target_deg)
        rows[name] = {
            "overrides": overrides,
            "all": {k: v for k, v in summary.items() if k != "per_shape"},
            "per_shape": summary["per_shape"],
            "wall_s": result["wall_s"], "compile_s": result["compile_s"],
            "env_steps_per_s": run.envs * run.iterations / result["wall_s"],
            "total_s": time.perf_counter() - start,
        }
        r = rows[name]
        line = " ".join(f"{s}: med {v['final_error_deg']['median']:.3f} p95 {v['final_error_deg']['p95']:.2f} "
                        f"conv {100 * v['converged_fraction']:.0f}%" for s, v in r["per_shape"].items())
        print(f"{name:<24} {line} | iters med {r['all']['iterations_to_convergence']['median']} "
              f"| compile {r['compile_s']:.0f}s run {r['wall_s']:.1f}s", flush=True)
        with open(os.path.join(args.out, "explore.json"), "w") as f:
            json.dump({"device": jax.devices()[0].device_kind, "envs": args.envs,
                       "iterations": args.iterations, "variants": rows}, f, indent=2)
    return 0


if __name__ == "__main__":
    sys.exit(main())
