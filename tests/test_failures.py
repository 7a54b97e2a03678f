"""Failure classes (metrics.classify_failures): constructed cases, on numbers and on real env states.

The real-state cases reuse conftest's shared turn program: random actions fling the arm off
the handle ("grasp_lost"), zero actions hold it, and a NaN action freezes an env ("nan").
They are about the classes, not the physics, so they run on the native backend only (the
env's own tests run both backends).
"""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from netaif_jax import metrics
from conftest import NAN_ENV, block

F = metrics.FAILURE_CLASSES
native_only = pytest.mark.parametrize("turn_env", ["mujoco"], indirect=True)


def classify(final, converged=False, failed=False, lost_at=-1, max_error=None, window=np.inf, weak=None):
    one = lambda v: np.asarray([v])  # noqa: E731
    max_error = abs(final) if max_error is None else max_error
    return F[metrics.classify_failures(one(final), one(converged), one(failed), one(lost_at), one(max_error),
                                       one(window), underpowered=None if weak is None else one(weak))[0]]


def test_each_class_on_constructed_numbers():
    assert classify(0.1, converged=True) == "converged"
    assert classify(0.1, converged=True, lost_at=500) == "converged"  # inside tolerance is inside
    assert classify(10.0, lost_at=700) == "grasp_lost"
    assert classify(10.0, max_error=120.0) == "spun"
    assert classify(10.0, lost_at=700, max_error=120.0) == "grasp_lost"  # the grasp came off first
    assert classify(3.0, window=3.5) == "stalled"
    assert classify(3.0, window=8.0) == "still_converging"  # more than halved over the last tenth
    assert classify(3.0, failed=True, lost_at=10, max_error=200.0) == "nan"
    # An arm too weak to hold itself is the cause, whatever it then did; not if it converged.
    assert classify(45.0, window=45.0, weak=True) == "underpowered"
    assert classify(10.0, lost_at=700, weak=True) == "underpowered"
    assert classify(45.0, window=45.0, weak=False) == "stalled"
    assert classify(0.1, converged=True, weak=True) == "converged"
    assert classify(3.0, failed=True, weak=True) == "nan"
    # A 90 deg target starts 90 deg off: it has spun only 45 deg past its start.
    assert metrics.spun_threshold_deg(45.0) == 90.0 and metrics.spun_threshold_deg(90.0) == 135.0
    one = lambda v: np.asarray([v])  # noqa: E731
    assert F[metrics.classify_failures(one(10.0), one(False), one(False), one(-1), one(100.0), one(np.inf),
                                       target_deg=90.0)[0]] == "stalled"
    counts = metrics.failure_counts(np.array([0, 0, 1, 5]))
    assert counts["converged"] == 0.5 and counts["grasp_lost"] == 0.25 and counts["nan"] == 0.25
    assert sum(counts.values()) == 1.0


def test_progress_window_is_the_last_tenth():
    assert metrics.progress_window_start(2000) == 1800
    assert metrics.progress_window_start(5) == 4


def _outcome_of_trajectory(trajectory, failed, grasp_lost_m=0.02):
    """Feeds a real trajectory's grip distances (from its observations) through update_outcome."""
    from envs.valve.env import observation_slice
    obs = np.asarray(trajectory["obs"])                                 # [T, B, 45]
    grip = obs[..., observation_slice("grip_pos_m")]
    handle = obs[..., observation_slice("observed_handle_pos_m")]       # no sensor noise here: true
    distance = np.linalg.norm(grip - handle, axis=-1)                   # [T, B]
    angle = obs[..., observation_slice("observed_angle_error_rad")][..., 0]
    n = distance.shape[1]
    outcome = metrics.init_outcome(n, distance.shape[0] - 10)
    for t in range(distance.shape[0]):
        outcome = metrics.update_outcome(outcome, jnp.abs(jnp.degrees(angle[t])), distance[t],
                                         jnp.ones(n, bool), t + 1, grasp_lost_m)
    final = np.abs(np.degrees(angle[-1]))
    return outcome, metrics.classify_failures(final, final <= 0.5, failed, outcome.grasp_lost_at,
                                              outcome.max_error_deg, outcome.window_error_deg), distance


@native_only
def test_flung_arm_is_grasp_lost_and_a_held_one_is_not(hold_run):
    actions, (state0, final, trajectory) = hold_run
    outcome, classes, distance = _outcome_of_trajectory(trajectory, np.asarray(final.info["failed"]) > 0)
    held = block("default")
    assert (np.asarray(outcome.grasp_lost_at)[held] == -1).all(), distance[:, held].max(axis=0)
    assert {F[c] for c in classes[held]} <= {"stalled", "still_converging"}  # grasped, valve never turned
    flung = np.flatnonzero(distance.max(axis=0) > 0.02)
    assert flung.size > 0, distance.max(axis=0)  # random actions do pull the gripper off
    lost_at = np.asarray(outcome.grasp_lost_at)[flung]
    for env, t in zip(flung, lost_at):
        assert distance[t - 1, env] > 0.02 and (distance[: t - 1, env] <= 0.02).all()  # the first such iteration
        if not final.info["failed"][env]:
            assert F[classes[env]] == "grasp_lost"


@native_only
def test_nan_action_is_class_nan(nan_run):
    actions, (state0, final, trajectory) = nan_run
    failed = np.asarray(final.info["failed"]) > 0
    assert failed[NAN_ENV]
    _, classes, _ = _outcome_of_trajectory(trajectory, failed)
    assert F[classes[NAN_ENV]] == "nan"


@pytest.mark.parametrize("full_env", ["mujoco"], indirect=True)
def test_full_task_law_regrasps_after_a_lost_grasp(full_env):
    """The full task's law, holding phase 'turn' with the gripper far from the handle (the home
    pose), starts again from 'reach'; with regrasp off it keeps turning (monotone switching)."""
    import jax
    from netaif_jax import control_laws
    from netaif_jax.config import ControlLawConfig
    state = jax.jit(full_env.reset)(jax.random.PRNGKey(0))
    turn = control_laws.init_law_state().replace(phase=jnp.asarray(len(control_laws.PHASES) - 1, jnp.int32))
    assert float(state.metrics["grip_distance_m"]) > 0.05
    law = ControlLawConfig()
    _, law_state = control_laws.full_error(full_env, full_env.sys, state, turn, law)
    assert control_laws.PHASES[int(law_state.phase)] == "reach"
    _, law_state = control_laws.full_error(full_env, full_env.sys, state, turn, law.replace(regrasp_distance_m=0.0))
    assert control_laws.PHASES[int(law_state.phase)] == "turn"


def test_converged_interval_is_wilson_and_bounds_a_perfect_record():
    low, high = metrics.converged_interval(1024, 1024)
    assert high == 1.0 and 0.9962 < low < 0.9963          # 1,024 of 1,024 still has a lower bound
    low, high = metrics.converged_interval(512, 1024)
    assert low == pytest.approx(1 - high) and 0.469 < low < 0.470
    low, high = metrics.converged_interval(0, 10)
    assert low == 0.0 and 0.27 < high < 0.28                # Wilson, not the normal [0, 0]
    assert all(np.isnan(metrics.converged_interval(0, 0)))


def _held_sag_rad(strength: float, seconds: float = 1.0) -> float:
    """How far (rad, largest arm joint) the arm sags from the grasp pose in `seconds` with its
    servos commanding that pose, at motor strength `strength` (native MuJoCo, free of the valve)."""
    import dataclasses
    import mujoco
    from envs.valve import scene
    from envs.valve.config import ValveConfig
    config = ValveConfig(shape="square")
    config = dataclasses.replace(config, physics=dataclasses.replace(config.physics, motor_strength=strength))
    model = scene.build_model(config)
    data = mujoco.MjData(model)
    index = scene.ids(model)
    pose = scene.grasp_qpos(config)
    data.qpos[index["arm_qpos"]] = pose
    data.ctrl[index["arm_actuators"]] = pose
    data.ctrl[index["finger_actuators"]] = config.scene.finger_open_m  # open: the handle does not hold the arm
    data.qpos[index["finger_qpos"]] = config.scene.finger_open_m
    for _ in range(int(seconds / model.opt.timestep)):
        mujoco.mj_step(model, data)
    return float(np.max(np.abs(data.qpos[index["arm_qpos"]] - pose)))


def test_holding_strength_is_where_the_arm_stops_holding_itself():
    """scene.holding_strength is a physical bound, not a fitted number: just above it the servos
    hold the grasp pose, just below it the arm falls (and physics.motor_strength reaches the model)."""
    from envs.valve import scene
    from envs.valve.config import ValveConfig
    bound = scene.holding_strength(ValveConfig())
    assert 0.1 < bound < 0.3, bound
    assert _held_sag_rad(1.0) < 0.01
    assert _held_sag_rad(1.15 * bound) < 0.05
    assert _held_sag_rad(0.85 * bound) > 0.3


def test_underpowered_envs_are_named_in_a_real_run():
    """Case B at deviation 0.9 on real models: the envs randomization.underpowered names are
    exactly those whose drawn motor strength is below the bound."""
    import jax
    from envs.valve import randomization, scene
    from envs.valve.config import ValveConfig
    import envs
    env = envs.make("valve", ValveConfig(shape="mixed", case="B", deviation=0.9, backend="mujoco"))
    models, _ = env.randomize(jax.random.split(jax.random.PRNGKey(3), 256))
    strength = randomization.property_values(env, models)["motor_strength"]
    weak = randomization.underpowered(env, models)
    assert np.array_equal(weak, strength < scene.holding_strength(env.config))
    assert 0 < weak.sum() < 40   # U(0.1, 1.9) puts about 5% below 0.18
