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

The workspace: the env's circles pass through the start pose (envs/valve/perturbation.py), so a
circle of amplitude A moves the valve up to 2A from it (5 cm -> 10 cm; a 20 deg tilt circle ->
40 deg of tilt). For valve offsets and tilts in 8 directions each, the script solves the grasp
pose's inverse kinematics (damped least squares inside the joint ranges, as scene.grasp_qpos
does) and reports the largest offset and tilt the arm reaches in every direction (grip within
1 mm and 1 deg of the handle's grasp pose).

    python scripts/experiment3/motion_limits.py [--out docs/robustness/motion_limits.json]
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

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


def grasp_residual(model, data, index, start_qpos, offset_m, tilt_rad) -> float:
    """max(position error / 1 mm, axis error / 1 deg) of the best grasp pose inside the joint
    ranges, with the valve base moved by offset_m [3] and tilted by the rotation vector
    (tilt_x, tilt_y, 0) rad. <= 1 means the arm can hold the handle there."""
    import mujoco
    from envs.valve import scene
    low, high = np.array(scene.JOINT_RANGES).T
    mocap = index["valve_base_mocap"]
    mujoco.mj_resetData(model, data)
    data.mocap_pos[mocap] = model.body_pos[model.body_mocapid.tolist().index(mocap)] + offset_m
    angle = float(np.linalg.norm(tilt_rad))
    axis = np.array([tilt_rad[0], tilt_rad[1], 0.0]) / max(angle, 1e-12)
    data.mocap_quat[mocap] = np.concatenate([[math.cos(angle / 2)], math.sin(angle / 2) * axis])
    data.qpos[index["arm_qpos"]] = start_qpos
    jac_pos, jac_rot = np.zeros((3, model.nv)), np.zeros((3, model.nv))
    dofs = index["arm_qvel"]
    for _ in range(400):
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)
        target_pos = data.site_xpos[index["handle_site"]].copy()
        target_mat = data.xmat[index["valve_body"]].reshape(3, 3) @ np.diag([1.0, -1.0, -1.0])
        site_mat = data.site_xmat[index["grip_site"]].reshape(3, 3)
        pos_err = target_pos - data.site_xpos[index["grip_site"]]
        axis_err = np.cross(site_mat[:, 2], target_mat[:, 2])     # tool axis down the valve axis
        rot_err = 0.5 * sum(np.cross(site_mat[:, k], target_mat[:, k]) for k in range(3))
        mujoco.mj_jacSite(model, data, jac_pos, jac_rot, index["grip_site"])
        jac = np.vstack([jac_pos[:, dofs], jac_rot[:, dofs]])
        err = np.concatenate([pos_err, rot_err])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
        q = data.qpos[index["arm_qpos"]] + dq * min(1.0, 0.2 / (np.abs(dq).max() + 1e-12))
        data.qpos[index["arm_qpos"]] = np.clip(q, low, high)
    axis_deg = math.degrees(math.asin(min(1.0, float(np.linalg.norm(axis_err)))))
    return max(float(np.linalg.norm(pos_err)) / 1e-3, axis_deg / 1.0)


def workspace_limits(config) -> dict:
    """Largest valve offset (m, horizontal) and tilt (deg) the grasp reaches in all 8 directions."""
    import mujoco
    from envs.valve import scene
    model = scene.build_model(config, native=True)
    data = mujoco.MjData(model)
    index = scene.ids(model)
    start = scene.grasp_qpos(config)
    directions = [(math.cos(a), math.sin(a)) for a in np.arange(8) * math.pi / 4]
    offsets = np.round(np.arange(0.0, 0.301, 0.01), 3)
    tilts = np.arange(0.0, 90.1, 2.5)

    def largest(levels, pose):
        reached = 0.0
        for level in levels:
            if max(grasp_residual(model, data, index, start, *pose(level, d)) for d in directions) > 1.0:
                break
            reached = float(level)
        return reached
    offset = largest(offsets, lambda r, d: (np.array([r * d[0], r * d[1], 0.0]), np.zeros(2)))
    tilt = largest(tilts, lambda t, d: (np.zeros(3), math.radians(t) * np.array(d)))
    return {"largest_offset_m": offset, "largest_tilt_deg": tilt, "directions": len(directions)}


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
    workspace = workspace_limits(config)
    result = {"joint_speed_cap_rad_s": joint_speed, "circle_frequency_hz": frequency_hz,
              "paper_levels": PAPER_LEVELS, "shapes": shapes, "workspace": workspace,
              "workspace_max_trackable": {"location_circle_m": workspace["largest_offset_m"] / 2,
                                          "orientation_circle_deg": workspace["largest_tilt_deg"] / 2}}
    os.makedirs(os.path.dirname(args.out) or ".", exist_ok=True)
    with open(args.out, "w") as f:
        json.dump(result, f, indent=1)
    print(f"joint target speed cap: {joint_speed:.2f} rad/s per joint (action_scale_rad / ctrl_dt_s)")
    print("| row | paper's level | largest level the arm can track (square / triangle / circle) |")
    print("| --- | ---: | --- |")
    for key, level in PAPER_LEVELS.items():
        values = " / ".join(f"{shapes[s]['max_trackable'][key]:.3g}" for s in SHAPES)
        print(f"| {key} | {level:g} | {values} |")
    print(f"workspace: the grasp reaches every direction up to {workspace['largest_offset_m']:.2f} m of valve "
          f"offset and {workspace['largest_tilt_deg']:.1f} deg of tilt; the env's circles reach 2 x their "
          f"amplitude, so circles up to {workspace['largest_offset_m'] / 2:.3f} m and "
          f"{workspace['largest_tilt_deg'] / 2:.1f} deg stay inside it")
    return 0


if __name__ == "__main__":
    sys.exit(main())
