"""PPO's own loop (baselines/agents/ppo_loop.py) against brax's ppo.train, in one process.

    python scripts/benchmarks/bench_ppo_loop.py [--envs 256] [--out docs/baselines/bench_ppo_loop_cpu.json]

Experiment 2's PPO settings (batch 256 x 8 minibatches x unroll 20 = 40,960 env steps per
iteration, 4 passes), native physics, the shaped reward and goal randomization; 3 epochs of 2
iterations each, timed after the first (which compiles), env steps per second of each trainer.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import time

from netaif_jax import runtime

runtime.configure()


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--envs", type=int, default=256)
    parser.add_argument("--out", default="docs/baselines/bench_ppo_loop_cpu.json")
    args = parser.parse_args()
    import jax
    import envs
    from baselines import methods, rl
    from envs.valve.config import ValveConfig
    method = methods.get("ppo")
    env = envs.make("valve", ValveConfig(shape="mixed", case="A", deviation=0.75, reward="shaped", backend="mujoco",
                                         target_spread_deg=40.0, target_random_direction=True))
    hyper = rl.hyperparameters(method, dict(num_timesteps=3 * 2 * 40_960, num_envs=args.envs, episode_length=2000,
                                            batch_size=256, num_minibatches=8, unroll_length=20,
                                            num_updates_per_batch=4, entropy_cost=0.001, learning_rate=0.001,
                                            discounting=0.97, num_evals=4, num_eval_envs=16,
                                            network={"value_hidden_layer_sizes": [128, 128, 128], "init_noise_std": 0.3}))
    brax_sps = []
    rl.train(method, env, 0, hyper, progress=lambda step, m: brax_sps.append(m.get("training/sps")))
    loop = method.agent.make_loop(method, env, hyper, 0)
    state = loop.init()
    loop_sps = []
    for _ in range(loop.epochs):
        state, metrics = loop.epoch(state)
        loop_sps.append(metrics["training/sps"])
    brax_timed = [s for s in brax_sps if s][1:]
    result = {"date": time.strftime("%Y-%m-%d"), "machine": runtime.machine(), "platform": platform.platform(),
              "jax": jax.__version__, "envs": args.envs, "env_steps_per_epoch": loop.env_steps_per_epoch,
              "brax_env_steps_per_s": brax_timed, "loop_env_steps_per_s": loop_sps[1:],
              "ratio_loop_to_brax": (sum(loop_sps[1:]) / len(loop_sps[1:])) / (sum(brax_timed) / len(brax_timed))}
    os.makedirs(os.path.dirname(args.out), exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(json.dumps(result, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
