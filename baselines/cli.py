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
            error = metrics.get("eval/episode_angle_error_deg")
            reward = metrics.get("eval/episode_reward")
            print(f"[{args.method}] steps {step:>10,}  reward {float(reward):9.2f}  "
                  f"summed |error| {float(error):9.1f} deg", file=sys.stderr, flush=True)

        make_policy, params, hyper, wall_train = rl.train(args.method, env, args.seed, overrides, progress)
        training_iterations = int(hyper["num_timesteps"])
        model_bytes = rl.param_bytes(params)
        from netaif_jax import checkpoint
        checkpoint.save_policy(os.path.join(args.out, "policy_checkpoint"), training_iterations, params,
                               {"method": args.method, "hyperparameters": json.loads(json.dumps(hyper, default=str)),
                                "env": env_config.to_dict(), "seed": args.seed})
        policy = rl.policy_for_evaluation(make_policy, params)
        init_state = lambda key: key

    result = evaluate.evaluate(env_config, policy, init_state, args.eval_envs, args.eval_iterations,
                               jax.random.PRNGKey(args.seed + 1), args.tolerance_deg, env=env)
    summary = {"method": args.method, "config": {"env": env_config.to_dict(), "hyperparameters": hyper,
                                                  "seed": args.seed, "eval_envs": args.eval_envs,
                                                  "eval_iterations": args.eval_iterations,
                                                  "tolerance_deg": args.tolerance_deg}}
    summary.update(evaluate.summary(result, env_config.target_deg))
    summary.update({
        "training_iterations": training_iterations,
        "training_tflops": None,  # XLA estimate of the training step: not wired yet (issue 4)
        "model_bytes": model_bytes,
        "training_wall_s": wall_train,
        "wall_s": result["wall_s"], "compile_s": result["compile_s"],
        "device": jax.devices()[0].device_kind,
    })
    with open(os.path.join(args.out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2, sort_keys=True, default=str)
    from netaif_jax.cli_run import format_rows
    print(format_rows(summary))
    return 0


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
    p.add_argument("--tolerance-deg", dest="tolerance_deg", type=float, default=0.5)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--set", action="append", metavar="KEY=VALUE", help="brax trainer override")
    p.add_argument("--out", default="runs/baseline")
    p.set_defaults(func=cmd_baseline)
