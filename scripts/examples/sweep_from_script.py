"""A vectorized sweep from Python: a search space as a dict, then read its ranking.

    python scripts/examples/sweep_from_script.py --tiny
"""

import argparse

import netaif_jax
from sweeps import sweep

parser = argparse.ArgumentParser()
parser.add_argument("--tiny", action="store_true", help="4 configurations x 2 seeds x 3 envs x 20 iterations")
parser.add_argument("--out", default="runs/example_sweep")
args = parser.parse_args()

space = {
    "base": {"env.shape": "mixed", "envs": 3, "iterations": 20 if args.tiny else 2000,
             "chunk": 20 if args.tiny else 500, "network.strides": [7]},
    "seeds": 2 if args.tiny else 8,
    "first_seed": 100000,                                 # keep sweep seeds apart from reported ones
    "objective": {"metric": "reliability"},               # converged share first, then p95 error
    "network.output_gain": {"loguniform": [0.3, 10.0]},
    "network.essential_interval": {"int": [10, 60]},
}
result = sweep(space, out=args.out, strategy="random", trials=4 if args.tiny else 64,
               batch_trials=8 if args.tiny else 512, resume=True)   # resume: rerunning skips stored trials
print(result.ranking[["config_id", "objective", "converged_fraction"]].head())
best = netaif_jax.run(result.best_config, envs=3, iterations=20 if args.tiny else 2000,
                      chunk=20 if args.tiny else 500, progress=False)
print(best.table())
