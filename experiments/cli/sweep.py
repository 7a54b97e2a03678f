"""`netaif sweep SPACE`: a vectorized hyperparameter search over NetAIF configurations.

    netaif sweep sweeps/spaces/quick.yaml --out runs/sweep-quick
    netaif sweep sweeps/spaces/topology.yaml --strategy optuna --trials 256 --batch-trials 512 --out runs/topo
    netaif sweep ... --resume          # after an interruption: stored trials are not rerun

Writes OUT/results.parquet (one row per trial and shape), OUT/sweep.json (resolved
settings and the summary), OUT/ranking.csv and OUT/best_config.json (for `netaif run --config`).
"""

from __future__ import annotations

import json
import sys

from experiments.cli.common import BACKEND_HELP


def cmd_sweep(args) -> int:
    from sweeps import api, runner, space as space_lib
    space = space_lib.load(args.space)          # malformed files fail here, naming file and key
    if args.distributed:
        import jax
        jax.distributed.initialize()  # coordinator, process count and id from the environment
    print(f"netaif sweep: {args.space}, strategy {args.strategy}, out {args.out}", file=sys.stderr)
    result = api.sweep(args.space, out=args.out, strategy=args.strategy, trials=args.trials,
                       batch_trials=args.batch_trials, seed=args.seed, eta=args.eta, rungs=args.rungs,
                       devices=args.devices, metric=args.metric, iterations_weight=args.iterations_weight,
                       bytes_weight=args.bytes_weight, resume=args.resume, progress=not args.quiet,
                       backend=args.backend)
    summary = result.summary
    if args.json:
        print(json.dumps(summary, indent=2, default=str))
        return 0
    if len(result.ranking):
        print(runner.format_ranking(result.ranking, swept=[p.key for p in space.parameters]))
    print(f"{summary['trials_evaluated']} trials evaluated ({summary['trials_skipped_as_stored']} already stored) "
          f"in {summary['wall_s']:.1f} s, {summary['trials_per_s']:.2f} trials/s; "
          f"{summary['programs_compiled']} programs compiled for {summary['compile_groups']} group(s) "
          f"({summary['compile_s']:.1f} s); best config -> {args.out}/best_config.json")
    return 0


def add_commands(sub) -> None:
    from sweeps.strategies import STRATEGIES
    p = sub.add_parser("sweep", help="vectorized hyperparameter sweep over a YAML/JSON search space")
    p.add_argument("space", help="search space file (see sweeps/spaces/)")
    p.add_argument("--strategy", default="grid", help=", ".join(STRATEGIES))
    p.add_argument("--backend", default=None, help=BACKEND_HELP + " (default: the space's base, else auto)")
    p.add_argument("--trials", type=int, default=0,
                   help="configurations to draw (random, optuna, halving) (default 0)")
    p.add_argument("--batch-trials", dest="batch_trials", type=int, default=64,
                   help="trials (configuration x seed) per compiled batch")
    p.add_argument("--seed", type=int, default=0, help="seed of the random / Optuna proposals")
    p.add_argument("--eta", type=int, default=3, help="halving: keep the best 1/eta per rung")
    p.add_argument("--rungs", type=int, default=3, help="halving: number of rungs")
    p.add_argument("--devices", type=int, default=0, help="local devices to shard over (default 0: all)")
    p.add_argument("--metric", default=None, help="objective metric (default: the space's, or median final error)")
    p.add_argument("--iterations-weight", dest="iterations_weight", type=float, default=None)
    p.add_argument("--bytes-weight", dest="bytes_weight", type=float, default=None)
    p.add_argument("--distributed", action="store_true",
                   help="call jax.distributed.initialize() first; trials are split by process index")
    p.add_argument("--resume", action="store_true", help="continue the sweep stored in --out")
    p.add_argument("--out", default="runs/sweep")
    p.add_argument("--json", action="store_true")
    p.add_argument("--quiet", action="store_true")
    p.set_defaults(func=cmd_sweep)
