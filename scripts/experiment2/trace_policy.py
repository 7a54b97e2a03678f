"""Trace a trained RL baseline: its angle error, grip distance and actions over one rollout.

    python scripts/experiment2/trace_policy.py docs/baselines/experiment2/ppo/seed_0 --envs 9 --iterations 2000

Loads the run folder's policy (baselines/models.load_policy), rolls it out on the run's own
judged env config (the evaluation's, not the training env's) and prints, at a few
iterations, every env's signed angle error and grip-site-to-handle distance, then the mean
action before and after a split point. This is how the tuning notes read what a policy does
(docs/baselines/tuning/README.md): whether it loses the grasp, overshoots or drifts.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("run_dir")
    parser.add_argument("--envs", type=int, default=9)
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--seed", type=int, default=100000, help="physics draw and reset keys (default: a tuning seed)")
    parser.add_argument("--at", type=int, nargs="*", default=[0, 50, 100, 200, 400, 800, 1200, 1999])
    args = parser.parse_args(argv)
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import numpy as np
    import envs
    from baselines import models
    from envs.valve.config import ValveConfig
    from envs.valve.env import batched
    with open(os.path.join(args.run_dir, "summary.json")) as f:
        summary = json.load(f)
    env = envs.make("valve", ValveConfig.from_dict(summary["config"]["env"]))
    policy, _, _ = models.load_policy(args.run_dir, env)
    model_key, reset_key, policy_key = jax.random.split(jax.random.PRNGKey(args.seed), 3)
    batch, in_axes = env.randomize(jax.random.split(model_key, args.envs))
    reset, step = batched(env, batch, in_axes)

    @jax.jit
    def rollout(state, keys):
        def body(carry, _):
            state, keys = carry
            action, keys = jax.vmap(policy, in_axes=(in_axes, 0, 0))(batch, state, keys)
            state = step(state, action)
            return (state, keys), (state.info["angle_error_deg"], state.metrics["grip_distance_m"], action)
        return jax.lax.scan(body, (state, keys), None, length=args.iterations)[1]

    state = reset(jax.random.split(reset_key, args.envs))
    error, grip, action = map(np.asarray, rollout(state, jax.random.split(policy_key, args.envs)))
    print(f"{summary['method']} from {args.run_dir}; shapes {np.asarray(state.info['shape_id']).tolist()} "
          "(0 square, 1 triangle, 2 circle)")
    row = lambda values, fmt: " ".join(format(float(v), fmt) for v in values)  # noqa: E731
    for t in [t for t in args.at if t < args.iterations]:
        print(f"it {t:>5}  error deg {row(error[t], '7.1f')}   grip cm {row(100 * grip[t], '5.1f')}")
    split = min(200, args.iterations // 2)
    print(f"mean action, its < {split}: {row(action[:split].mean((0, 1)), '5.2f')}; its >= {split}: "
          f"{row(action[split:].mean((0, 1)), '5.2f')} (6 arm joint-target deltas, then the gripper)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
