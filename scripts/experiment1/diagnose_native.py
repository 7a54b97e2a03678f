"""Why NetAIF runs fail, on the CPU: the NumPy controller (deploy.py) on native MuJoCo, many seeds.

    python scripts/experiment1/diagnose_native.py --config docs/sweep_best_config.json --shape circle \
        --seeds 1000 1064 --set network.threshold=2.0 --out runs/diag.json

A research tool, ~20x faster per env on 2 cores than MJX on the CPU: each episode draws fresh
initial weights from its seed (the network's own distribution) and runs the deployed
controller, so it tests exactly the options deploy.py implements. Per episode it records the
final error, the failure class (netaif_jax/metrics.py's rules) and per-channel error sizes.
Numbers are not bit-identical to MJX (other physics engine, other random stream).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from multiprocessing import Pool

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

_WORKER = {}


def _artifact(run):
    """(manifest, tensors) of a freshly initialised network of `run` (one env, JAX on the CPU)."""
    import jax
    from netaif_jax import export, rollout
    experiment = rollout.Experiment(run.replace(envs=1, devices=1))
    params, carry = jax.jit(experiment.init)(jax.random.PRNGKey(0), experiment.template())
    return export.controller_artifact(experiment, params, carry, 0, {"checkpoint": "diagnose_native"})


def _init_worker(manifest, tensors, env_config_json, grasp_lost_m):
    from envs.valve.config import ValveConfig
    from envs.valve.native import NativeValve
    from netaif_jax import deploy
    config = ValveConfig.from_json(env_config_json)
    _WORKER["controller"] = deploy.Controller(manifest, tensors)
    _WORKER["env"] = NativeValve(config)
    _WORKER["grasp_lost_m"] = grasp_lost_m


def _episode(args):
    seed, iterations, tolerance_deg = args
    controller, env = _WORKER["controller"], _WORKER["env"]
    net = controller.network
    rng = np.random.default_rng(seed + 7_777_777)
    if net.distribution == "uniform":
        net.exported_weights = (rng.uniform(-1.0, 1.0, net.n_edges) * net.weight_scale).astype(np.float32)
    elif net.distribution == "gaussian":
        net.exported_weights = (rng.standard_normal(net.n_edges) * net.weight_scale).astype(np.float32)
    observation = env.reset(seed)
    controller.reset(seed=seed)
    ix = env.index
    lost_at, last_outside, max_error, errors = -1, 0, 0.0, []
    grip_max = 0.0
    for t in range(iterations):
        error_vec = controller.error(observation)
        command = controller.step_error(error_vec)
        observation = env.step(command)
        e = abs(env.angle_error_deg)
        max_error = max(max_error, e)
        if e > tolerance_deg:
            last_outside = t + 1
        grip = float(np.linalg.norm(env.data.site_xpos[ix["grip_site"]] - env.data.site_xpos[ix["handle_site"]]))
        grip_max = max(grip_max, grip)
        if lost_at < 0 and grip > _WORKER["grasp_lost_m"]:
            lost_at = t + 1
        if t % 100 == 99:
            errors.append(np.abs(error_vec).tolist())
    final = abs(env.angle_error_deg)
    converged = final <= tolerance_deg
    if converged:
        kind = "converged"
    elif env.failed:
        kind = "nan"
    elif lost_at >= 0:
        kind = "grasp_lost"
    elif max_error > 90.0:
        kind = "spun"
    else:
        kind = "stalled"
    return {"seed": seed, "final_error_deg": final, "class": kind, "grasp_lost_at": lost_at,
            "grip_distance_max_m": grip_max, "iterations_to_convergence": last_outside + 1 if converged else -1,
            "resets_total": net.resets_total, "channel_error_every_100": errors}


def main() -> int:
    parser = argparse.ArgumentParser()
    parser.add_argument("--config", default=None, help="a RunConfig JSON (default: RunConfig())")
    parser.add_argument("--set", nargs="*", default=[], help="dotted overrides, key=value (JSON values)")
    parser.add_argument("--shape", default="square")
    parser.add_argument("--seeds", nargs=2, type=int, default=[1000, 1064], help="first, last (exclusive)")
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--grasp-lost-m", type=float, default=0.02)
    parser.add_argument("--workers", type=int, default=2)
    parser.add_argument("--out", default=None)
    args = parser.parse_args()
    from netaif_jax import runtime
    runtime.configure()
    from netaif_jax.config import RunConfig
    run = RunConfig.from_json(open(args.config).read()) if args.config else RunConfig()
    overrides = {}
    for item in args.set:
        key, value = item.split("=", 1)
        try:
            overrides[key] = json.loads(value)
        except json.JSONDecodeError:
            overrides[key] = value
    run = run.replace(**{"env.shape": args.shape, **overrides})
    manifest, tensors = _artifact(run)
    start = time.perf_counter()
    jobs = [(s, args.iterations, run.tolerance_deg) for s in range(*args.seeds)]
    with Pool(args.workers, _init_worker, (manifest, tensors, run.env.to_json(), args.grasp_lost_m)) as pool:
        rows = pool.map(_episode, jobs, chunksize=1)
    wall = time.perf_counter() - start
    classes = {}
    for r in rows:
        classes[r["class"]] = classes.get(r["class"], 0) + 1
    final = np.array([r["final_error_deg"] for r in rows])
    its = np.array([r["iterations_to_convergence"] for r in rows if r["iterations_to_convergence"] > 0])
    summary = {"shape": args.shape, "seeds": args.seeds, "n": len(rows), "classes": classes,
               "converged_fraction": classes.get("converged", 0) / len(rows),
               "mean_error_deg": float(final.mean()), "median_error_deg": float(np.median(final)),
               "p95_error_deg": float(np.percentile(final, 95)),
               "median_iterations": float(np.median(its)) if its.size else None, "wall_s": wall,
               "overrides": overrides}
    print(json.dumps({k: v for k, v in summary.items()}, default=str))
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            json.dump({"summary": summary, "config": run.to_dict(), "episodes": rows}, f)
    return 0


if __name__ == "__main__":
    sys.exit(main())
