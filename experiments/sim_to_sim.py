"""Sim-to-sim: an exported NetAIF controller (deploy.py, NumPy) driving the native MuJoCo valve.

The NetAIF glue between deploy.Controller and envs/valve/native.py; no JAX is used on this
path. Reports what the paper's Table 8 reports (per-step controller latency: mean, sd,
median, p25, p75) beside the final error, accuracy and the physics step time.
"""

from __future__ import annotations

import dataclasses
import time
from typing import Optional

import numpy as np

from netaif_jax import deploy, metrics

PAPER_TABLE8_MS = {"mean": 4.53, "sd": 2.09, "median": 5.38, "p25": 2.75, "p75": 6.21}


def latency_stats_us(seconds: np.ndarray) -> dict:
    """Table 8's statistics of per-step times, in microseconds."""
    us = np.asarray(seconds, float) * 1e6
    return {"mean": float(us.mean()), "sd": float(us.std()), "median": float(np.median(us)),
            "p25": float(np.percentile(us, 25)), "p75": float(np.percentile(us, 75)),
            "max": float(us.max()), "steps": int(us.size)}


def env_config(manifest: dict, shape: Optional[str] = None, case: Optional[str] = None,
               deviation: Optional[float] = None, env_overrides: Optional[dict] = None):
    """The artifact's own env config (from its source RunConfig), with shape/case overrides and
    any dotted ValveConfig fields (disturbance.*, filter.*). shape None: the exported network's
    own handle (the file's source.shape), so a network exported from a mixed-shape run runs on
    its shape; a file written before source.shape existed falls back to the run's shape."""
    from envs.config_util import ConfigError
    from envs.valve.config import SHAPES, ValveConfig
    config = ValveConfig.from_dict(manifest["source"]["config"]["env"])
    if shape is None:
        shape = manifest["source"].get("shape")
        if shape is None and config.shape not in SHAPES:
            raise ConfigError(f"shape: the file records no source.shape (it was exported before files did) and "
                              f"its run's shape is {config.shape!r}; pass --shape, one of {', '.join(SHAPES)}")
    changes = {k: v for k, v in (("shape", shape), ("case", case), ("deviation", deviation)) if v is not None}
    changes.update(env_overrides or {})
    return config.replace(**changes) if changes else config


def run_episode(controller: deploy.Controller, env, iterations: int, seed: int, tolerance_deg: float) -> dict:
    """One episode from reset: controller.step -> env.step for `iterations` control steps."""
    observation = env.reset(seed)
    controller.reset(seed=seed)
    latency = np.empty(iterations)
    error_deg = np.empty(iterations)
    last_outside = 0
    for t in range(iterations):
        start = time.perf_counter()
        command = controller.step(observation)
        latency[t] = time.perf_counter() - start
        observation = env.step(command)
        error_deg[t] = abs(env.angle_error_deg)
        if error_deg[t] > tolerance_deg:
            last_outside = t + 1  # as rollout: the network's iteration count after this step
    return {"final_error_deg": float(error_deg[-1]), "converged": bool(error_deg[-1] <= tolerance_deg),
            "iterations_to_convergence": last_outside + 1 if error_deg[-1] <= tolerance_deg else -1,
            "failed": bool(env.failed), "resets_total": controller.network.resets_total,
            "released_at": controller.released_at,
            "latency_s": latency, "error_trace_deg": error_deg}


def deploy_check(path: str, shape: Optional[str] = None, case: Optional[str] = None,
                 deviation: Optional[float] = None, episodes: int = 3, iterations: int = 2000,
                 seed: int = 0, tolerance_deg: Optional[float] = None, env_overrides: Optional[dict] = None) -> dict:
    """Runs `episodes` native-MuJoCo episodes of the controller file at `path`; returns a summary.
    env_overrides: dotted ValveConfig fields (valve motion, sensor noise, filter) of the native env."""
    from envs.valve.native import NativeValve
    controller = deploy.Controller.load(path, seed=seed)
    config = env_config(controller.manifest, shape, case, deviation, env_overrides)
    tolerance = tolerance_deg if tolerance_deg is not None else controller.manifest["source"]["config"]["tolerance_deg"]
    if config.arm_speed_limit_rad_s > 0:    # the robot's speed limit, as the JAX path deploys under it
        controller.deploy_under(config.arm_action_limit)
    env = NativeValve(config)
    runs = [run_episode(controller, env, iterations, seed + k, tolerance) for k in range(episodes)]
    final = np.array([r["final_error_deg"] for r in runs])
    converged = np.array([r["converged"] for r in runs])
    summary = metrics.summarize(final, converged, np.array([r["iterations_to_convergence"] for r in runs]),
                                config.target_deg, np.array([r["failed"] for r in runs]))
    summary.update({
        "artifact": path, "shape": config.shape, "case": config.case,
        "deviation": config.deviation, "disturbance": dataclasses.asdict(config.disturbance),
        "filter": dataclasses.asdict(config.filter), "redraws": controller.network.redraws, "episodes": episodes, "iterations": iterations, "seed": seed,
        "tolerance_deg": tolerance, "simulator": "native MuJoCo (mj_step), NumPy controller",
        "per_episode_final_error_deg": final.tolist(),
        "per_episode_resets": [r["resets_total"] for r in runs],
        "per_episode_released_at": [r["released_at"] for r in runs],
        "controller_latency_us": latency_stats_us(np.concatenate([r["latency_s"] for r in runs])),
        "paper_table8_ms": PAPER_TABLE8_MS,
        "physics_step_us": latency_stats_us(np.asarray(env.physics_step_s)),
        "physics_steps_per_control_step": config.scene.n_substeps,
    })
    return summary
