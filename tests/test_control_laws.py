"""The control law's held-grasp estimate (control_laws.held_estimate, tool_twist_rad)."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from netaif_jax import control_laws
from netaif_jax.config import ControlLawConfig

DT_S = 0.01


def _rotation_z(angle_rad: float) -> np.ndarray:
    c, s = math.cos(angle_rad), math.sin(angle_rad)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _info(observed_pos, grip_pos, observed_angle, tool_angle):
    """The four info fields held_estimate reads, for a tool pointing down a vertical valve axis."""
    grip_mat = _rotation_z(tool_angle) @ np.diag([1.0, -1.0, -1.0])   # tool z down, x at tool_angle
    return {"observed_handle_pos_m": jnp.asarray(observed_pos, jnp.float32),
            "grip_pos_m": jnp.asarray(grip_pos, jnp.float32),
            "observed_valve_angle_rad": jnp.asarray(observed_angle, jnp.float32),
            "grip_mat": jnp.asarray(grip_mat, jnp.float32)}


AXIS = jnp.array([0.0, 0.0, 1.0])


def test_tool_twist_is_the_tool_x_axis_angle_about_the_valve_axis():
    for angle in (-2.5, -0.3, 0.0, 0.7, 3.0):
        twist = control_laws.tool_twist_rad(_info([0, 0, 0], [0, 0, 0], 0.0, angle)["grip_mat"], AXIS)
        assert float(control_laws._wrap(twist - angle)) == pytest.approx(0.0, abs=1e-5)


def test_off_by_default_passes_the_observed_pose_through():
    info = _info([0.3, 0.01, 0.2], [0.29, 0.0, 0.2], 0.4, 1.0)
    pos, angle, state = control_laws.held_estimate(info, ControlLawConfig(), control_laws.init_law_state(),
                                                   jnp.asarray(True), AXIS, DT_S)
    np.testing.assert_array_equal(pos, info["observed_handle_pos_m"])
    assert float(angle) == float(info["observed_valve_angle_rad"])
    assert int(state.held_steps) == 1 and float(jnp.abs(state.handle_offset_m).max()) == 0.0


def test_estimate_averages_sensor_noise_away_and_follows_the_arm():
    """A held valve turning with the tool (true offset: angle = twist + 0.2 rad; handle 3 mm off
    the grip), seen through white noise of 2 cm and 0.2 rad: the estimate's error after 1,000
    steps is a small fraction of the noise, and its first step is the observation itself."""
    law = ControlLawConfig(held_position_time_s=2.0, held_angle_time_s=2.0)
    step = jax.jit(lambda info, state: control_laws.held_estimate(info, law, state, jnp.asarray(True), AXIS, DT_S))
    rng = np.random.default_rng(0)
    state = control_laws.init_law_state()
    pos_err, angle_err = [], []
    for t in range(1000):
        tool = 0.002 * t                                  # the arm turns the valve, ~1.1 deg/s
        grip = np.array([0.3 + 1e-5 * t, 0.0, 0.2])       # and moves a little
        true_pos, true_angle = grip + np.array([0.003, 0.0, 0.0]), tool + 0.2
        info = _info(true_pos + rng.normal(0, 0.02, 3), grip, true_angle + rng.normal(0, 0.2), tool)
        pos, angle, state = step(info, state)
        if t == 0:
            assert float(angle) == pytest.approx(float(info["observed_valve_angle_rad"]), abs=1e-5)
        pos_err.append(np.linalg.norm(np.asarray(pos) - true_pos))
        angle_err.append(abs(float(angle) - true_angle))
    # Exponential smoothing over tau = 2 s at 10 ms divides white noise by sqrt(2 tau / dt) = 20.
    assert np.mean(pos_err[-200:]) < 0.004, np.mean(pos_err[-200:])        # noise: 2 cm per axis
    assert np.mean(angle_err[-200:]) < 0.02, np.mean(angle_err[-200:])     # noise: 0.2 rad


def test_a_lost_grasp_restarts_the_estimate():
    law = ControlLawConfig(held_position_time_s=2.0, held_angle_time_s=2.0)
    info = _info([0.31, 0.0, 0.2], [0.3, 0.0, 0.2], 0.5, 0.1)
    state = control_laws.init_law_state()
    for _ in range(5):
        _, _, state = control_laws.held_estimate(info, law, state, jnp.asarray(True), AXIS, DT_S)
    assert int(state.held_steps) == 5 and float(state.handle_offset_m[0]) > 0
    pos, angle, state = control_laws.held_estimate(info, law, state, jnp.asarray(False), AXIS, DT_S)
    assert int(state.held_steps) == 0 and float(jnp.abs(state.handle_offset_m).max()) == 0.0
    np.testing.assert_array_equal(pos, info["observed_handle_pos_m"])   # not holding: the sensor's
    assert float(angle) == float(info["observed_valve_angle_rad"])


def test_bad_time_constant_fails_naming_the_field():
    with pytest.raises(Exception, match="control_law.held_angle_time_s"):
        ControlLawConfig(held_angle_time_s=-1.0)


def test_lead_extrapolates_a_moving_handle_and_is_off_by_default():
    """A handle moving at 3 cm/s along x: after the rate settles (0.05 s smoothing), the led
    position is T = 0.2 s ahead of the observed one; with the lead off it is the observation."""
    def run(law):
        state = control_laws.init_law_state()
        for t in range(60):
            pos = np.array([0.3 + 0.03 * DT_S * t, 0.0, 0.2])
            info = {"observed_handle_pos_m": jnp.asarray(pos, jnp.float32),
                    "observed_valve_axis": jnp.asarray([0.0, 0.0, 1.0], jnp.float32)}
            led, axis, state = control_laws.led_pose(info, law, state, DT_S)
        return np.asarray(led), np.asarray(axis), pos
    led, axis, pos = run(ControlLawConfig(lead_time_s=0.2))
    np.testing.assert_allclose(led - pos, [0.2 * 0.03, 0.0, 0.0], atol=2e-4)
    np.testing.assert_allclose(axis, [0.0, 0.0, 1.0], atol=1e-6)   # a still axis is not extrapolated
    led_off, _, pos = run(ControlLawConfig())
    np.testing.assert_array_equal(led_off, pos.astype(np.float32))


def test_export_refuses_a_law_with_state_the_numpy_runtime_lacks():
    """deploy.py runs the lead and the held position (tests/test_deploy.py checks they act alike)
    but not the held-angle estimate: exporting a run with it fails before anything is written,
    naming the field (instead of a controller that acts differently from the run it came from)."""
    import types
    from netaif_jax import export
    from netaif_jax.config import RunConfig
    run = RunConfig().replace(**{"control_law.held_angle_time_s": 1.0})
    with pytest.raises(ValueError, match="control_law.held_angle_time_s"):
        export.controller_artifact(types.SimpleNamespace(run=run), None, None, 0, {})
