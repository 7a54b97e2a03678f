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
    held_position_time_s: jax.Array
    held_position_deadband_m: jax.Array
    held_angle_time_s: jax.Array
    lead_time_s: jax.Array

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


@struct.dataclass
class LawState:
    """What a control law carries between steps, for one env (shapes without a batch axis).

    The held-grasp estimates are zero and unused unless held_position_time_s /
    held_angle_time_s are on (control_laws.held_estimate).
    """

    phase: jax.Array              # int32 []: index into PHASES; `turn` stays in its last phase
    held_steps: jax.Array         # int32 []: control steps since the grasp last began to hold
    handle_offset_m: jax.Array    # [3]: estimate of observed handle position - grip site, while held
    angle_offset_rad: jax.Array   # []: estimate of observed valve angle - tool twist, while held
    steps: jax.Array              # int32 []: control steps since reset
    previous_pos_m: jax.Array     # [3]: last step's observed handle position (lead_time_s)
    previous_axis: jax.Array      # [3]: last step's observed valve axis
    pos_rate_m_s: jax.Array       # [3]: smoothed rate of the observed handle position
    axis_rate_per_s: jax.Array    # [3]: smoothed rate of the observed valve axis


def init_law_state(batch: int | None = None) -> LawState:
    """Law state at reset: the first sub-goal, no grasp history. [] leaves, or [batch, ...]."""
    lead = () if batch is None else (batch,)
    vector = jnp.zeros(lead + (3,), jnp.float32)
    return LawState(phase=jnp.zeros(lead, jnp.int32), held_steps=jnp.zeros(lead, jnp.int32),
                    handle_offset_m=vector, angle_offset_rad=jnp.zeros(lead, jnp.float32),
                    steps=jnp.zeros(lead, jnp.int32), previous_pos_m=vector, previous_axis=vector,
                    pos_rate_m_s=vector, axis_rate_per_s=vector)


# The rate the lead extrapolates with is the observed pose's finite difference, smoothed over
# this time constant: long enough to average a step's rounding, short next to the paper's
# 10 s valve circle.
LEAD_RATE_TIME_S = 0.05


def led_pose(info, law: ControlLawConfig, state: LawState, ctrl_dt_s: float):
    """Feed-forward for a moving valve (control_law.lead_time_s = T; 0: off, the observed pose).

    A law that only corrects the error it sees lags a moving handle by (speed / loop gain), and
    a held grasp pulled by that lag slips off. With T > 0 the law aims at where the handle will
    be T seconds on: observed pose + T x its rate (the observed pose's finite difference,
    smoothed over LEAD_RATE_TIME_S; the first step has no rate). The axis is extrapolated the
    same way and renormalized. Returns (handle_pos_m [3], valve_axis [3], new LawState).
    """
    pos, axis = info["observed_handle_pos_m"], info["observed_valve_axis"]
    started = state.steps > 0
    gain = _smoothing_gain(ctrl_dt_s, LEAD_RATE_TIME_S)
    pos_rate = jnp.where(started, state.pos_rate_m_s + gain * ((pos - state.previous_pos_m) / ctrl_dt_s
                                                               - state.pos_rate_m_s), 0.0)
    axis_rate = jnp.where(started, state.axis_rate_per_s + gain * ((axis - state.previous_axis) / ctrl_dt_s
                                                                   - state.axis_rate_per_s), 0.0)
    on = law.lead_time_s > 0
    led_pos = jnp.where(on, pos + law.lead_time_s * pos_rate, pos)
    led_axis = axis + law.lead_time_s * axis_rate
    led_axis = jnp.where(on, led_axis / jnp.maximum(jnp.linalg.norm(led_axis), 1e-9), axis)
    state = state.replace(steps=state.steps + 1, previous_pos_m=pos, previous_axis=axis,
                          pos_rate_m_s=pos_rate, axis_rate_per_s=axis_rate)
    return led_pos, led_axis, state


def _smoothing_gain(ctrl_dt_s: float, time_s) -> jax.Array:
    """Per-step gain 1 - exp(-dt / tau) of exponential smoothing with time constant tau (s)."""
    return -jnp.expm1(-ctrl_dt_s / jnp.maximum(time_s, 1e-9))


def _wrap(angle_rad: jax.Array) -> jax.Array:
    """angle_rad into [-pi, pi)."""
    return (angle_rad + jnp.pi) % (2 * jnp.pi) - jnp.pi


def tool_twist_rad(grip_mat: jax.Array, valve_axis: jax.Array) -> jax.Array:
    """The tool's rotation (rad, []) about `valve_axis` [3] (unit, pointing out of the valve):
    the angle from the world x axis to the tool's x axis (grip_mat [3, 3]'s first column), both
    projected onto the plane across the axis. It turns with the valve while the grasp holds."""
    def across(v):
        return v - jnp.dot(v, valve_axis) * valve_axis
    reference, tool_x = across(jnp.array([1.0, 0.0, 0.0])), across(grip_mat[:, 0])
    return jnp.arctan2(jnp.dot(valve_axis, jnp.cross(reference, tool_x)), jnp.dot(reference, tool_x))


def held_estimate(info, law: ControlLawConfig, state: LawState, holding, valve_axis, ctrl_dt_s: float):
    """The handle position and valve angle the law uses while the grasp holds.

    Held, the handle moves with the grip, so the sensor's job is only to tell the *offset*
    between them, which is constant until the grasp slips: averaging that offset removes the
    sensor's noise without the lag of filtering the moving pose itself. With
    held_position_time_s = tau > 0, the law aims the grip at grip site + an exponentially
    smoothed offset (time constant tau, starting from 0: a fresh grasp is at the handle), less
    held_position_deadband_m (an offset inside it is not corrected). With held_angle_time_s =
    tau > 0, the observed valve angle is replaced by the tool's twist about the valve axis + a
    smoothed offset (a running mean from the grasp's first step, then exponential with time
    constant tau). Both off (0, the default): the observed values,
    the same floats as before. Returns (handle_pos_m [3], valve_angle_rad [], new LawState).
    """
    observed_pos, observed_angle = info["observed_handle_pos_m"], info["observed_valve_angle_rad"]
    steps = jnp.where(holding, state.held_steps + 1, 0)

    def rate(time_s):
        return _smoothing_gain(ctrl_dt_s, time_s)

    pos_on = holding & (law.held_position_time_s > 0)
    offset = state.handle_offset_m + rate(law.held_position_time_s) * (observed_pos - info["grip_pos_m"]
                                                                        - state.handle_offset_m)
    offset = jnp.where(pos_on, offset, 0.0)
    angle_on = holding & (law.held_angle_time_s > 0)
    twist = tool_twist_rad(info["grip_mat"], valve_axis)
    gain = jnp.maximum(1.0 / steps.astype(jnp.float32).clip(1.0), rate(law.held_angle_time_s))
    angle_offset = state.angle_offset_rad + gain * _wrap(observed_angle - twist - state.angle_offset_rad)
    angle_offset = jnp.where(angle_on, _wrap(angle_offset), 0.0)
    # A deadband on the smoothed offset (held_position_deadband_m; 0: none): inside it the grip
    # counts as on the handle (no position error at all, as with full trust), beyond it only the
    # excess is corrected, so a slow slip is stopped there while noise inside it is ignored.
    size = jnp.linalg.norm(offset)
    shrink = jnp.where(law.held_position_deadband_m > 0,
                       jnp.maximum(size - law.held_position_deadband_m, 0.0) / jnp.maximum(size, 1e-12), 1.0)
    handle_pos = jnp.where(pos_on, info["grip_pos_m"] + shrink * offset, observed_pos)
    # The branch of twist + offset nearest the observed angle: the valve may turn past +-pi.
    angle = jnp.where(angle_on, observed_angle + _wrap(twist + angle_offset - observed_angle), observed_angle)
    return handle_pos, angle, state.replace(held_steps=steps, handle_offset_m=offset, angle_offset_rad=angle_offset)


def _with_lead(info, law: ControlLawConfig, state: LawState, ctrl_dt_s: float) -> dict:
    """A copy of `info` whose observed handle position and valve axis are led_pose's (the same
    arrays with the lead off), with the new LawState under "_law_state"."""
    pos, axis, state = led_pose(info, law, state, ctrl_dt_s)
    return {**info, "observed_handle_pos_m": pos, "observed_valve_axis": axis, "_law_state": state}


def _gripper_error(env, env_state, target_opening_m: float, law: ControlLawConfig) -> jax.Array:
    ctrl = env_state.pipeline_state.ctrl[env.index["finger_actuators"]].mean()
    return law.gripper_gain * (target_opening_m - ctrl)


def governed_angle_error(info, law: ControlLawConfig, valve_angle_rad=None) -> jax.Array:
    """target - observed angle (rad; or `valve_angle_rad` where given, held_estimate's),
    clipped to +-max_angle_error_rad where that is > 0."""
    angle = info["observed_valve_angle_rad"] if valve_angle_rad is None else valve_angle_rad
    angle_error = info["target_angle_rad"] - angle
    limit = law.max_angle_error_rad
    return jnp.where(limit > 0, jnp.clip(angle_error, -limit, limit), angle_error)


def turn_error(env, model, env_state, state: LawState, law: ControlLawConfig) -> Tuple[jax.Array, LawState]:
    """Turn task: [dq_1..dq_6, gripper] that holds the grasp aligned and turns by the angle
    error, and the new LawState."""
    info = _with_lead(env_state.info, law, state, env.config.scene.ctrl_dt_s)
    state = info.pop("_law_state")
    holding = jnp.asarray(True)   # the turn task holds from the start
    handle_pos, valve_axis = held_pose(info, law, holding)
    handle_pos_est, angle, state = held_estimate(info, law, state, holding, valve_axis, env.config.scene.ctrl_dt_s)
    handle_pos = jnp.where(law.held_position_time_s > 0, handle_pos_est, handle_pos)
    twist = law.angle_gain * governed_angle_error(info, law, angle) * valve_axis
    position_error = handle_pos - info["grip_pos_m"]
    dq = _ik_step(env, model, env_state, position_error, _alignment(info, valve_axis) + twist, law)
    error = jnp.concatenate([dq, _gripper_error(env, env_state, 0.0, law)[None]])
    return error, state.replace(phase=jnp.full_like(state.phase, len(PHASES) - 1))


def full_error(env, model, env_state, state: LawState, law: ControlLawConfig) -> Tuple[jax.Array, LawState]:
    """Full task: reach above the handle, descend, grasp, then turn. Returns (error [7], LawState)."""
    info = _with_lead(env_state.info, law, state, env.config.scene.ctrl_dt_s)
    state = info.pop("_law_state")
    phase = state.phase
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
    held_pos_est, angle, state = held_estimate(info, law, state, turning, held_axis, s.ctrl_dt_s)
    held_pos = jnp.where(law.held_position_time_s > 0, held_pos_est, held_pos)
    to_handle = jnp.where(turning, held_pos - info["grip_pos_m"], to_handle)
    axis = jnp.where(turning, held_axis, axis)
    position_error = jnp.where(phase == 0, to_above, to_handle)
    angle_error = governed_angle_error(info, law, angle)
    rotation = _alignment(info, axis) + jnp.where(turning, law.angle_gain * angle_error, 0.0) * axis
    dq = _ik_step(env, model, env_state, position_error, rotation, law)
    grip_target = jnp.where(phase >= 2, 0.0, s.finger_open_m)
    gripper = _gripper_error(env, env_state, grip_target, law)
    return jnp.concatenate([dq, gripper[None]]), state.replace(phase=phase)


def error(env, model, env_state, law_state: LawState, law: ControlLawConfig):
    """Prediction error [7] and new LawState for the env's task."""
    if env.config.task == "turn":
        return turn_error(env, model, env_state, law_state, law)
    return full_error(env, model, env_state, law_state, law)


# ----- letting go of a valve out of reach (init.release_distance_m, round 14) -----------------
def observed_grip_distance_m(info) -> jax.Array:
    """[] m: how far the observed handle is from the arm's own grip site, as the law sees it
    (the observation's observed_handle_pos_m, noisy and filtered as the run's sensors make it)."""
    return jnp.linalg.norm(info["observed_handle_pos_m"] - info["grip_pos_m"], axis=-1)


def release_distance_m(info, grasp_position_trust, reads: str) -> jax.Array:
    """[] m, the distance a release reads: the observed one ("observed"), or the law's ("law"):
    held_pose's handle estimate blends the observed handle with the grip site by the grasp's
    position trust, so its distance from the grip is (1 - trust) x the observed one."""
    distance = observed_grip_distance_m(info)
    return distance if reads == "observed" else (1.0 - grasp_position_trust) * distance


def release_count(far_steps: jax.Array, distance_m: jax.Array, holding: jax.Array, distance_limit_m,
                  after_steps) -> jax.Array:
    """Control steps in a row the observed grip has been farther than distance_limit_m from the
    handle while the law holds the grasp [B] int32. Once it reaches after_steps the start has let
    go (released) and the count stays: a release lasts the episode. deploy.Controller.step is
    the NumPy twin."""
    released = far_steps >= after_steps
    far = holding & (distance_m > distance_limit_m)
    return jnp.where(released, far_steps, jnp.where(far, far_steps + 1, 0)).astype(jnp.int32)
