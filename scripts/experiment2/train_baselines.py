"""Train a brax baseline for as many env steps as fit a wall-clock budget, then evaluate it.

    python scripts/experiment2/train_baselines.py ppo --budget-s 300 --epoch-steps 2000000 -- \
        --shape mixed --case A --deviation 0.75 --envs 4096 --eval-envs 3072 --out runs/ppo

First one brax epoch of `--epoch-steps` is trained alone (it compiles the training program
and measures its speed); then `netaif baseline METHOD` trains k epochs of the same size, k
chosen to fit what is left of the budget. The epoch program is the same in both (brax's
steps per epoch = timesteps / (num_evals - 1)), so the second run loads it from the
persistent compilation cache. Everything after `--` goes to `netaif baseline`.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time

from netaif_jax import runtime


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("method")
    parser.add_argument("--budget-s", type=float, required=True, help="wall budget for calibration + training")
    parser.add_argument("--epoch-steps", type=int, required=True, help="env steps per brax epoch")
    parser.add_argument("--max-epochs", type=int, default=100)
    args, rest = parser.parse_known_args(argv)
    rest = [a for a in rest if a != "--"]
    runtime.configure()
    import envs
    from baselines import methods, rl
    from envs.valve.config import ValveConfig
    from experiments.cli import main as cli

    known = argparse.ArgumentParser(add_help=False)
    for flag, default in (("--shape", "mixed"), ("--task", "turn"), ("--case", "default")):
        known.add_argument(flag, default=default)
    known.add_argument("--deviation", type=float, default=0.0)
    known.add_argument("--envs", type=int, default=256)
    known.add_argument("--seed", type=int, default=0)
    known.add_argument("--episode-length", dest="episode_length", type=int, default=0)
    known.add_argument("--eval-iterations", dest="eval_iterations", type=int, default=1000)
    known.add_argument("--reward", default="dense")
    known.add_argument("--set", action="append", default=[])
    env_args, _ = known.parse_known_args(rest)
    config = ValveConfig(task=env_args.task, shape="mixed" if env_args.shape == "all" else env_args.shape,
                         case=env_args.case, deviation=env_args.deviation, reward=env_args.reward)
    overrides = {k: json.loads(v) for k, v in (a.split("=", 1) for a in env_args.set)}
    overrides.update(num_timesteps=args.epoch_steps, num_envs=env_args.envs, num_evals=2)
    # As `netaif baseline` sets it (episodes as long as the judged horizon unless given), so the
    # calibration epoch and the training run build the same program.
    overrides["episode_length"] = env_args.episode_length or env_args.eval_iterations

    start = time.perf_counter()
    speeds = []
    rl.train(methods.get(args.method, trained=True), envs.make("valve", config), env_args.seed, overrides,
             progress=lambda step, m: speeds.append(float(m.get("training/sps", math.nan))))
    calibration_s = time.perf_counter() - start
    # The calibration epoch's time includes its compile, so this underestimates the speed:
    # the budget errs on the short side.
    epoch_s = args.epoch_steps / speeds[-1] if speeds and speeds[-1] > 0 else calibration_s
    left = args.budget_s - calibration_s
    epochs = int(max(1, min(args.max_epochs, left // epoch_s)))
    print(f"[{args.method}] calibration: {calibration_s:.0f} s for one epoch of {args.epoch_steps:,} steps "
          f"(compile included; {speeds[-1]:.0f} steps/s); training {epochs} epochs in the {left:.0f} s left",
          file=sys.stderr, flush=True)
    return cli.main(["baseline", args.method, *rest, "--timesteps", str(epochs * args.epoch_steps),
                     "--set", f"num_evals={epochs + 1}"])


if __name__ == "__main__":
    sys.exit(main())
