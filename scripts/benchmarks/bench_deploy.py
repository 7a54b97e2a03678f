"""Deployment latency on one CPU core: the NumPy controller (deploy.py) at the paper's network size.

Builds a controller file at Table 7's size (332 nodes, 1,872 connections; the paper does not
give its topology, so: hidden layers of 22 and 296 nodes, strides 1, 5, 5), pins the process
to one core, and times per step (perf_counter_ns around each call) on a recorded
native-MuJoCo episode:
  network   Algorithm 1 alone on the episode's error vectors (deploy.Network.step);
  law       the turn control law (forward kinematics, Jacobian, 6x6 solve);
  controller both: Controller.step(observation) -> motor command;
  physics   one mj_step of the valve scene, for scale.
Also the default 21-node network, and the file sizes beside Table 7's 16,304 bytes.

    python scripts/benchmarks/bench_deploy.py --out docs/bench_deploy_cpu.json
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import tempfile
import time
from types import SimpleNamespace

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__)))))

PAPER = {"mean_ms": 4.53, "sd_ms": 2.09, "median_ms": 5.38, "p25_ms": 2.75, "p75_ms": 6.21,
         "bytes": 16304, "nodes": 332, "connections": 1872, "cpu": "Intel Core i9-9880H 2.4 GHz (Table 8)"}
PAPER_SIZE = {"network.hidden_widths": [22, 296], "network.strides": [1, 5, 5]}
GOAL_US = 20.0


def stats_us(ns: np.ndarray) -> dict:
    us = np.asarray(ns, float) / 1e3
    return {"mean": float(us.mean()), "sd": float(us.std()), "median": float(np.median(us)),
            "p25": float(np.percentile(us, 25)), "p75": float(np.percentile(us, 75)),
            "p99": float(np.percentile(us, 99)), "steps": int(us.size)}


def build_artifact(changes: dict, path: str) -> dict:
    """A controller file of an untrained network of that config (weights as init_state draws them)."""
    import jax
    from netaif_jax import deploy, export, network, rollout
    from netaif_jax.config import RunConfig
    run = RunConfig(envs=1).replace(**changes)
    experiment = rollout.Experiment(run)
    params = network.make_params(run.network, experiment.topology, jax.random.PRNGKey(1))
    params = params.replace(uniselector_table=params.uniselector_table[None])  # a batch of one
    # One compiled program: run op by op, init_state's vmap compiled ~70 small programs (15 s).
    init = jax.jit(jax.vmap(lambda p, k: network.init_state(p, k, experiment.choices),
                            in_axes=(experiment.params_in_axes, 0)))
    net_state = init(params, jax.random.split(jax.random.PRNGKey(2), 1))
    manifest, tensors = export.controller_artifact(
        experiment, params, SimpleNamespace(net_state=net_state, shape_ids=_shape_ids(run)), 0,
        {"note": "untrained, for timing"})
    size = deploy.write_artifact(path, manifest, tensors)
    return {"file_bytes": size, **experiment.topology.counts(),
            "weight_and_signal_bytes": int(tensors["weights"].nbytes + tensors["edge_src"].nbytes
                                           + tensors["edge_dst"].nbytes + 4 * experiment.topology.nodes)}


def _shape_ids(run):
    """The one env's handle (the exported file records it): the config's, square for "mixed"."""
    from envs.valve.config import SHAPES
    return np.asarray([SHAPES.index(run.env.shape) if run.env.shape in SHAPES else 0])


def time_calls(fn, inputs, repeats: int) -> np.ndarray:
    out = np.empty(len(inputs) * repeats, np.int64)
    clock = time.perf_counter_ns
    k = 0
    for _ in range(repeats):
        for x in inputs:
            start = clock()
            fn(x)
            out[k] = clock() - start
            k += 1
    return out


def bench(path: str, steps: int, repeats: int) -> dict:
    from envs.valve.native import NativeValve
    from experiments import sim_to_sim
    from netaif_jax import deploy
    controller = deploy.Controller.load(path, seed=0)
    env = NativeValve(sim_to_sim.env_config(controller.manifest, shape="square"))
    # Record an episode driven by this controller: its observations and error vectors.
    observation = env.reset(0)
    observations, errors, physics = [], [], []
    for _ in range(steps):
        observations.append(observation)
        errors.append(controller.error(observation))
        observation = env.step(controller.step(observation))
    physics = np.asarray(env.physics_step_s) * 1e9
    resets_per_step = controller.network.resets_total / steps
    result = {}
    controller.reset(seed=0)
    result["network"] = stats_us(time_calls(controller.network.step, errors, repeats))
    result["network"]["resets_per_step"] = controller.network.resets_total / (steps * repeats)
    finger = controller.finger_target_m
    result["law"] = stats_us(time_calls(lambda o: controller.law.error(o, finger), observations, repeats))
    controller.reset(seed=0)
    result["controller"] = stats_us(time_calls(controller.step, observations, repeats))
    result["physics_mj_step"] = stats_us(physics)
    result["episode"] = {"steps": steps, "final_error_deg": abs(env.angle_error_deg),
                         "resets_per_step": resets_per_step}
    return result


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=2000, help="control steps of the recorded episode")
    parser.add_argument("--repeats", type=int, default=5, help="passes over the recorded inputs")
    parser.add_argument("--core", type=int, default=None, help="CPU core to pin to (default: the last allowed)")
    parser.add_argument("--out", default=None, help="write the JSON here (e.g. docs/bench_deploy_cpu.json)")
    args = parser.parse_args(argv)
    core = args.core if args.core is not None else max(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {core})  # one core, as a small robot computer would give it
    from netaif_jax import runtime
    runtime.configure()
    results = {"pinned_core": core, "cpu": platform.processor() or platform.machine(),
               "python": platform.python_version(), "numpy": np.__version__, "paper": PAPER,
               "goal_us_per_step": GOAL_US, "networks": {}}
    with tempfile.TemporaryDirectory() as tmp:
        for name, changes in (("paper_size", PAPER_SIZE), ("default", {})):
            path = os.path.join(tmp, f"{name}.netaif")
            sizes = build_artifact(changes, path)
            timing = bench(path, args.steps, args.repeats)
            results["networks"][name] = {"config": changes, "sizes": sizes, **timing}
    paper_net = results["networks"]["paper_size"]
    results["summary"] = {
        "paper_size_network_median_us": paper_net["network"]["median"],
        "paper_size_network_mean_us": paper_net["network"]["mean"],
        "paper_size_controller_median_us": paper_net["controller"]["median"],
        "paper_mean_us": PAPER["mean_ms"] * 1e3,
        "network_under_goal": paper_net["network"]["median"] < GOAL_US,
        "controller_under_goal": paper_net["controller"]["median"] < GOAL_US,
        "file_bytes": paper_net["sizes"]["file_bytes"],
        "weight_and_signal_bytes": paper_net["sizes"]["weight_and_signal_bytes"],
        "paper_bytes": PAPER["bytes"],
    }
    text = json.dumps(results, indent=2, sort_keys=True)
    if args.out:
        os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
        with open(args.out, "w") as f:
            f.write(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
