"""The cost of a frozen trained start's release (init.release_distance_m) on the NetAIF loop.

    python scripts/benchmarks/bench_release.py [--envs 768] [--iterations 400] [--repeats 3]

One process, native backend, the trained folder's deployed networks under the speed limit: the
same run with the release off (init.release_distance_m 0: the program without it) and on (the
default), alternating, each compiled once before timing. Prints control steps/s of each and the
ratio on / off (the release's share of an iteration), so a noisy machine still gives a ratio.
"""

from __future__ import annotations

import argparse
import json
import time

from netaif_jax import runtime

runtime.configure()

import jax  # noqa: E402

from netaif_jax import rollout, trained  # noqa: E402
from netaif_jax.config import RunConfig, resolve_init  # noqa: E402

TRAINED = "docs/robustness/experiment3/trained_seed100000"


def experiment_for(envs: int, iterations: int, release_m: float):
    run = resolve_init(RunConfig(envs=envs, iterations=iterations, chunk=100, seed=3).replace(**{
        "env.backend": "mujoco", "env.shape": "mixed", "env.arm_speed_limit_rad_s": 3.1,
        "env.disturbance.location_walk_speed_m_s": 0.2, "init.path": TRAINED,
        "init.release_distance_m": release_m}))
    run = trained.resolve_networks(run)
    experiment = rollout.Experiment(run)
    prepare = trained.loader(run)[1](experiment.params_in_axes)
    key = jax.random.PRNGKey(run.seed)
    init_fn, advance_fn, compile_s = experiment.compile(key)
    return experiment, prepare, init_fn, advance_fn, compile_s, key


def timed(setup) -> float:
    experiment, prepare, init_fn, advance_fn, _, key = setup
    params, carry = prepare(*init_fn(key))
    start = time.perf_counter()
    for _ in range(experiment.run.iterations // experiment.run.chunk):
        carry, _ = advance_fn(params, carry)
    jax.block_until_ready(carry)
    return experiment.run.envs * experiment.run.iterations / (time.perf_counter() - start)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--envs", type=int, default=768)
    parser.add_argument("--iterations", type=int, default=400)
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    setups = {"off": experiment_for(args.envs, args.iterations, 0.0),
              "on": experiment_for(args.envs, args.iterations, 0.05)}
    rates = {name: [] for name in setups}
    for _ in range(args.repeats):
        for name, setup in setups.items():
            rates[name].append(timed(setup))
    best = {name: max(r) for name, r in rates.items()}
    print(json.dumps({"envs": args.envs, "iterations": args.iterations, "control_steps_per_s": rates,
                      "best": best, "ratio_on_over_off": best["on"] / best["off"],
                      "device": jax.devices()[0].device_kind, "jax": jax.__version__}, indent=1))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
