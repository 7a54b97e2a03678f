"""Evaluate a trained `netaif baseline` run folder again, on another protocol, through the shared harness.

    python scripts/experiment2/evaluate_run.py docs/baselines/sac_turn_mixed_A075_h100 --case default \
        --iterations 2000 --envs 48 --out docs/baselines/sac_turn_mixed_A075_h100/eval_default_2000.json

The policy is restored with baselines.models.load_policy and rolled out by
baselines/evaluate.py (the code NetAIF's numbers come from), on mixed shapes with the run's
own env config except for the case and deviation given here. Writes per-shape and overall
summaries (metrics.summarize) and the protocol.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

from netaif_jax import runtime  # noqa: E402


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("run_dir")
    parser.add_argument("--case", default="default")
    parser.add_argument("--deviation", type=float, default=0.0)
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--envs", type=int, default=48)
    parser.add_argument("--seed", type=int, default=17)
    parser.add_argument("--tolerance-deg", type=float, default=0.5)
    parser.add_argument("--out", default=None)
    args = parser.parse_args(argv)
    runtime.configure()
    import jax
    import numpy as np
    import envs
    from baselines import evaluate, models
    from envs.valve.config import SHAPES, ValveConfig
    from netaif_jax import metrics

    with open(os.path.join(args.run_dir, "summary.json")) as f:
        summary = json.load(f)
    env_config = ValveConfig.from_dict(summary["config"]["env"]).replace(
        shape="mixed", case=args.case, deviation=args.deviation)
    env = envs.make("valve", env_config)
    policy, init_state, _ = models.load_policy(args.run_dir, env)
    result = evaluate.evaluate(env_config, policy, init_state, args.envs, args.iterations,
                               jax.random.PRNGKey(args.seed), args.tolerance_deg, env=env)
    target = env_config.target_deg
    out = {"run_dir": args.run_dir, "method": summary.get("method"),
           "protocol": {"case": args.case, "deviation": args.deviation, "iterations": args.iterations,
                        "envs": args.envs, "shape": "mixed", "seed": args.seed, "tolerance_deg": args.tolerance_deg},
           "device": jax.devices()[0].device_kind, "wall_s": result["wall_s"], "compile_s": result["compile_s"],
           "per_shape": {}}
    shape_ids = np.asarray(result["shape_id"])
    for i, shape in enumerate(SHAPES):
        sel = shape_ids == i
        out["per_shape"][shape] = metrics.summarize(result["final_error_deg"][sel], result["converged"][sel],
                                                    result["iterations_to_convergence"][sel], target,
                                                    result["failed"][sel])
    out["all"] = metrics.summarize(result["final_error_deg"], result["converged"],
                                   result["iterations_to_convergence"], target, result["failed"])
    if args.out:
        with open(args.out, "w") as f:
            json.dump(out, f, indent=2, default=float)
    print(f"{'shape':<9} {'envs':>5} {'median':>9} {'mean':>9} {'accuracy':>9} {'converged':>9}")
    for name, s in {**out["per_shape"], "all": out["all"]}.items():
        n = int(np.sum(shape_ids == SHAPES.index(name))) if name in SHAPES else args.envs
        print(f"{name:<9} {n:>5} {s['final_error_deg']['median']:>8.3f}° {s['final_error_deg']['mean']:>8.3f}° "
              f"{s['accuracy_pct']:>8.2f}% {100 * s['converged_fraction']:>8.1f}%")
    return 0


if __name__ == "__main__":
    sys.exit(main())
