"""The arm's speed limit against the paper's valve-motion rows (Tables 5-6): how fast the grip
can follow a moving valve at all, whatever the control law.

Every method commands joint-target deltas of at most `action_scale_rad` per control step, so no
arm joint's target moves faster than action_scale_rad / ctrl_dt_s (0.5 rad/s by default). At
the grasp pose of each shape, this script takes the grip site's Jacobian J [6, 6] and finds
the speed the grip can reach in its *worst* direction, holding the other five coordinates still:
- linear: min over unit u of 0.5 / max_i |(J^-1 [u; 0])_i|  (m/s), for the location rows;
- angular about a horizontal axis w through the grip (the valve axis tilting): the same with
  [0; w]  (rad/s), for the orientation rows.
It then turns those into the largest level of each motion row the arm can track even in
principle (a circle at 0.1 Hz needs 2 pi f A of speed; a random walk moves at its speed in a
fresh direction each step). A lower bound on what any law loses, not a prediction of it: the
position servo's own lag and the grasp's compliance come on top.

    python scripts/motion_limits.py [--out docs/robustness/motion_limits.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

PAPER_LEVELS = {"location_circle_m": 0.05, "orientation_circle_deg": 20.0, "location_walk_m_s": 0.2,
                "orientation_walk_deg_s": 20.0}


def worst_direction_speed(jacobian: np.ndarray, joint_speed_rad_s: float, rows: slice, n_directions: int = 4000,
                          horizontal: bool = False) -> float:
    """Smallest, over unit directions of the task rows `rows` (0:3 linear, 3:6 angular), of the
    largest speed the joint speed cap allows with the other task coordinates held still."""
    rng = np.random.default_rng(0)
    directions = rng.normal(size=(n_directions, 3))
    if horizontal:
        directions[:, 2] = 0.0
    directions /= np.linalg.norm(directions, axis=1, keepdims=True)
    task = np.zeros((n_directions, 6))
    task[:, rows] = directions
    joint = np.linalg.solve(jacobian, task.T).T                 # [n, 6] joint rates per unit task speed
    return float((joint_speed_rad_s / np.abs(joint).max(axis=1)).min())


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", default=os.path.join("docs", "robustness", "motion_limits.json"))
    args = parser.parse_args()
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import envs
    from envs.valve.config import SHAPES, ValveConfig
    config = ValveConfig(backend="mjx")
    joint_speed = config.action_scale_rad / config.scene.ctrl_dt_s
    frequency_hz = config.disturbance.circle_frequency_hz
    shapes = {}
    for shape in SHAPES:
        env = envs.make("valve", config.replace(shape=shape))
        state = jax.jit(env.reset)(jax.random.PRNGKey(0))
        jacobian = np.asarray(env.grip_jacobian(env.sys, state.pipeline_state), np.float64)
        linear = worst_direction_speed(jacobian, joint_speed, slice(0, 3))
        angular = worst_direction_speed(jacobian, joint_speed, slice(3, 6), horizontal=True)
        shapes[shape] = {
            "worst_linear_speed_m_s": linear, "worst_tilt_speed_deg_s": math.degrees(angular),
            "max_trackable": {
                "location_circle_m": linear / (2 * math.pi * frequency_hz),
                "orientation_circle_deg": math.degrees(angular) / (2 * math.pi * frequency_hz),
                "location_walk_m_s": linear, "orientation_walk_deg_s": math.degrees(angular)}}
    result = {"joint_speed_cap_rad_s": joint_speed, "circle_frequency_hz": frequency_hz,
              "paper_levels": PAPER_LEVELS, "shapes": shapes}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"joint target speed cap: {joint_speed:.2f} rad/s per joint (action_scale_rad / ctrl_dt_s)")
    print("| row | paper's level | largest level the arm can track (square / triangle / circle) |")
    print("| --- | ---: | --- |")
    for key, level in PAPER_LEVELS.items():
        values = " / ".join(f"{shapes[s]['max_trackable'][key]:.3g}" for s in SHAPES)
        print(f"| {key} | {level:g} | {values} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
