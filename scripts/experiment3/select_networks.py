"""Pick the trained network each handle shape deploys, by validation under a disturbance.

    python scripts/experiment3/select_networks.py --trained docs/robustness/experiment3/trained_seed100000 \
        --set env.disturbance.location_walk_speed_m_s=0.1 --first-seed 300000 --top 16 --episodes 16 \
        --out docs/robustness/experiment3/select

`init.assignment best_per_shape` deploys, per shape, the network with the lowest error at the
end of training: undisturbed, every converged network looks alike there. This script asks the
networks to show what they do under a disturbance instead (tuning seeds only; never the seeds a
report uses), in two stages on the native backend:
  1. every stored network, one episode each (`init.assignment own_index`, frozen), ranked per
     shape by |final error| (ties: the lower index);
  2. the best `--top` of each shape, `--episodes` fresh episodes each (seeds first_seed + 1),
     ranked per shape by mean |final error| (ties: the higher converged share, then the lower
     index).
Writes OUT/select.json: the chosen index per shape (use them as `--set init.networks=[a,b,c]`
with the default best_per_shape assignment), every candidate's stage-2 numbers, and the
resolved configs of both stages; OUT/stage1.parquet, OUT/stage2.parquet (per env). Both stages
are skipped when their file is already there (an interrupted selection resumes).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trained", required=True, help="the trained run folder (or its checkpoints/)")
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                        help="the validation condition, e.g. env.disturbance.location_walk_speed_m_s=0.1")
    parser.add_argument("--first-seed", type=int, default=300000, help="tuning seeds: stage 1 uses it, stage 2 the next")
    parser.add_argument("--top", type=int, default=16, help="candidates per shape kept for stage 2")
    parser.add_argument("--episodes", type=int, default=16, help="stage-2 episodes per candidate")
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    if args.first_seed < 100000:
        from envs.config_util import fail
        fail("--first-seed", args.first_seed, "must be a tuning seed (100000 or more): selection never sees report seeds")
    from envs.config_util import parse_value
    from envs.valve import randomization
    from envs.valve.config import SHAPES
    from netaif_jax import runtime, trained
    from netaif_jax.config import RunConfig
    runtime.configure()
    import pandas as pd
    import netaif_jax

    networks = trained.load(args.trained)
    changes = {"env.shape": "mixed", "init.path": args.trained, "init.mode": "frozen",
               "init.assignment": "own_index", "iterations": args.iterations}
    for assignment in args.set:
        key, _, value = assignment.partition("=")
        changes[key] = parse_value(value)
    os.makedirs(args.out, exist_ok=True)

    def stage(name, seed, envs, candidates):
        """Runs (or reloads) one stage: per-env table with the network each env ran."""
        path = os.path.join(args.out, f"{name}.parquet")
        config = RunConfig().replace(**changes, envs=envs, seed=seed, chunk=100,
                                     **{"init.networks": tuple(int(i) for i in candidates)})
        shape_ids = randomization.shape_ids_for(config.env, envs)
        ran = trained.assign(networks, shape_ids, "own_index", config.init.networks)
        if os.path.exists(path):
            table = pd.read_parquet(path)
        else:
            result = netaif_jax.run(config, progress=True)
            table = result.per_env.assign(network=ran)
            table.to_parquet(path, index=False)
        return table, config

    # Stage 1: every stored network once (own_index gives env i network i when the layout is the
    # training run's: the same count of mixed shapes).
    everyone = np.arange(networks.count)
    first, first_config = stage("stage1", args.first_seed, networks.count, everyone)
    first = first.assign(abs_error=first.final_error_deg.abs())
    keep = []
    for shape in SHAPES:
        ranked = first[first["shape"] == shape].sort_values(["abs_error", "network"], kind="stable")
        keep += list(ranked.network.head(args.top))
    # Stage 2: the kept candidates, `episodes` fresh episodes each.
    envs = len(keep) * args.episodes
    second, second_config = stage("stage2", args.first_seed + 1, envs, sorted(keep))
    stats = (second.groupby(["shape", "network"])
             .agg(episodes=("final_error_deg", "size"), mean_abs_error_deg=("final_error_deg", lambda e: float(np.mean(np.abs(e)))),
                  converged=("converged", "mean"), grasp_lost=("failure_class", lambda c: float(np.mean(c == "grasp_lost"))))
             .reset_index())
    chosen = {}
    for shape in SHAPES:
        ranked = stats[stats["shape"] == shape].sort_values(["mean_abs_error_deg", "converged", "network"],
                                                            ascending=[True, False, True], kind="stable")
        chosen[shape] = int(ranked.network.iloc[0])
    record = {"chosen": chosen, "init_networks": [chosen[s] for s in SHAPES],
              "validation": dict(kv.partition("=")[::2] for kv in args.set), "trained": args.trained,
              "first_seed": args.first_seed, "top": args.top, "episodes": args.episodes,
              "stage1_config": first_config.to_dict(), "stage2_config": second_config.to_dict(),
              "candidates": stats.to_dict(orient="records")}
    with open(os.path.join(args.out, "select.json"), "w") as f:
        json.dump(record, f, indent=1, default=float)
    print(stats.sort_values(["shape", "mean_abs_error_deg"]).groupby("shape").head(5).to_string(index=False))
    print("chosen:", chosen, f"-> --set init.networks=[{','.join(str(chosen[s]) for s in SHAPES)}]")
    return 0


if __name__ == "__main__":
    sys.exit(main())
