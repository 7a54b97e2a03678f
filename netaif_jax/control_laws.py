"""Task control laws: the only task knowledge NetAIF gets (paper 2.1).

A control law maps the observed env state to a prediction error, desired minus current,
with one component per action channel: the six arm joints and the gripper. Task-space
sub-goals (put the grip site on the handle, keep the tool axis down the valve axis, turn
by the remaining angle) become joint-space errors through a damped least-squares step of
the grip-site Jacobian. Laws read only *observed* quantities (noisy under sensor noise)
plus the robot's own joint state, and the goal: exactly what every other method gets.

The same error vector drives the PD baseline, and the RL agents observe the same goal
(target angle and angle error are in the observation), so comparisons stay fair.
"""

from __future__ import annotations

from typing import Tuple

import dataclasses

import jax
import jax.numpy as jnp
from flax import struct

from netaif_jax.config import ControlLawConfig

PHASES = ("reach", "descend", "grasp", "turn")  # sub-goals of the full task, in order


@struct.dataclass
class LawGains:
    """ControlLawConfig's numbers as float32 arrays, so runs carry them and sweeps vmap them.

    The laws below read gains by attribute name, so they take a ControlLawConfig (Python
    floats, e.g. the PD baseline) or a LawGains (arrays: [] for one env, [B] batched).
    """

    angle_gain: jax.Array
    position_gain: jax.Array
    damping: jax.Array
    gripper_gain: jax.Array
    approach_height_m: jax.Array
    reach_tolerance_m: jax.Array
    align_tolerance_deg: jax.Array
    regrasp_distance_m: jax.Array
    max_angle_error_rad: jax.Array
    grasp_position_trust: jax.Array
    grasp_axis_trust: jax.Array

    @classmethod
    def of(cls, config: ControlLawConfig, batch: int | None = None) -> "LawGains":
        """Gains of `config`: scalars, or broadcast to [batch]."""
        shape = () if batch is None else (batch,)
        return cls(**{f.name: jnp.full(shape, getattr(config, f.name), jnp.float32)
                      for f in dataclasses.fields(ControlLawConfig)})


def _ik_step(env, model, env_state, position_error_m, rotation_error_rad, law: ControlLawConfig):
    """Joint-space change [6] that reduces a task-space error (damped least squares)."""
    jacobian = env.grip_jacobian(model, env_state.pipeline_state)
    task_error = jnp.concatenate([law.position_gain * position_error_m, rotation_error_rad])
    gram = jacobian @ jacobian.T + law.damping ** 2 * jnp.eye(6)
    return jacobian.T @ spd_solve(gram, task_error)


def spd_solve(matrix: jax.Array, rhs: jax.Array) -> jax.Array:
    """x [n] with matrix @ x = rhs, for a small symmetric positive-definite matrix [n, n].

    A Cholesky factorization unrolled at trace time into scalar arithmetic. Why not
    jnp.linalg.solve: vmapped over thousands of envs it becomes a batched LU library call
    on the GPU (cuSolver/cuBLAS getrf), which XLA cannot fuse with the rest of the step;
    these n(n+1)/2 multiply-adds fuse into the surrounding kernel. The damping term keeps
    the damped Gram matrix positive definite, so no pivoting is needed.
    """
    n = matrix.shape[-1]
    lower = [[None] * n for _ in range(n)]
    for j in range(n):
        diagonal = matrix[j, j] - sum(lower[j][k] * lower[j][k] for k in range(j))
        lower[j][j] = jnp.sqrt(diagonal)
        for i in range(j + 1, n):
            lower[i][j] = (matrix[i, j] - sum(lower[i][k] * lower[j][k] for k in range(j))) / lower[j][j]
    forward = [None] * n  # L y = rhs
    for i in range(n):
        forward[i] = (rhs[i] - sum(lower[i][k] * forward[k] for k in range(i))) / lower[i][i]
    solution = [None] * n  # L^T x = y
    for i in reversed(range(n)):
        solution[i] = (forward[i] - sum(lower[k][i] * solution[k] for k in range(i + 1, n))) / lower[i][i]
    return jnp.stack(solution)


def _alignment(info, valve_axis=None) -> jax.Array:
    """Rotation vector [3] taking the tool axis onto the valve axis (pointing in): the observed
    one, or `valve_axis` [3] where given (held_pose's)."""
    tool_axis = info["grip_mat"][:, 2]
    return jnp.cross(tool_axis, -(info["observed_valve_axis"] if valve_axis is None else valve_axis))


def held_pose(info, law: ControlLawConfig, holding) -> Tuple[jax.Array, jax.Array]:
    """(handle position m [3], unit valve axis [3]) the law aims at: the observed pose, blended
    toward the arm's own grip site and tool axis by grasp_position_trust / grasp_axis_trust
    where `holding` (a bool []). With a trust of 0 these are exactly the observed values."""
    observed_pos, observed_axis = info["observed_handle_pos_m"], info["observed_valve_axis"]
    w_pos = jnp.where(holding, law.grasp_position_trust, 0.0)
    w_axis = jnp.where(holding, law.grasp_axis_trust, 0.0)
    blended_pos = (1.0 - w_pos) * observed_pos + w_pos * info["grip_pos_m"]
    tool_in = -info["grip_mat"][:, 2]          # the tool axis, pointing as the valve axis does when aligned
    blended_axis = (1.0 - w_axis) * observed_axis + w_axis * tool_in
    blended_axis = blended_axis / jnp.maximum(jnp.linalg.norm(blended_axis), 1e-9)
    return jnp.where(w_pos > 0, blended_pos, observed_pos), jnp.where(w_axis > 0, blended_axis, observed_axis)


def _gripper_error(env, env_state, target_opening_m: float, law: ControlLawConfig) -> jax.Array:
    ctrl = env_state.pipeline_state.ctrl[env.index["finger_actuators"]].mean()
    return law.gripper_gain * (target_opening_m - ctrl)


def governed_angle_error(info, law: ControlLawConfig) -> jax.Array:
    """target - observed angle (rad), clipped to +-max_angle_error_rad where that is > 0."""
    angle_error = info["target_angle_rad"] - info["observed_valve_angle_rad"]
    limit = law.max_angle_error_rad
    return jnp.where(limit > 0, jnp.clip(angle_error, -limit, limit), angle_error)


def init_law_state() -> jax.Array:
    """Law state of one env: the sub-goal index (int32); `turn` stays in its last phase."""
    return jnp.zeros((), jnp.int32)


def turn_error(env, model, env_state, law: ControlLawConfig) -> jax.Array:
    """Turn task: [dq_1..dq_6, gripper] that holds the grasp aligned and turns by the angle error."""
    info = env_state.info
    handle_pos, valve_axis = held_pose(info, law, jnp.asarray(True))   # the turn task holds from the start
    twist = law.angle_gain * governed_angle_error(info, law) * valve_axis
    position_error = handle_pos - info["grip_pos_m"]
    dq = _ik_step(env, model, env_state, position_error, _alignment(info, valve_axis) + twist, law)
    return jnp.concatenate([dq, _gripper_error(env, env_state, 0.0, law)[None]])


def full_error(env, model, env_state, phase: jax.Array, law: ControlLawConfig) -> Tuple[jax.Array, jax.Array]:
    """Full task: reach above the handle, descend, grasp, then turn. Returns (error [7], phase)."""
    info = env_state.info
    s = env.config.scene
    axis = info["observed_valve_axis"]
    above = info["observed_handle_pos_m"] + law.approach_height_m * axis
    to_above = above - info["grip_pos_m"]
    to_handle = info["observed_handle_pos_m"] - info["grip_pos_m"]
    misalignment_deg = jnp.degrees(jnp.linalg.norm(_alignment(info)))
    opening = info["finger_qpos_m"].mean()
    # Each sub-goal hands over once its condition holds; a grasp lost after closing (the grip
    # too far from the handle) starts again from the first, so a slip is recoverable.
    reached = (jnp.linalg.norm(to_above) < law.reach_tolerance_m) & (misalignment_deg < law.align_tolerance_deg)
    descended = jnp.linalg.norm(to_handle) < law.reach_tolerance_m
    closed = opening < s.handle_half_width_m + 0.002
    lost = (phase >= 2) & (law.regrasp_distance_m > 0) & (jnp.linalg.norm(to_handle) > law.regrasp_distance_m)
    phase = jnp.where(lost, 0, phase)
    phase = jnp.where((phase == 0) & reached, 1, phase)
    phase = jnp.where((phase == 1) & descended, 2, phase)
    phase = jnp.where((phase == 2) & closed, 3, phase)

    turning = phase == 3
    held_pos, held_axis = held_pose(info, law, turning)   # the observed pose unless turning with trust
    to_handle = jnp.where(turning, held_pos - info["grip_pos_m"], to_handle)
    axis = jnp.where(turning, held_axis, axis)
    position_error = jnp.where(phase == 0, to_above, to_handle)
    angle_error = governed_angle_error(info, law)
    rotation = _alignment(info, axis) + jnp.where(turning, law.angle_gain * angle_error, 0.0) * axis
    dq = _ik_step(env, model, env_state, position_error, rotation, law)
    grip_target = jnp.where(phase >= 2, 0.0, s.finger_open_m)
    gripper = _gripper_error(env, env_state, grip_target, law)
    return jnp.concatenate([dq, gripper[None]]), phase


def error(env, model, env_state, law_state: jax.Array, law: ControlLawConfig):
    """Prediction error [7] and new law state for the env's task."""
    if env.config.task == "turn":
        return turn_error(env, model, env_state, law), jnp.full_like(law_state, len(PHASES) - 1)
    return full_error(env, model, env_state, law_state, law)
