"""`netaif baseline {ppo,sac,pd}`: train (where the method trains), checkpoint, evaluate, summarize.

The evaluation is the shared harness (baselines/evaluate.py) on the same env config, with
the same metrics and summary keys as `netaif run`, plus training_iterations,
training_tflops and model_bytes.
"""

from __future__ import annotations

import json
import os
import sys

METHODS = ("ppo", "sac", "sac-noise", "sac-her", "sac-her-noise", "pd")


def cmd_baseline(args) -> int:
    from envs.config_util import check_choice, check_positive_int
    from envs.valve.config import ValveConfig
    check_choice("method", args.method, METHODS)
    check_positive_int("envs", args.envs)
    check_positive_int("timesteps", args.timesteps)
    check_positive_int("eval_iterations", args.eval_iterations)
    from envs.valve.config import CASES
    for case in args.eval_cases:
        check_choice("eval_cases", case, CASES)
    env_config = ValveConfig(task=args.task, shape="mixed" if args.shape == "all" else args.shape,
                             case=args.case, deviation=args.deviation)
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import jax.numpy as jnp
    import envs
    from baselines import evaluate
    from netaif_jax.config import ControlLawConfig

    env = envs.make("valve", env_config)
    os.makedirs(args.out, exist_ok=True)
    law = ControlLawConfig()
    hyper, training_iterations, wall_train, model_bytes = {}, 0, 0.0, 0
    curve = []  # per brax evaluation: env steps, eval reward, summed |error|, training steps/s
    if args.method == "pd":
        from baselines import pd
        pd_config = pd.PDConfig()
        policy = pd.make_policy(env, pd_config, law)
        init_state = lambda key: jnp.zeros((), jnp.int32)
        hyper = {"kp": pd_config.kp, "kd": pd_config.kd, "control_law": law.to_dict()}
        model_bytes = 8  # two float32 gains
    else:
        from baselines import rl
        overrides = dict(num_timesteps=args.timesteps, num_envs=args.envs)
        if args.episode_length:
            overrides["episode_length"] = args.episode_length
        overrides.update({k: json.loads(v) for k, v in (a.split("=", 1) for a in args.set or [])})


        def progress(step, metrics):
            error = float(metrics.get("eval/episode_angle_error_deg", float("nan")))
            reward = float(metrics.get("eval/episode_reward", float("nan")))
            sps = float(metrics.get("training/sps", float("nan")))
            curve.append({"env_steps": int(step), "eval_reward": reward, "eval_summed_error_deg": error,
                          "training_env_steps_per_s": sps})
            print(f"[{args.method}] steps {step:>10,}  reward {reward:9.2f}  summed |error| {error:9.1f} deg  "
                  f"{sps:9.0f} steps/s", file=sys.stderr, flush=True)

        make_policy, params, hyper, wall_train = rl.train(args.method, env, args.seed, overrides, progress)
        training_iterations = int(hyper["num_timesteps"])
        model_bytes = rl.param_bytes(params)
        from netaif_jax import checkpoint
        checkpoint.save_policy(os.path.join(args.out, "policy_checkpoint"), training_iterations, params,
                               {"method": args.method, "hyperparameters": json.loads(json.dumps(hyper, default=str)),
                                "env": env_config.to_dict(), "seed": args.seed})
        policy = rl.policy_for_evaluation(make_policy, params)
        init_state = lambda key: key

    eval_deviation = args.deviation if args.eval_deviation is None else args.eval_deviation
    flops = None
    if args.method != "pd":
        from baselines import models
        flops = models.training_flops(args.method, hyper, env.observation_size, env.action_size)
    summary = {"method": args.method, "config": {"env": env_config.to_dict(), "hyperparameters": hyper,
                                                  "seed": args.seed, "eval_envs": args.eval_envs,
                                                  "eval_iterations": args.eval_iterations,
                                                  "eval_cases": args.eval_cases, "eval_deviation": eval_deviation,
                                                  "tolerance_deg": args.tolerance_deg},
               "training_iterations": training_iterations,
               "training_curve": curve,
               # brax times each epoch after it ran; the first epoch includes compilation.
               "training_env_steps_per_s": curve[-1]["training_env_steps_per_s"] if len(curve) > 1 else None,
               "training_tflops": None if flops is None else flops["tflops"],
               "training_flops_estimate": flops,
               "model_bytes": model_bytes,
               "training_wall_s": wall_train,
               "device": jax.devices()[0].device_kind,
               "evaluated": False}
    _write_summary(args.out, summary)  # the trained policy is usable even if evaluation is cut short

    result = evaluate.evaluate(env_config, policy, init_state, args.eval_envs, args.eval_iterations,
                               jax.random.PRNGKey(args.seed + 1), args.tolerance_deg, env=env)
    summary.update(evaluate.summary(result, env_config.target_deg))
    summary.update(wall_s=result["wall_s"], compile_s=result["compile_s"])
    # The same policy under other randomization cases (paper Table 3): same envs count, key
    # and budget; each case's models are values of the same compiled program's inputs.
    summary["per_case"] = {}
    for case in args.eval_cases:
        case_config = env_config.replace(case=case, deviation=eval_deviation)
        case_result = evaluate.evaluate(case_config, policy, init_state, args.eval_envs, args.eval_iterations,
                                        jax.random.PRNGKey(args.seed + 1), args.tolerance_deg,
                                        env=envs.make("valve", case_config))
        summary["per_case"][case] = evaluate.summary(case_result, case_config.target_deg)
    summary["evaluated"] = True
    _write_summary(args.out, summary)
    from netaif_jax.cli_run import format_rows
    print(format_rows(summary))
    for case, block in summary["per_case"].items():
        print(f"case {case} at deviation {eval_deviation:g}: accuracy {block['accuracy_pct']:.2f}%, "
              f"median error {block['final_error_deg']['median']:.3f} deg, "
              f"converged {100 * block['converged_fraction']:.1f}%")
    if flops is not None:
        print(f"training: {training_iterations:,} env steps, {flops['tflops']:.3g} TFLOPs (XLA estimate, "
              f"learner only), {model_bytes:,} model bytes, {wall_train:.0f} s")
    return 0


def _write_summary(out: str, summary: dict) -> None:
    """summary.json, replaced atomically (a reader never sees half a file)."""
    path = os.path.join(out, "summary.json")
    with open(path + ".tmp", "w") as f:
        json.dump(summary, f, indent=2, sort_keys=True, default=str)
    os.replace(path + ".tmp", path)


def add_commands(sub) -> None:
    p = sub.add_parser("baseline", help="train and evaluate a baseline (ppo, sac, pd) on the valve env")
    p.add_argument("method", help=", ".join(METHODS))
    p.add_argument("--shape", default="mixed")
    p.add_argument("--task", default="turn")
    p.add_argument("--case", default="default")
    p.add_argument("--deviation", type=float, default=0.0)
    p.add_argument("--timesteps", type=int, default=2_000_000)
    p.add_argument("--envs", type=int, default=256, help="training envs")
    p.add_argument("--episode-length", dest="episode_length", type=int, default=0)
    p.add_argument("--eval-envs", dest="eval_envs", type=int, default=12)
    p.add_argument("--eval-iterations", dest="eval_iterations", type=int, default=1000)
    p.add_argument("--eval-cases", dest="eval_cases", nargs="*", default=[], metavar="CASE",
                   help="also evaluate under these randomization cases (default, A, B, C)")
    p.add_argument("--eval-deviation", dest="eval_deviation", type=float, default=None,
                   help="deviation for --eval-cases (default: the training deviation)")
    p.add_argument("--tolerance-deg", dest="tolerance_deg", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="brax trainer override")
    p.add_argument("--out", default="runs/baseline")
    p.set_defaults(func=cmd_baseline)
