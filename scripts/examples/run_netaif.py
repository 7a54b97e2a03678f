"""Run NetAIF on a batch of valve envs from Python, then look at the results.

    python scripts/examples/run_netaif.py            # 12 envs (4 per shape), 2,000 iterations
    python scripts/examples/run_netaif.py --tiny     # seconds of work after compiling (CI)
"""

import argparse

import netaif_jax

parser = argparse.ArgumentParser()
parser.add_argument("--tiny", action="store_true", help="3 envs x 40 iterations (numbers meaningless)")
parser.add_argument("--out", default="runs/example_run")
args = parser.parse_args()

# Any RunConfig field by its dotted name; the defaults are the library's best measured options.
result = netaif_jax.run(envs=3 if args.tiny else 12, iterations=40 if args.tiny else 2000,
                        chunk=20 if args.tiny else 500, out=args.out, **{"env.shape": "mixed"})
print(result.table())                           # per shape: error, accuracy, converged, failure classes
frame = result.per_env                          # pandas: one row per env
print(frame.groupby("shape")["final_error_deg"].median())
print("failure classes:", frame["failure_class"].value_counts().to_dict())
print("resolved config and results in", result.out)
