"""`netaif export` (checkpoint -> controller file + StableHLO) and `netaif deploy-check` (native MuJoCo)."""

from __future__ import annotations

import json


def cmd_export(args) -> int:
    from netaif_jax.api import export_controller
    from experiments.cli.common import field_overrides
    law = field_overrides(args.law_set or [])
    env = field_overrides(args.env_set or [])
    init = field_overrides(args.init_set or [])
    r = export_controller(args.checkpoint, args.out, args.step, args.env_index, mode=args.mode, control_law=law,
                          env=env, init=init)
    print(json.dumps(r, indent=2, sort_keys=True) if args.json else
          f"wrote {r['artifact']} ({r['bytes']} bytes; network {r['network']['nodes']} nodes, "
          f"{r['network']['connections']} connections) from env {r['env_index']} "
          f"(final error {r['final_error_deg']:.3f} deg) and {r['stablehlo']} ({r['stablehlo_bytes']} bytes); "
          f"ONNX {r['onnx']}")
    return 0


def cmd_deploy_check(args) -> int:
    from envs.config_util import check_positive_int
    check_positive_int("episodes", args.episodes)
    check_positive_int("iterations", args.iterations)
    from experiments import sim_to_sim
    from experiments.cli.common import field_overrides
    env_overrides = field_overrides(args.env_set or [])
    summary = sim_to_sim.deploy_check(args.artifact, shape=args.shape, case=args.case, deviation=args.deviation,
                                      episodes=args.episodes, iterations=args.iterations, seed=args.seed,
                                      tolerance_deg=args.tolerance_deg, env_overrides=env_overrides)
    if args.json:
        print(json.dumps(summary, indent=2, sort_keys=True))
        return 0
    lat, phys = summary["controller_latency_us"], summary["physics_step_us"]
    print(f"native MuJoCo, {summary['episodes']} episodes x {summary['iterations']} steps, shape={summary['shape']}, "
          f"case={summary['case']}\n"
          f"  final error: median {summary['final_error_deg']['median']:.3f} deg, max "
          f"{summary['final_error_deg']['max']:.3f} deg; accuracy {summary['accuracy_pct']:.2f}%; converged "
          f"{100 * summary['converged_fraction']:.0f}% (tolerance {summary['tolerance_deg']} deg)\n"
          f"  controller step: mean {lat['mean']:.1f} us, sd {lat['sd']:.1f}, median {lat['median']:.1f}, "
          f"p25 {lat['p25']:.1f}, p75 {lat['p75']:.1f} (paper Table 8: mean 4,530 us)\n"
          f"  physics step (mj_step): mean {phys['mean']:.1f} us, median {phys['median']:.1f} us")
    return 0


def add_commands(sub) -> None:
    export = sub.add_parser("export", help="write a portable controller file (+ StableHLO) from a checkpoint")
    export.add_argument("checkpoint", help="a run's --out folder (with checkpoints/) or a checkpoint folder")
    export.add_argument("--env-index", dest="env_index", type=int, default=None,
                        help="which network of the batch (default: the one with the smallest final error)")
    export.add_argument("--step", type=int, default=None, help="checkpoint step (default: the newest)")
    export.add_argument("--mode", default=None, choices=("frozen", "adaptive", "online"),
                        help="the trained protocol's mode the file runs in (frozen: no redraws); default: "
                             "the run's own redraw rule")
    export.add_argument("--law-set", dest="law_set", action="append", metavar="FIELD=VALUE",
                        help="a control_law field the file's law runs with (e.g. grasp_axis_trust=1)")
    export.add_argument("--env-set", dest="env_set", action="append", metavar="FIELD=VALUE",
                        help="an env field the file deploys under (e.g. arm_speed_limit_rad_s=3.1: with --mode "
                             "frozen, the speed limit's command cap and lead, as a trained start gets them; "
                             "deploy-check then runs its valve under it)")
    export.add_argument("--init-set", dest="init_set", action="append", metavar="FIELD=VALUE",
                        help="a trained start's init field the file deploys with, with --mode frozen (e.g. "
                             "release_distance_m=0.05: let go of a valve that stays out of reach)")
    export.add_argument("--out", default="controller.netaif", help="the controller file (default controller.netaif)")
    export.add_argument("--json", action="store_true")
    export.set_defaults(func=cmd_export)

    check = sub.add_parser("deploy-check", help="run a controller file on native MuJoCo (sim-to-sim)")
    check.add_argument("artifact")
    check.add_argument("--shape", default=None,
                       help="square, triangle or circle (default: the exported network's, the file's source.shape)")
    check.add_argument("--case", default=None, help="default, A, B or C (default: the artifact's)")
    check.add_argument("--deviation", type=float, default=None, help="the case's deviation (default: the artifact's)")
    check.add_argument("--episodes", type=int, default=3,
                       help="episodes from reset, seeds SEED, SEED+1, ... (default 3)")
    check.add_argument("--iterations", type=int, default=2000, help="control steps per episode (default 2000)")
    check.add_argument("--seed", type=int, default=0, help="seed of the first episode (default 0)")
    check.add_argument("--tolerance-deg", dest="tolerance_deg", type=float, default=None,
                       help="converged inside this error (default: the artifact's run's tolerance_deg)")
    check.add_argument("--env-set", dest="env_set", action="append", metavar="FIELD=VALUE",
                       help="a ValveConfig field of the native env, e.g. disturbance.location_noise_m=0.005 "
                            "or filter.kind=kalman (valve motion, sensor noise and filters run natively)")
    check.add_argument("--json", action="store_true")
    check.set_defaults(func=cmd_deploy_check)
