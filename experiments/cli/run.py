"""`netaif run`: a NetAIF batch on the valve env, with progress, summary.json and per_env.parquet."""

from __future__ import annotations

import json
import sys


from experiments.cli.common import BACKEND_HELP

# Each flag and the RunConfig field it sets; a flag left out keeps the field's default, which
# its help states (tests/test_cli_help.py checks the two agree).
FLAG_FIELDS = {"shape": "env.shape", "backend": "env.backend", "task": "env.task", "case": "env.case",
               "deviation": "env.deviation", "target_deg": "env.target_deg", "envs": "envs",
               "iterations": "iterations", "seed": "seed", "chunk": "chunk", "devices": "devices",
               "init_from": "init.path", "init_assignment": "init.assignment", "init_mode": "init.mode"}


def run_config_from_args(args):
    """The fully resolved RunConfig of the command line (validated, nothing compiled yet)."""
    from netaif_jax.config import RunConfig
    base = RunConfig()
    if args.config:
        with open(args.config) as f:
            base = RunConfig.from_dict(json.load(f))
    changes = {}
    for flag, field in FLAG_FIELDS.items():
        value = getattr(args, flag)
        if value is not None:
            changes[field] = "mixed" if flag == "shape" and value == "all" else value
    if args.chunk is None and args.iterations is not None:
        import math
        # The progress-bar chunk must divide the budget; keep it <= the default.
        changes["chunk"] = math.gcd(args.iterations, base.chunk)
    for assignment in args.set or []:
        key, sep, value = assignment.partition("=")
        if not sep:
            from envs.config_util import fail
            fail(assignment, assignment, "--set takes KEY=VALUE, e.g. network.threshold=0.3")
        from envs.config_util import parse_value
        changes[key] = parse_value(value)
    return base.replace(**changes)


def _check_checkpoint_every(args, run) -> None:
    from envs.config_util import fail
    every = args.checkpoint_every
    if every is None:
        return
    chunk = min(run.chunk, run.iterations)
    if every <= 0 or every % chunk:
        fail("--checkpoint-every", every, f"must be a positive multiple of the chunk ({chunk} iterations)")


def cmd_run(args) -> int:
    run = run_config_from_args(args)
    _check_checkpoint_every(args, run)
    from netaif_jax import api, metrics, runtime
    runtime.configure(exact=args.exact or None)
    process_id = 0
    if args.distributed:
        process_id, _ = runtime.initialize_distributed()
    from netaif_jax import rollout
    experiment = rollout.Experiment(run)  # validates topology and devices before the banner
    from netaif_jax.config import protocol_name
    print(f"netaif run: {run.envs} envs x {run.iterations} iterations, shape={run.env.shape}, "
          f"task={run.env.task}, case={run.env.case}, protocol={protocol_name(run)}, {experiment.n_devices} device(s)"
          f"{' (exact CPU mode)' if runtime.is_exact() else ''} (compiling...)", file=sys.stderr)
    # Under jax.distributed every process computes and process 0 writes.
    result = api.run(run, out=args.out, progress=not args.quiet, checkpoint_every=args.checkpoint_every or 0,
                     resume=args.resume, writes=process_id == 0)
    if process_id != 0:
        return 0
    if args.json:
        print(json.dumps(result.summary, indent=2, sort_keys=True))
    else:
        print(metrics.format_table(result.summary))
    return 0


def add_commands(sub) -> None:
    run = sub.add_parser("run", help="run a batch of NetAIF networks on the valve env")
    run.add_argument("--shape", default=None,
                     help="square, triangle, circle, mixed or all (= mixed) (default square)")
    run.add_argument("--task", default=None, help="turn (starts grasped) or full (reach, grasp, turn) (default turn)")
    run.add_argument("--backend", default=None, help=BACKEND_HELP + " (default auto)")
    run.add_argument("--envs", type=int, default=None,
                     help="envs in the batch, each with its own network (default 12)")
    run.add_argument("--iterations", type=int, default=None, help="control steps per env (default 2000)")
    run.add_argument("--seed", type=int, default=None,
                     help="PRNG seed of the physics draws and the networks (default 0)")
    run.add_argument("--case", default=None,
                     help="randomization case: default, A (all physics), B (motor torque) or C (friction) "
                          "(default: default)")
    run.add_argument("--deviation", type=float, default=None,
                     help="how far the case's physics deviates from nominal, as a fraction (default 0.0)")
    run.add_argument("--target-deg", dest="target_deg", type=float, default=None,
                     help="the goal rotation in degrees (default 45.0)")
    run.add_argument("--chunk", type=int, default=None,
                     help="iterations per compiled call (default 100; with --iterations, the greatest common "
                          "divisor of the two)")
    run.add_argument("--config", default=None, help="a RunConfig JSON (e.g. a sweep's best) to start from")
    run.add_argument("--set", action="append", metavar="KEY=VALUE",
                     help="override any field, e.g. --set network.threshold=0.3")
    run.add_argument("--devices", type=int, default=None,
                     help="split the envs over this many devices (default 0: all; every process's under "
                          "--distributed)")
    run.add_argument("--exact", action="store_true",
                     help="exact CPU arithmetic (no FMA): a batch split over several CPU devices "
                          "equals one device bit for bit; ~12%% slower on the CPU (also: NETAIF_JAX_EXACT=1)")
    run.add_argument("--distributed", action="store_true",
                     help="join a jax.distributed job (JAX_COORDINATOR_ADDRESS, JAX_NUM_PROCESSES, "
                          "JAX_PROCESS_ID, or Slurm); process 0 writes the outputs. See docs/distributed.md")
    run.add_argument("--init-from", dest="init_from", default=None, metavar="PATH",
                     help="start from trained networks: a run folder with checkpoints (--checkpoint-every) "
                          "or a controller file (netaif export); default: random weights")
    run.add_argument("--init-assignment", dest="init_assignment", default=None,
                     help="which trained network each env gets: best_per_shape (default; the lowest-final-error "
                          "network of the env's handle shape), own_index (env i the network of source env i), best "
                          "(one network for all), sample_per_shape (distinct converged networks of the env's "
                          "shape, drawn by --seed: a row's n counts networks)")
    run.add_argument("--init-mode", dest="init_mode", default=None,
                     help="what Algorithm 1 does to a trained start: frozen (default; no redraws), "
                          "adaptive (the noise-aware essential test alone), online (the rule as configured)")
    run.add_argument("--out", default="runs/latest")
    run.add_argument("--json", action="store_true")
    run.add_argument("--quiet", action="store_true", help="no progress bar")
    run.add_argument("--checkpoint-every", dest="checkpoint_every", type=int, default=None, metavar="K",
                     help="save an orbax checkpoint to OUT/checkpoints every K iterations (a multiple "
                          "of the chunk) and at the end")
    run.add_argument("--resume", action="store_true",
                     help="continue from the newest checkpoint in OUT/checkpoints (same config; "
                          "--iterations may grow)")
    run.set_defaults(func=cmd_run)
