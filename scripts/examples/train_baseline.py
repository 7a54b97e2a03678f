"""Train and evaluate a baseline on the same env and harness as NetAIF.

    python scripts/examples/train_baseline.py --method pd --tiny
    python scripts/examples/train_baseline.py --method ppo          # GPU-sized
"""

import argparse

from baselines import train

parser = argparse.ArgumentParser()
parser.add_argument("--method", default="pd", help="pd, ppo, sac, sac-her, sac-noise, sac-her-noise")
parser.add_argument("--tiny", action="store_true")
parser.add_argument("--out", default="runs/example_baseline")
args = parser.parse_args()

# --tiny shrinks one training iteration to fit 2,000 env steps (brax refuses less than one:
# PPO's default iteration is 512 x 10 x 32 = 163,840 steps, SAC's prefill 8,192).
TINY = {"episode_length": 20, "num_evals": 1}
TINY.update({"unroll_length": 5, "batch_size": 8, "num_minibatches": 2, "num_updates_per_batch": 1}
            if args.method == "ppo" else {"min_replay_size": 256, "batch_size": 32, "grad_updates_per_step": 1})
summary = train(args.method, shape="all", timesteps=2_000 if args.tiny else 8_000_000,
                envs=8 if args.tiny else 4096, eval_envs=3 if args.tiny else 768,
                eval_iterations=300 if args.tiny else 2000, out=args.out,
                overrides=TINY if args.tiny and args.method != "pd" else None)
print(f"{args.method}: median final error {summary['final_error_deg']['median']:.3f} deg, "
      f"accuracy {summary['accuracy_pct']:.1f}%, converged {100 * summary['converged_fraction']:.0f}%, "
      f"trained on {summary['training_iterations']:,} env steps")
