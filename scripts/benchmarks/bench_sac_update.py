"""ms per SAC gradient update: brax's own sac.train, our loop's epoch and the bare update, in one process.

    python scripts/benchmarks/bench_sac_update.py [--envs 128 --updates-per-step 8 --steps 40]

Three timings of the same SAC (batch 256, brax's networks at hidden 2 x 128, the valve env's
36 observations and 7 actions, the method's defaults otherwise), after their compiles:

- brax: brax's sac.train, a short run of 3 epochs of --steps training steps; brax's own
  'training/sps' of the epochs after the first (which compiles) gives the time of one
  training step (num_envs env steps / sps), divided by grad_updates_per_step;
- loop: baselines/agents/sac_loop.py, the same arguments; epochs of --steps training steps
  (each: one actor step of every env into the replay buffer, one sample, grad_updates_per_step
  updates), the epoch's wall time over its updates;
- bare: the loop's update step alone (temperature, critic and actor losses, gradients, three
  Adam steps, the Polyak target) scanned over --steps x grad_updates_per_step batches
  sampled from the loop's prefilled buffer: no env, no sampling.

brax and loop include each training step's actor step of num_envs envs (shared among its
updates); bare is the learner's floor. The repeats are interleaved (loop, bare, loop, ...) so
machine noise falls on both; the table gives medians. Writes --out (JSON: the rows, the
settings, the environment as scripts/bench.py records it).
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import sys
import time

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
sys.path.insert(0, ROOT)
sys.path.insert(0, os.path.join(ROOT, "scripts"))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--envs", type=int, default=128, help="num_envs (SAC's default: 128)")
    parser.add_argument("--updates-per-step", type=int, default=8, help="grad_updates_per_step (default 8)")
    parser.add_argument("--batch", type=int, default=256)
    parser.add_argument("--hidden", type=int, nargs="+", default=[128, 128])
    parser.add_argument("--steps", type=int, default=40, help="training steps per timed epoch")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--episode-length", type=int, default=100)
    parser.add_argument("--backend", default="auto",
                        help="env physics: auto (MJX on a GPU, native on a CPU), mjx, mujoco")
    parser.add_argument("--out", default=None, help="JSON path (default docs/baselines/bench_sac_update_DEVICE.json)")
    args = parser.parse_args(argv)
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import jax.numpy as jnp
    import envs
    from baselines import methods, resumable, rl
    from baselines.agents import sac
    from bench import environment
    from envs.valve.config import ValveConfig

    env = envs.make("valve", ValveConfig(shape="mixed", case="A", deviation=0.75, backend=args.backend))
    method = methods.get("sac")
    prefill = 8 * args.envs   # 8 actor steps: enough rows for the batches, little time
    per_epoch = args.steps * args.envs
    overrides = dict(num_envs=args.envs, batch_size=args.batch, grad_updates_per_step=args.updates_per_step,
                     min_replay_size=prefill, max_replay_size=prefill + (args.repeats + 2) * per_epoch,
                     episode_length=args.episode_length, num_eval_envs=16,
                     network={"hidden_layer_sizes": list(args.hidden)})
    updates_per_epoch = args.steps * args.updates_per_step
    settings = {**overrides, "observation_size": env.observation_size, "action_size": env.action_size,
                "backend": env.backend, "steps_per_epoch": args.steps, "repeats": args.repeats}
    print(f"SAC update: batch {args.batch}, hidden {args.hidden}, obs {env.observation_size}, act {env.action_size}, "
          f"{args.envs} envs x {args.updates_per_step} updates per step, {env.backend} physics, "
          f"{jax.devices()[0].device_kind}", flush=True)
    rows = {}

    # brax's own trainer: 3 epochs (the first compiles), brax's sps of the last two.
    start = time.perf_counter()
    sps = []
    rl.train(method, env, 0, {**overrides, "num_timesteps": prefill + 3 * per_epoch, "num_evals": 4},
             progress=lambda step, m: sps.append(m.get("training/sps")))
    brax_ms = [1e3 * args.envs / s / args.updates_per_step for s in sps if s is not None][1:]
    rows["brax sac.train"] = {"ms_per_update": brax_ms, "wall_s": time.perf_counter() - start}
    print(f"brax: {brax_ms} ms per update ({rows['brax sac.train']['wall_s']:.0f} s in all)", flush=True)

    # Our loop, and its update step alone on batches of its own prefilled buffer.
    hyper = resumable.with_epochs(method, rl.hyperparameters(method, {**overrides, "num_timesteps": prefill + 8 * per_epoch,
                                                                     "num_evals": 9}), 0)
    loop = sac.make_loop(method, env, hyper, 0)
    start = time.perf_counter()
    state = loop.init()
    state, _ = loop.epoch(state)       # compiles
    loop_compile_s = time.perf_counter() - start
    n = updates_per_epoch
    keys = jax.random.split(jax.random.PRNGKey(2), args.steps)   # one sample per training step, as the loop
    batches = jax.vmap(lambda k: loop.replay_buffer.sample_internal(state.buffer_state.replace(key=k))[1])(keys)
    batches = jax.tree_util.tree_map(lambda x: jnp.reshape(x, (n, args.batch) + x.shape[2:]), batches)
    bare = jax.jit(lambda training, key, batches: jax.lax.scan(loop._sgd_step, (training, key), batches)[0][0])
    start = time.perf_counter()
    jax.block_until_ready(bare(state.training, jax.random.PRNGKey(3), batches))
    bare_compile_s = time.perf_counter() - start
    loop_ms, bare_ms = [], []
    for _ in range(args.repeats):
        jax.block_until_ready(state)
        t = time.perf_counter()
        state, metrics = loop.epoch(state)   # floats: the epoch has finished
        loop_ms.append(1e3 * (time.perf_counter() - t) / updates_per_epoch)
        t = time.perf_counter()
        jax.block_until_ready(bare(state.training, jax.random.PRNGKey(3), batches))
        bare_ms.append(1e3 * (time.perf_counter() - t) / n)
    rows["loop epoch"] = {"ms_per_update": loop_ms, "compile_s": loop_compile_s}
    rows["bare update"] = {"ms_per_update": bare_ms, "compile_s": bare_compile_s}

    for row in rows.values():
        row["median_ms_per_update"] = statistics.median(row["ms_per_update"])
    base = rows["bare update"]["median_ms_per_update"]
    print("\n| what | ms per update (median) | repeats | / bare |\n| --- | ---: | ---: | ---: |")
    for name, row in rows.items():
        print(f"| {name} | {row['median_ms_per_update']:.3f} | {len(row['ms_per_update'])} "
              f"| {row['median_ms_per_update'] / base:.2f} |")
    env_info = environment()
    out = args.out or os.path.join(ROOT, "docs", "baselines",
                                   "bench_sac_update_" + env_info["device"].lower().replace(" ", "_") + ".json")
    record = {"command": "python scripts/benchmarks/bench_sac_update.py " + " ".join(argv if argv is not None
                                                                                      else sys.argv[1:]),
              "environment": env_info, "settings": settings, "rows": rows,
              "load_1min": os.getloadavg()[0], "cores": len(os.sched_getaffinity(0))}
    os.makedirs(os.path.dirname(out), exist_ok=True)
    with open(out, "w") as f:
        json.dump(record, f, indent=2, default=float)
    print(f"wrote {out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
