"""`netaif reproduce`: the paper's Tables 1-8 and Fig. 6, measured beside the paper's
(experiments/reproduce.py runs it, experiments/report.py writes it)."""

from __future__ import annotations

from experiments.cli.common import BACKEND_HELP


def cmd_reproduce(args) -> int:
    from experiments import reproduce
    from netaif_jax.config import RunConfig, resolve_backend
    size = "quick" if args.quick else args.size
    overrides = {}
    if args.seeds:
        overrides["seeds"] = args.seeds
    if args.iterations:
        overrides["iterations"] = args.iterations
    if args.time_budget:
        overrides["time_budget_s"] = float(args.time_budget)
    cfg = reproduce.preset(size, **overrides)
    base = RunConfig()
    if args.netaif_config:
        with open(args.netaif_config) as f:
            base = RunConfig.from_json(f.read())
    if args.backend is not None:
        base = base.replace(**{"env.backend": args.backend})
    base = resolve_backend(base)  # the report names the physics that ran, and the resume hash holds it
    print(reproduce.reproduce(cfg, base, args.baselines or [], args.out, netaif_config=args.netaif_config,
                              trained=args.trained, trained_modes=args.trained_modes,
                              trained_networks=args.trained_networks))
    return 0


def add_commands(sub) -> None:
    from experiments.protocol import SIZES
    p = sub.add_parser("reproduce", help="every table and figure of the paper, measured beside the paper's")
    p.add_argument("--out", required=True, help="folder for REPORT.md, PNGs, results.parquet, config.json")
    p.add_argument("--backend", default=None, help=BACKEND_HELP + " (default: the --netaif-config's, else auto)")
    p.add_argument("--quick", action="store_true", help="CPU-sized (2 cores, under 30 minutes); the report says so")
    p.add_argument("--size", choices=SIZES, default="full", help="preset (default full; --quick = quick)")
    p.add_argument("--netaif-config", dest="netaif_config", default=None,
                   help="a RunConfig JSON (e.g. a sweep's best_config.json): its network and control law")
    p.add_argument("--baselines", nargs="*", default=[], help="run folders of `netaif baseline ppo|sac... --out DIR`")
    p.add_argument("--trained", default=None, metavar="RUN_DIR",
                   help="trained networks (a `netaif run --checkpoint-every` folder): adds the trained-controller "
                        "protocol (Experiment 3) as methods of their own")
    p.add_argument("--trained-modes", dest="trained_modes", nargs="*", default=["frozen", "adaptive"],
                   help="the trained protocol's modes to run: frozen, adaptive, online (default frozen adaptive)")
    p.add_argument("--trained-networks", dest="trained_networks", type=int, nargs="*", default=[], metavar="I",
                   help="the stored networks the trained protocol deploys from (init.networks; e.g. the "
                        "choice of scripts/experiment3/select_networks.py) (default: every stored network, by init.assignment)")
    p.add_argument("--seeds", type=int, default=0,
                   help="Fig. 6 / Tables 1-4 envs per shape and cell (overrides the preset; Tables 5-6 draw "
                        "bisection_block to bisection_cap per shape and point, sequentially)")
    p.add_argument("--iterations", type=int, default=0, help="iterations per run (overrides the preset)")
    p.add_argument("--time-budget", dest="time_budget", type=float, default=0.0,
                   help="seconds, summed over the processes of a resumed reproduction; no batch past each "
                        "method's first is computed after it (open points are reported as stopped); rerun "
                        "with more to go on")
    p.set_defaults(func=cmd_reproduce)
