"""`netaif baseline METHOD` (train where the method trains, checkpoint, evaluate, summarize) and
`netaif rl-grid` (labelled method configs x training seeds), over `baselines.train` and
`baselines.grid`.

The evaluation is the shared harness (baselines/evaluate.py) on the same env config, with
the same metrics and summary keys as `netaif run`, plus training_iterations,
training_tflops and model_bytes.
"""

from __future__ import annotations

import json
import os

from experiments.cli.common import BACKEND_HELP, field_overrides


def cmd_baseline(args) -> int:
    from baselines.api import train
    from baselines.resumable import STOPPED_EXIT_CODE, Stopped
    from netaif_jax.metrics import format_rows
    overrides = {k: json.loads(v) for k, v in (a.split("=", 1) for a in args.set or [])}
    try:
        summary = _train_baseline(train, args, overrides)
    except Stopped as stopped:
        print(f"[{args.method}] {stopped}", flush=True)
        return STOPPED_EXIT_CODE
    print(format_rows(summary))
    for case, block in summary["per_case"].items():
        print(f"case {case} at deviation {summary['config']['eval_deviation']:g}: accuracy "
              f"{block['accuracy_pct']:.2f}%, median error {block['final_error_deg']['median']:.3f} deg, "
              f"converged {100 * block['converged_fraction']:.1f}%")
    flops = summary["training_flops_estimate"]
    if flops is not None:
        print(f"training: {summary['training_iterations']:,} env steps, {flops['tflops']:.3g} TFLOPs (XLA "
              f"estimate, learner only), {summary['model_bytes']:,} model bytes, {summary['training_wall_s']:.0f} s")
    return 0


def _train_baseline(train, args, overrides):
    return train(args.method, shape=args.shape, task=args.task, case=args.case, deviation=args.deviation,
                    timesteps=args.timesteps, envs=args.envs, episode_length=args.episode_length,
                    eval_envs=args.eval_envs, eval_iterations=args.eval_iterations, eval_cases=args.eval_cases,
                    eval_deviation=args.eval_deviation, tolerance_deg=args.tolerance_deg, seed=args.seed,
                    overrides=overrides, out=args.out, reward=args.reward, backend=args.backend,
                    segment_steps=args.segment_steps, eval_seed=args.eval_seed,
                    env_overrides=field_overrides(args.env_set or []),
                 train_env_overrides=field_overrides(args.train_env_set or []), stop_after_s=args.stop_after_s)


def add_commands(sub) -> None:
    from baselines import methods
    p = sub.add_parser("baseline", help="train and evaluate a baseline (ppo, sac, pd) on the valve env")
    p.add_argument("method", help=", ".join(methods.NAMES))
    p.add_argument("--shape", default="mixed")
    p.add_argument("--task", default="turn")
    p.add_argument("--backend", default="auto", help=BACKEND_HELP)
    p.add_argument("--case", default="default")
    p.add_argument("--deviation", type=float, default=0.0)
    p.add_argument("--timesteps", type=int, default=2_000_000)
    p.add_argument("--envs", type=int, default=256, help="training envs")
    p.add_argument("--episode-length", dest="episode_length", type=int, default=0)
    p.add_argument("--reward", default="dense", help="training reward: dense, shaped or sparse (recorded in "
                                                     "the summary's env config)")
    p.add_argument("--eval-envs", dest="eval_envs", type=int, default=12)
    p.add_argument("--eval-iterations", dest="eval_iterations", type=int, default=1000)
    p.add_argument("--eval-cases", dest="eval_cases", nargs="*", default=[], metavar="CASE",
                   help="also evaluate under these randomization cases (default, A, B, C)")
    p.add_argument("--eval-deviation", dest="eval_deviation", type=float, default=None,
                   help="deviation for --eval-cases (default: the training deviation)")
    p.add_argument("--tolerance-deg", dest="tolerance_deg", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--eval-seed", dest="eval_seed", type=int, default=None,
                   help="the evaluation envs' seed (default: --seed + 1); report on seeds no search tuned on")
    p.add_argument("--segment-steps", dest="segment_steps", type=int, default=0,
                   help="epochs of at most this many env steps; the whole run state is checkpointed after "
                        "each, and the same command resumes it as the same run (default 0: brax's num_evals "
                        "sets the epochs)")
    p.add_argument("--stop-after-s", dest="stop_after_s", type=float, default=None,
                   help="end this process after the epoch that would pass this many seconds (exit status 75); "
                        "the same command continues the run (default: no limit)")
    p.add_argument("--env-set", dest="env_set", action="append", metavar="FIELD=VALUE",
                   help="env config override, dotted (e.g. shaping.grip_cost_per_m=50), for training and evaluation")
    p.add_argument("--train-env-set", dest="train_env_set", action="append", metavar="FIELD=VALUE",
                   help="env config override for training only (e.g. target_spread_deg=30: goal randomization)")
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="brax trainer override (JSON values, "
                   "e.g. network={\"value_hidden_layer_sizes\":[128,128]})")
    p.add_argument("--out", default="runs/baseline")
    p.set_defaults(func=cmd_baseline)
    add_grid_commands(sub)


def cmd_rl_grid(args) -> int:
    from baselines import grid
    spec = grid.load_spec(args.spec)   # a wrong field fails here, before anything compiles
    from netaif_jax import runtime
    runtime.configure()
    from baselines.resumable import STOPPED_EXIT_CODE, Stopped
    try:
        frame = grid.run(spec, args.out, only=args.only, seeds=args.seeds, stop_after_s=args.stop_after_s,
                         until_env_steps=args.until_env_steps)
    except Stopped as stopped:
        print(f"[rl-grid] {stopped}", flush=True)
        return STOPPED_EXIT_CODE
    with open(os.path.join(args.out, "summary.md")) as f:
        print(f.read())
    return 0 if len(frame) else 1


def add_grid_commands(sub) -> None:
    p = sub.add_parser("rl-grid", help="train and evaluate RL method configs x training seeds (resumable)")
    p.add_argument("--spec", required=True, help="grid spec, JSON or YAML (baselines/grid.py GridSpec)")
    p.add_argument("--out", required=True)
    p.add_argument("--only", nargs="*", default=None, metavar="LABEL", help="run only these labels")
    p.add_argument("--seeds", nargs="*", type=int, default=None, metavar="SEED", help="run only these training seeds")
    p.add_argument("--stop-after-s", dest="stop_after_s", type=float, default=None,
                   help="end this process after the epoch that would pass this many seconds (exit status 75); "
                        "the same command goes on (default: no limit)")
    p.add_argument("--until-env-steps", dest="until_env_steps", type=int, default=None, metavar="N",
                   help="train and judge only the budgets (judge_at, timesteps) up to N env steps; the same "
                        "command without it trains on from there (default: every budget)")
    p.set_defaults(func=cmd_rl_grid)
