"""The valve environment on a real MJX scene, on CPU, with small batches.

Two compiled programs serve the whole file (see conftest.py): a 12-env `turn` batch and a
12-env `full` batch, each 4 case blocks (default, A, B, C) x 3 shapes (square, triangle,
circle). Each rollout is 100 control steps.
"""

from __future__ import annotations

import functools
import json
import math

import jax
import numpy as np
import pytest

import envs
from conftest import (BLOCK_CASES, N_ENVS, N_SHAPES, NAN_ENV, NAN_STEP, SHAPE_IDS, T_STEPS,
                      WRIST, WRIST_TURN_DEG, WRIST_TURN_STEPS, block, case_models)
from envs.config_util import ConfigError
from envs.valve import randomization, scene
from envs.valve.config import CASES, SHAPES, TASKS, ValveConfig
from envs.valve.env import ACTION_SIZE, OBSERVATION_SIZE, observation_slice


def _finite(tree) -> np.ndarray:
    """Per-env finiteness [B] over every float leaf of a batched pytree (leading axis B)."""
    ok = None
    for leaf in jax.tree_util.tree_leaves(tree):
        leaf = np.asarray(leaf)
        if not np.issubdtype(leaf.dtype, np.floating):
            continue
        f = np.isfinite(leaf.reshape(leaf.shape[0], -1)).all(axis=1)
        ok = f if ok is None else ok & f
    return ok


def _valve_deg(env, qpos):
    return np.degrees(qpos[..., env.index["valve_qpos"]])


def _wrist_turn_deg(env, qpos, qpos0):
    """Joint6 rotation since reset, degrees (positive = the way a positive wrist action turns)."""
    j6 = env.index["arm_qpos"][5]
    return np.degrees(qpos[..., j6] - qpos0[..., j6])


# ----- a) every shape, task and case compiles and steps with finite states --------------------
def test_cases_and_shapes_cover_the_config_choices():
    assert {c for c, _ in BLOCK_CASES} == set(CASES)
    assert set(SHAPE_IDS.tolist()) == set(range(len(SHAPES)))
    assert set(TASKS) == {"turn", "full"}


@pytest.mark.parametrize("case", [c for c, _ in BLOCK_CASES])
@pytest.mark.parametrize("run_name", ["wrist_run", "hold_run"])
def test_turn_task_steps_finite_for_every_case_and_shape(request, turn_env, turn_program, case, run_name):
    actions, (state0, final, traj) = request.getfixturevalue(run_name)
    assert turn_program.compiles == 1  # every case, shape and action set reuses one program
    envs_ = block(case)
    assert SHAPE_IDS[envs_].tolist() == [0, 1, 2]
    assert _finite(final.pipeline_state)[envs_].all()
    assert _finite(final.obs)[envs_].all() and final.obs.shape == (N_ENVS, OBSERVATION_SIZE)
    assert np.isfinite(traj["qpos"][:, envs_]).all() and np.isfinite(traj["qvel"][:, envs_]).all()
    assert np.isfinite(traj["reward"][:, envs_]).all()
    assert (traj["failed"][:, envs_] == 0).all() and (final.done[envs_] == 0).all()
    np.testing.assert_allclose(final.info["time_s"][envs_], T_STEPS * turn_env.config.scene.ctrl_dt_s,
                               rtol=1e-5)
    # It really stepped: the arm moved (wrist turn, or random actions) unless told to hold.
    moved = np.abs(final.pipeline_state.qpos[envs_] - state0.pipeline_state.qpos[envs_]).max(axis=1)
    if run_name == "wrist_run" or case != "default":
        assert (moved > 0.05).all(), moved
    # Dense turn reward = angle term + effort term, as the metrics report it.
    np.testing.assert_allclose(final.reward[envs_],
                               final.metrics["reward_angle"][envs_] + final.metrics["reward_effort"][envs_],
                               rtol=1e-5, atol=1e-6)


def test_full_task_steps_finite_for_every_case_and_shape(full_env, full_run):
    models, actions, (state0, final, traj) = full_run
    cfg = full_env.config
    assert cfg.task == "full"
    np.testing.assert_array_equal(final.info["shape_id"], SHAPE_IDS)
    friction = randomization.property_values(full_env, models)["friction"]
    np.testing.assert_allclose(friction[block("C")], 0.05, rtol=1e-5)  # the case blocks are there
    assert np.unique(friction[block("A")]).size == 3
    assert _finite(final.pipeline_state).all() and _finite(final.obs).all()
    assert np.isfinite(traj["qpos"]).all() and np.isfinite(traj["reward"]).all()
    assert (traj["failed"] == 0).all()
    # The full task starts at home with the gripper open, away from the handle.
    np.testing.assert_allclose(state0.pipeline_state.qpos[:, full_env.index["arm_qpos"]],
                               np.tile(scene.home_qpos(), (N_ENVS, 1)), atol=1e-6)
    np.testing.assert_allclose(state0.info["finger_qpos_m"], cfg.scene.finger_open_m, atol=1e-6)
    assert (state0.metrics["grip_distance_m"] > 0.05).all(), state0.metrics["grip_distance_m"]
    # It stepped: random actions moved the arm.
    assert (np.abs(final.pipeline_state.qpos - state0.pipeline_state.qpos).max(axis=1) > 0.05).all()
    # Its dense reward adds the reach term: reward = angle + effort - 5 * grip distance.
    np.testing.assert_allclose(
        final.reward,
        final.metrics["reward_angle"] + final.metrics["reward_effort"] - 5.0 * final.metrics["grip_distance_m"],
        rtol=1e-4, atol=1e-5)


# ----- b) a position hold keeps a grasped square still -----------------------------------------
def test_zero_action_holds_square_valve_still(turn_env, hold_run):
    actions, (state0, final, traj) = hold_run
    square = block("default")[SHAPES.index("square")]
    assert (actions[:, square] == 0).all()
    angle = _valve_deg(turn_env, traj["qpos"][:, square])
    assert abs(angle[-1]) < 0.5, angle[-1]
    assert np.abs(angle).max() < 0.5, np.abs(angle).max()
    # ... and the gripper stays closed on the handle.
    assert final.metrics["grip_distance_m"][square] < 0.005


# ----- c) a commanded wrist turn turns each grasped valve (friction 1.0) ------------------------
def test_wrist_turn_turns_each_valve_with_high_friction(turn_env, turn_batch, wrist_run):
    actions, (state0, final, traj) = wrist_run
    envs_ = block("default")
    np.testing.assert_allclose(randomization.property_values(turn_env, turn_batch[0])["friction"][envs_], 1.0)
    # The commanded joint6 target change is exactly 45 deg (positive action).
    commanded = np.degrees(actions[:, 0, WRIST].sum() * turn_env.config.action_scale_rad)
    assert commanded == pytest.approx(WRIST_TURN_DEG, abs=1e-3) and actions[0, 0, WRIST] > 0
    qpos0 = state0.pipeline_state.qpos[envs_]
    wrist = _wrist_turn_deg(turn_env, traj["qpos"][:, envs_], qpos0)  # [T, 3]
    valve = _valve_deg(turn_env, traj["qpos"][:, envs_])
    assert (wrist[-1] > 44.0).all(), wrist[-1]  # the wrist reached its 45 deg target
    # Positive wrist action turns the valve clockwise: a negative hinge angle.
    assert (valve[-1] < -35.0).all(), valve[-1]
    slip = wrist + valve  # wrist rotation minus valve rotation (valve rotation = -angle)
    # While the wrist turns, every shape follows it closely (MJX: 0.2, 0.3, -0.9 deg at step 40).
    assert (np.abs(slip[WRIST_TURN_STEPS - 1]) < 3.0).all(), slip[WRIST_TURN_STEPS - 1]
    # After it stops, the elliptic soft contacts creep a little: MJX gives 0.0 / 0.3 / 5.4 deg
    # for square / triangle / circle after 100 steps (native MuJoCo 2.5 / 4.8 / 6.9 deg).
    assert (np.abs(slip[-1]) < 8.0).all(), slip[-1]
    # The square holds tighter on MJX than on native MuJoCo (0.0 against 2.5 deg).
    square_creep_bound_deg = 2.0 if turn_env.backend == "mjx" else 3.0
    assert np.abs(slip[-1, SHAPES.index("square")]) < square_creep_bound_deg, slip[-1]


def test_tool_twist_turns_with_the_grasped_valve_on_the_real_scene(turn_env, wrist_run):
    """(netaif_jax.control_laws.tool_twist_rad, here to share this file's compiled wrist run.)
    The commanded 45 deg wrist turn (conftest): the tool's twist about the valve axis changes
    by the valve's own turn, up to the grasp's creep (< 8 deg, test_env's bound), same sign."""
    import jax.numpy as jnp
    from netaif_jax import control_laws
    _, (state0, final, _) = wrist_run
    envs_ = block("default")

    def twist(info):
        return np.asarray(jax.vmap(control_laws.tool_twist_rad)(jnp.asarray(info["grip_mat"]),
                                                               jnp.asarray(info["observed_valve_axis"])))
    turned_tool = np.degrees(control_laws._wrap(jnp.asarray(twist(final.info) - twist(state0.info))))[envs_]
    turned_valve = np.degrees(final.info["valve_angle_rad"] - state0.info["valve_angle_rad"])[envs_]
    assert (turned_valve < -35.0).all(), turned_valve
    assert (np.abs(turned_tool - turned_valve) < 8.0).all(), (turned_tool, turned_valve)


# ----- d) low friction (case C, d=0.95) lets the circle slip, not the square ---------------------
def test_low_friction_makes_circle_slip_more_than_square(turn_env, turn_batch, wrist_run):
    actions, (state0, final, traj) = wrist_run
    envs_ = block("C")
    friction = randomization.property_values(turn_env, turn_batch[0])["friction"][envs_]
    np.testing.assert_allclose(friction, 0.05, rtol=1e-5)
    wrist = _wrist_turn_deg(turn_env, traj["qpos"][-1, envs_], state0.pipeline_state.qpos[envs_])
    valve = _valve_deg(turn_env, traj["qpos"][-1, envs_])
    slip = dict(zip(SHAPES, wrist + valve))
    assert (wrist > 44.0).all(), wrist
    # Native MuJoCo for the same 45 deg turn: circle ~43.7 deg slip, square ~0.05 deg.
    assert slip["circle"] > 30.0, slip
    assert abs(slip["square"]) < 2.0, slip
    assert slip["circle"] - slip["square"] > 25.0, slip
    # The circle at friction 1.0 (default block) slips far less than at 0.05.
    default_circle = block("default")[SHAPES.index("circle")]
    slip_high_friction = (_wrist_turn_deg(turn_env, traj["qpos"][-1, default_circle],
                                          state0.pipeline_state.qpos[default_circle])
                          + _valve_deg(turn_env, traj["qpos"][-1, default_circle]))
    assert slip["circle"] - slip_high_friction > 25.0, (slip, slip_high_friction)


def _handle_positions(env, models, state) -> np.ndarray:
    """World positions [B, 3, 3] of the three handle geoms per env in `state`: MJX's geom_xpos,
    or, on native MuJoCo (whose data pytree carries no geom frames), mj_kinematics of each
    env's own model values."""
    handles = env.index["handle_geoms"]
    if env.backend == "mjx":
        return np.asarray(state.pipeline_state.geom_xpos[:, handles])
    import copy
    import mujoco
    out = []
    for b in range(len(state.info["shape_id"])):
        model = copy.copy(env.mj_model)
        model.geom_pos[:] = np.asarray(models.geom_pos[b])
        data = mujoco.MjData(model)
        data.qpos[:] = np.asarray(state.pipeline_state.qpos[b])
        mujoco.mj_kinematics(model, data)
        out.append(data.geom_xpos[handles].copy())
    return np.stack(out)


# ----- e) mixed-shape batches hold all three shapes -----------------------------------------------
def test_mixed_batch_holds_all_three_shapes(turn_env, turn_batch, hold_run):
    models, _ = turn_batch
    actions, (state0, final, traj) = hold_run
    np.testing.assert_array_equal(state0.info["shape_id"], SHAPE_IDS)
    np.testing.assert_array_equal(final.info["shape_id"], SHAPE_IDS)
    assert np.bincount(final.info["shape_id"], minlength=3).tolist() == [4, 4, 4]
    # Handle geometry per env: only the env's own handle stays at the grip; the other two are parked.
    handles = turn_env.index["handle_geoms"]
    z = np.asarray(models.geom_pos)[:, handles, 2]  # [B, 3]
    unparked = z.min()
    for b, shape_id in enumerate(SHAPE_IDS):
        parked = np.arange(3) != shape_id
        assert z[b, shape_id] == pytest.approx(unparked)
        np.testing.assert_allclose(z[b, parked], unparked + scene.PARK_OFFSET_M, rtol=1e-6)
    assert len({tuple(row) for row in z.round(6)}) == 3  # three distinct layouts in the batch
    # In the simulated state: the active handle sits at the grip site, the parked ones 1 m away.
    xpos = _handle_positions(turn_env, models, state0)  # [B, 3, 3]
    grip = state0.info["grip_pos_m"][:, None, :]
    dist = np.linalg.norm(xpos - grip, axis=-1)
    np.testing.assert_array_equal(dist.argmin(axis=1), SHAPE_IDS)
    # (MuJoCo re-centres the triangle mesh on its centroid, h/3 = 6.7 mm off the hinge axis.)
    assert (dist.min(axis=1) < 0.01).all() and (np.sort(dist, axis=1)[:, 1] > 0.9).all()
    # The three handles are different geoms: box, mesh, capsule (scene.circle_geom's default).
    import mujoco
    types = turn_env.mj_model.geom_type[handles].tolist()
    assert types == [mujoco.mjtGeom.mjGEOM_BOX, mujoco.mjtGeom.mjGEOM_MESH, mujoco.mjtGeom.mjGEOM_CAPSULE]
    # "mixed" without explicit ids cycles square, triangle, circle.
    np.testing.assert_array_equal(randomization.shape_ids_for(turn_env.config, 7), [0, 1, 2, 0, 1, 2, 0])


# ----- f) randomized properties differ across envs in A and B; C lowers friction uniformly ------
DEFAULTS = {"friction": 1.0, "valve_mass_kg": 0.5, "valve_damping_nms": 0.1,
            "valve_frictionloss_nm": 0.05, "motor_strength": 1.0}


def _values(env, case, deviation, n=12, seed=3):
    models, _ = case_models(env, case, deviation, np.arange(n) % 3, seed=seed)
    return models, randomization.property_values(env, models)


def test_case_a_randomizes_every_property_independently(turn_env):
    d = 0.75
    _, values = _values(turn_env, "A", d)
    assert set(values) == set(DEFAULTS)
    factors = {}
    for name, v in values.items():
        f = v / DEFAULTS[name]
        factors[name] = f
        assert len(np.unique(v)) == len(v), (name, v)  # every env differs
        assert f.min() >= 1 - d - 1e-6 and f.max() <= 1 + d + 1e-6, (name, f)
        assert f.std() > 0.15, (name, f.std())  # U(0.25, 1.75) has sd 0.43
    # Independent draws, not one shared factor.
    names = list(factors)
    for i in range(len(names)):
        for j in range(i + 1, len(names)):
            assert not np.allclose(factors[names[i]], factors[names[j]]), (names[i], names[j])


def test_case_a_scales_the_physics_consistently(turn_env):
    models, values = _values(turn_env, "A", 0.75)
    ix = turn_env.index
    f = values["friction"]
    gf = np.asarray(models.geom_friction)
    np.testing.assert_allclose(gf[:, ix["pad_geoms"], 0], np.stack([f, f], 1), rtol=1e-6)
    np.testing.assert_allclose(gf[:, ix["handle_geoms"], 0], np.stack([f] * 3, 1), rtol=1e-6)
    s = values["motor_strength"]
    arm = ix["arm_actuators"]
    np.testing.assert_allclose(np.asarray(models.actuator_gainprm)[:, arm, 0], scene.ARM_KP * s[:, None] * np.ones(6), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(models.actuator_biasprm)[:, arm, 1], -scene.ARM_KP * s[:, None] * np.ones(6), rtol=1e-5)
    np.testing.assert_allclose(np.asarray(models.actuator_forcerange)[:, arm, 1],
                               np.asarray(scene.TORQUE_LIMITS_NM)[None] * s[:, None], rtol=1e-5)
    mass_factor = values["valve_mass_kg"] / DEFAULTS["valve_mass_kg"]
    inertia = np.asarray(models.body_inertia)[:, ix["valve_body"]]
    default_inertia = turn_env.mj_model.body_inertia[ix["valve_body"]]
    np.testing.assert_allclose(inertia, mass_factor[:, None] * default_inertia[None], rtol=1e-5)
    # Reproducible: the batch is a pure function of keys, config and shape ids.
    _, again = _values(turn_env, "A", 0.75)
    for name in values:
        np.testing.assert_array_equal(values[name], again[name])


def test_case_a_floors_factors_at_full_deviation(turn_env):
    _, values = _values(turn_env, "A", 1.0, n=12, seed=5)
    for name, v in values.items():
        assert (v / DEFAULTS[name] >= randomization.FACTOR_FLOOR - 1e-7).all(), name


def test_case_b_randomizes_only_motor_strength(turn_env):
    d = 0.75
    _, values = _values(turn_env, "B", d)
    s = values["motor_strength"]
    assert len(np.unique(s)) == len(s) and s.std() > 0.15
    assert s.min() >= 1 - d - 1e-6 and s.max() <= 1 + d + 1e-6
    for name in DEFAULTS:
        if name != "motor_strength":
            np.testing.assert_allclose(values[name], DEFAULTS[name], rtol=1e-6, err_msg=name)


def test_default_case_keeps_every_default(turn_env):
    _, values = _values(turn_env, "default", 0.75)
    for name, v in values.items():
        np.testing.assert_allclose(v, DEFAULTS[name], rtol=1e-6, err_msg=name)


@pytest.mark.parametrize("deviation, friction", [(0.5, 0.5), (0.75, 0.25), (0.95, 0.05), (1.0, 0.01)])
def test_case_c_lowers_friction_uniformly(turn_env, deviation, friction):
    models, values = _values(turn_env, "C", deviation)
    np.testing.assert_allclose(values["friction"], friction, rtol=1e-5)  # (1 - d), floored at 1%
    gf = np.asarray(models.geom_friction)
    ix = turn_env.index
    np.testing.assert_allclose(gf[:, np.r_[ix["pad_geoms"], ix["handle_geoms"]], 0], friction, rtol=1e-5)
    for name in DEFAULTS:
        if name != "friction":
            np.testing.assert_allclose(values[name], DEFAULTS[name], rtol=1e-6, err_msg=name)


# ----- g) bad config values fail at construction, naming field and rule -------------------------
@pytest.mark.parametrize("make, field, rule", [
    (lambda: ValveConfig(shape="hexagon"), "shape", "allowed"),
    (lambda: ValveConfig().replace(shape="hexagon"), "shape", "allowed"),
    (lambda: ValveConfig().replace(**{"physics.friction": -1}), "physics.friction", "> 0.0"),
    (lambda: ValveConfig(deviation=1.5), "deviation", "<= 1.0"),
    (lambda: ValveConfig(target_deg=0), "target_deg", "> 0.0"),
    (lambda: ValveConfig(target_spread_deg=-5), "target_spread_deg", ">= 0.0"),
    (lambda: ValveConfig(case="D"), "case", "allowed"),
    (lambda: ValveConfig(task="reach"), "task", "allowed"),
    (lambda: ValveConfig().replace(**{"scene.physics_preset": "fastest"}), "scene.physics_preset", "allowed"),
    (lambda: ValveConfig().replace(**{"scene.solver_iterations": 7}), "scene.solver_iterations", "'custom'"),
    (lambda: ValveConfig().replace(**{"scene.physics_preset": "custom", "scene.cone": "round"}), "scene.cone",
     "allowed"),
])
def test_bad_config_fails_at_construction(make, field, rule):
    with pytest.raises(ConfigError) as excinfo:
        make()
    message = str(excinfo.value)
    assert f"'{field}'" in message and rule in message, message
    if rule == "allowed":  # choice errors list the allowed values
        assert any(f"'{v}'" in message for v in ("turn", "square", "default", "newton-8", "elliptic")), message


def test_bad_env_config_fails_before_building_a_model(monkeypatch):
    def no_build(*args, **kwargs):
        raise AssertionError("a model was built for an invalid config")
    monkeypatch.setattr(scene, "build_model", no_build)
    with pytest.raises(ConfigError, match="'shape'"):
        envs.make("valve", shape="hexagon")
    with pytest.raises(ConfigError, match="'physics.friction'"):
        envs.make("valve", **{"physics.friction": -1})


def test_cli_rejects_unknown_shape_with_exit_code_2(capsys):
    from experiments.cli.main import main
    code = main(["env", "check", "--shape", "hexagon"])
    captured = capsys.readouterr()
    assert code == 2
    assert "'shape'" in captured.err and "hexagon" in captured.err and "allowed" in captured.err
    assert captured.out == ""


# ----- h) a NaN action fails only its own env -----------------------------------------------------
def test_nan_action_fails_only_that_env(hold_run, nan_run):
    actions_ok, (s0_ok, final_ok, traj_ok) = hold_run
    actions_nan, (s0_nan, final_nan, traj_nan) = nan_run
    assert np.isnan(actions_nan[NAN_STEP, NAN_ENV]).any() and not np.isnan(actions_ok).any()
    others = np.arange(N_ENVS) != NAN_ENV
    expected_failed = np.zeros(N_ENVS)
    expected_failed[NAN_ENV] = 1.0
    np.testing.assert_array_equal(final_nan.info["failed"], expected_failed)
    np.testing.assert_array_equal(final_nan.done, expected_failed)
    np.testing.assert_array_equal(traj_nan["failed"][:NAN_STEP, NAN_ENV], 0.0)
    np.testing.assert_array_equal(traj_nan["failed"][NAN_STEP:, NAN_ENV], 1.0)
    # The failed env keeps its last finite state, frozen from the NaN step on.
    assert _finite(final_nan.pipeline_state)[NAN_ENV] and _finite(final_nan.obs)[NAN_ENV]
    assert np.isfinite(traj_nan["reward"][:, NAN_ENV]).all()
    np.testing.assert_array_equal(traj_nan["qpos"][NAN_STEP:, NAN_ENV],
                                  np.broadcast_to(traj_ok["qpos"][NAN_STEP - 1, NAN_ENV],
                                                  traj_nan["qpos"][NAN_STEP:, NAN_ENV].shape))
    np.testing.assert_array_equal(traj_nan["reward"][NAN_STEP:, NAN_ENV], 0.0)
    # Before the NaN, the two runs agree for every env.
    np.testing.assert_array_equal(traj_nan["qpos"][:NAN_STEP], traj_ok["qpos"][:NAN_STEP])
    # Every other env is bit-for-bit the run without the NaN.
    for name in traj_ok:
        np.testing.assert_array_equal(traj_nan[name][:, others], traj_ok[name][:, others], err_msg=name)
    leaves_ok = jax.tree_util.tree_leaves_with_path(final_ok)
    leaves_nan = jax.tree_util.tree_leaves(final_nan)
    for (path, a), b in zip(leaves_ok, leaves_nan):
        a, b = np.asarray(a), np.asarray(b)
        if a.ndim and a.shape[0] == N_ENVS:
            np.testing.assert_array_equal(b[others], a[others], err_msg=jax.tree_util.keystr(path))


# ----- i) config JSON round trip -------------------------------------------------------------------
def test_config_json_round_trip():
    cfg = ValveConfig(task="full", shape="circle", target_deg=30.0, direction="counterclockwise",
                      case="C", deviation=0.5, episode_length=500, reward="sparse").replace(**{
                          "physics.friction": 0.7, "scene.valve_pos_m": (0.28, 0.05, 0.1),
                          "scene.grip_force_n": 15.0, "disturbance.location_noise_m": 0.002})
    assert cfg != ValveConfig()
    back = ValveConfig.from_json(cfg.to_json())
    assert back == cfg
    assert isinstance(back.scene.valve_pos_m, tuple)
    assert ValveConfig.from_dict(cfg.to_dict()) == cfg
    assert json.loads(cfg.to_json())["physics"]["friction"] == 0.7
    assert cfg.target_angle_rad == pytest.approx(math.radians(30.0))
    assert ValveConfig().target_angle_rad == pytest.approx(-math.radians(45.0))
    with pytest.raises(ConfigError, match="'physics.grip'"):
        ValveConfig.from_dict({"physics": {"grip": 1.0}})


def test_shaped_reward_adds_bonuses_near_the_goal_and_costs_for_jerk_speed_and_grip():
    """reward="shaped": each term on hand-made numbers (eager, no compile)."""
    import jax.numpy as jnp
    from envs.mjx_import import mjx
    from envs.valve.env import angle_reward
    cfg = ValveConfig(reward="shaped")
    w = cfg.shaping
    for error_deg in (45.0, 3.0, 0.2):   # far, near, inside the 0.5 deg tolerance
        expected = (-error_deg / 45.0 + w.near_bonus * (1 - math.tanh(error_deg / w.near_scale_deg))
                    + w.success_bonus * (error_deg < 0.5))
        assert float(angle_reward(jnp.float32(error_deg), cfg)) == pytest.approx(expected, rel=1e-5)
    assert float(angle_reward(jnp.float32(0.2), cfg)) > 1.0 > float(angle_reward(jnp.float32(3.0), cfg))
    env = envs.make("valve", cfg.replace(backend="mjx"))  # hand-made mjx.Data; the reward is backend-free
    data = mjx.make_data(env.sys)
    qvel = np.zeros(env.mj_model.nv, np.float32)
    qvel[env.index["arm_qvel"]] = [0.1, 0.2, 0.0, 0.0, 0.0, -0.2]
    data = data.replace(qvel=jnp.asarray(qvel))
    info = {"angle_error_deg": jnp.float32(10.0), "grip_pos_m": jnp.array([0.0, 0.0, 0.01]),
            "handle_pos_m": jnp.zeros(3)}
    action, previous = jnp.full(7, 0.5), jnp.zeros(7)
    reward, terms = env._reward(info, action, previous, data)
    jerk, speed = 7 * 0.25, 0.01 + 0.04 + 0.04
    assert float(terms["shaping"]) == pytest.approx(-(w.action_rate_cost * jerk + w.joint_velocity_cost * speed
                                                      + w.grip_cost_per_m * 0.01), rel=1e-5)
    assert float(terms["effort"]) == pytest.approx(-1e-3 * 7 * 0.25, rel=1e-5)
    assert float(reward) == pytest.approx(float(terms["angle"] + terms["effort"] + terms["shaping"]), rel=1e-6)
    # dense has no shaping term; sparse is the goal term alone.
    _, dense_terms = envs.make("valve", ValveConfig())._reward(info, action, previous, data)
    assert float(dense_terms["shaping"]) == 0.0
    sparse_reward, _ = envs.make("valve", ValveConfig(reward="sparse"))._reward(info, action, previous, data)
    assert float(sparse_reward) == -1.0


def test_physics_presets_resolve_record_and_switch():
    from envs.valve.config import DEFAULT_PHYSICS_PRESET, PHYSICS_PRESETS, PRESET_FIELDS
    default = ValveConfig().scene
    assert default.physics_preset == DEFAULT_PHYSICS_PRESET
    assert {f: getattr(default, f) for f in PRESET_FIELDS} == PHYSICS_PRESETS[DEFAULT_PHYSICS_PRESET]
    # The legacy setting stays reproducible, and its numbers are what the JSON records.
    legacy = ValveConfig().replace(**{"scene.physics_preset": "legacy-10-iterations"})
    recorded = json.loads(legacy.to_json())["scene"]
    assert (recorded["solver_iterations"], recorded["ls_iterations"], recorded["sim_dt_s"]) == (10, 10, 0.005)
    assert ValveConfig.from_json(legacy.to_json()) == legacy
    model = scene.build_model(legacy)
    assert (model.opt.iterations, model.opt.ls_iterations, model.opt.timestep) == (10, 10, 0.005)
    # Moving to another named preset re-resolves every field it sets; "custom" starts from the
    # current numbers, so one field can change.
    newton8 = ValveConfig().replace(**{"scene.physics_preset": "newton-8"})
    assert (newton8.scene.solver_iterations, newton8.scene.ls_iterations) == (8, 8)
    assert newton8.replace(**{"scene.physics_preset": DEFAULT_PHYSICS_PRESET}) == ValveConfig()
    custom = legacy.replace(**{"scene.physics_preset": "custom", "scene.solver_iterations": 6})
    assert (custom.scene.solver_iterations, custom.scene.ls_iterations) == (6, 10)
    assert scene.build_model(custom).opt.iterations == 6
    # A config file from before presets (solver numbers, no preset) loads as what it ran under.
    old = json.loads(legacy.to_json())
    del old["scene"]["physics_preset"]
    assert ValveConfig.from_dict(old) == legacy


def test_circle_geom_default_and_configs_written_before_it():
    """The circle is a capsule by default; a config a run wrote before the field existed loads
    as the cylinder it ran with, and a user's partial dict takes today's default."""
    import mujoco
    assert ValveConfig().scene.circle_geom == "capsule"
    model = scene.build_model(ValveConfig())
    circle = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, scene.HANDLE_GEOMS["circle"])
    assert model.geom_type[circle] == mujoco.mjtGeom.mjGEOM_CAPSULE and model.geom_priority[circle] == 0
    written = json.loads(ValveConfig().to_json())
    for field in ("circle_geom", "circle_solref", "circle_solimp"):
        del written["scene"][field]
    assert ValveConfig.from_dict(written).scene.circle_geom == "cylinder"
    assert ValveConfig.from_dict({"scene": {"grip_force_n": 15.0}}).scene.circle_geom == "capsule"
    # The circle's own contact softness: priority 1, so its pad contacts use it.
    soft = ValveConfig().replace(**{"scene.circle_solimp": (0.9, 0.95, 0.001)})
    model = scene.build_model(soft)
    assert model.geom_priority[circle] == 1
    np.testing.assert_allclose(model.geom_solimp[circle][:3], [0.9, 0.95, 0.001])
    assert ValveConfig.from_json(soft.to_json()) == soft
    with pytest.raises(ConfigError, match="scene.circle_solimp"):
        ValveConfig().replace(**{"scene.circle_solimp": (0.9, 0.95)})


# ----- j) `netaif env info --json` ------------------------------------------------------------------
def test_cli_env_info_json(capsys):
    from experiments.cli.main import main
    code = main(["env", "info", "--shape", "circle", "--json"])
    captured = capsys.readouterr()
    assert code == 0
    info = json.loads(captured.out)
    assert info["observation_size"] == 36 == OBSERVATION_SIZE
    assert info["action_size"] == 7 == ACTION_SIZE
    assert info["shape"] == "circle" and info["task"] == "turn"
    assert info["n_substeps"] == 2 and len(info["actuators"]) == 8
    assert observation_slice("previous_action") == slice(29, 36)


# ----- stdout stays clean for --json (envs/mjx_import.py's contract) -------------------------------
def test_importing_the_env_prints_nothing_on_stdout():
    import subprocess
    import sys
    out = subprocess.run([sys.executable, "-c", "import envs.valve.env"], capture_output=True,
                         text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    assert out.stdout == "", out.stdout


@pytest.mark.slow  # compiles a second reset with the full mjx.forward (~35 s on 2 cores)
def test_reset_without_the_solver_steps_exactly_as_a_full_forward(turn_env, turn_batch):
    """reset_with computes positions only (kinematics + com_pos); the trajectory after it is
    bit-identical to one started from a full mjx.forward, because mjx.step recomputes the rest."""
    import jax.numpy as jnp
    from envs.mjx_import import mjx
    models, in_axes = turn_batch
    keys = jax.random.split(jax.random.PRNGKey(3), N_ENVS)
    actions = jnp.asarray(np.random.default_rng(3).uniform(-1, 1, (20, N_ENVS, 7)), jnp.float32)
    options = turn_env.compiler_options
    step = jax.jit(jax.vmap(turn_env.step_with, in_axes=(in_axes, 0, 0)), compiler_options=options)

    def trajectory():  # traces reset_with now, with whatever mjx stages are in place
        start = jax.jit(jax.vmap(turn_env.reset_with, in_axes=(in_axes, 0)), compiler_options=options)(models, keys)
        state = start
        for action in actions:
            state = step(models, state, action)
        return start, state

    start, positions_only = trajectory()
    kinematics, com_pos = mjx.kinematics, mjx.com_pos
    try:  # the same reset with the full forward pass in place of the two position stages
        mjx.kinematics, mjx.com_pos = mjx.forward, (lambda m, d: d)
        _, full_forward = trajectory()
    finally:
        mjx.kinematics, mjx.com_pos = kinematics, com_pos
    # Native MuJoCo's state carries no actuator activations (the scene has none): "act" is MJX's.
    names = ("qpos", "qvel", "ctrl") + (("act",) if hasattr(positions_only.pipeline_state, "act") else ())
    for name in names:
        np.testing.assert_array_equal(getattr(positions_only.pipeline_state, name),
                                      getattr(full_forward.pipeline_state, name))
    np.testing.assert_array_equal(positions_only.obs, full_forward.obs)
    # Not a trivial pass: the random actions moved every arm.
    moved = np.abs(np.asarray(positions_only.pipeline_state.qpos) - np.asarray(start.pipeline_state.qpos))
    assert (moved.max(axis=1) > 1e-3).all()


# ----- solver drift: a held valve stays where it is (issue 17's honesty bound) ----------------
DRIFT_STEPS = 1000   # control steps (10 s) of holding, no command
DRIFT_BOUND_DEG = 0.5


@functools.lru_cache(maxsize=None)   # the two default-physics tests share one run
def _held_drift_cached(items):
    return _held_drift_run(**dict(items))


def _held_drift(**overrides):
    return _held_drift_cached(tuple(sorted(overrides.items())))


def _held_drift_run(**overrides):
    """(max |valve angle| [3] in degrees over DRIFT_STEPS, final grip distance [3] in metres) of
    a grasped square, triangle and circle under zero actions, default physics and friction."""
    import jax.numpy as jnp
    # MJX: the creep this guards against is MJX's (no noslip solver). Since native MuJoCo became
    # the CPU default (issue 25) these tests ran natively, where 3 iterations hold too, and the
    # can-fail check below failed (found 2026-12-18).
    env = envs.make("valve", shape="mixed", **{"backend": "mjx", **overrides})
    models, in_axes = env.randomize(jax.random.split(jax.random.PRNGKey(0), N_SHAPES), jnp.arange(N_SHAPES))
    reset, step = envs.valve.env.batched(env, models, in_axes)
    zeros = jnp.zeros((N_SHAPES, env.action_size))
    valve = env.index["valve_qpos"]

    def run(keys):
        def body(carry, _):
            state, drift = carry
            state = step(state, zeros)
            return (state, jnp.maximum(drift, jnp.abs(state.pipeline_state.qpos[:, valve]))), None
        state, drift = jax.lax.scan(body, (reset(keys), jnp.zeros(N_SHAPES)), None, length=DRIFT_STEPS)[0]
        return jnp.degrees(drift), state.metrics["grip_distance_m"]

    drift, grip = jax.jit(run, compiler_options=env.compiler_options)(jax.random.split(jax.random.PRNGKey(1), N_SHAPES))
    return np.asarray(drift), np.asarray(grip)


@pytest.mark.slow  # depends on the CPU's rounding: see the docstring (~60 s on 2 cores)
def test_default_physics_holds_every_valve_within_half_a_degree_for_1000_steps():
    """MJX has no noslip solver: too few solver iterations let a held handle creep with no command
    at all (a circle drifts 23 deg in 10 s at 3 Newton iterations, measured). The default
    physics preset must keep that solver error below what the task resolves.

    In the `slow` set because the hold is marginal in float rounding, which is itself a finding
    (2026-12-15): run alone it holds to 0.05 deg under legacy and newton-8, but in one full
    fresh-venv suite run it failed under legacy (the circle drifted 14.7 deg; cause not found),
    and with exact CPU arithmetic (NETAIF_JAX_EXACT=1, no FMA) the held triangle loses its grasp
    within 100 steps under both presets."""
    drift, grip = _held_drift()
    flat = [SHAPES.index("square"), SHAPES.index("triangle")]
    assert (drift[flat] < DRIFT_BOUND_DEG).all(), dict(zip(SHAPES, drift))
    assert (grip < 0.005).all(), dict(zip(SHAPES, grip))   # and the grasp is still on the handle


@pytest.mark.slow  # the same program as the test above (~60 s on 2 cores)
@pytest.mark.xfail(strict=True, reason="issue 33: MJX's held capsule circle creeps 0.83 deg in 1,000 steps "
                                       "with no command (measured 2026-12-18; native: 0)")
def test_default_physics_holds_the_circle_within_half_a_degree_on_mjx():
    """The circle of the test above, apart. Since the circle became a capsule (2026-12-18),
    MJX's held circle creeps 0.83 deg in 10 s with zero actions at the default preset; the
    cylinder it replaced held at 0.0 deg here, but slipped 9-37 deg when the wrist turned it
    (docs/backends/README.md), so the capsule stays and this records the gap."""
    drift, _ = _held_drift()
    assert drift[SHAPES.index("circle")] < DRIFT_BOUND_DEG, dict(zip(SHAPES, drift))


@pytest.mark.slow  # one more 1000-step compile and run (~60 s on 2 cores)
def test_the_drift_bound_fails_a_solver_with_too_few_iterations():
    """The drift test can fail: 3 Newton / 3 line-search iterations let the held circle creep."""
    drift, _ = _held_drift(**{"scene.physics_preset": "custom", "scene.solver_iterations": 3,
                              "scene.ls_iterations": 3})
    assert drift[SHAPES.index("circle")] > DRIFT_BOUND_DEG, dict(zip(SHAPES, drift))


def test_goal_spread_draws_each_reset_goal_in_its_band_and_is_off_by_default():
    """target_spread_deg (an RL training option): each reset's goal magnitude is drawn from
    target_deg +- spread in the config's direction; without it every reset has the fixed goal
    (eager native resets: no compile)."""
    keys = jax.random.split(jax.random.PRNGKey(0), 6)
    fixed_env = envs.make("valve", ValveConfig(backend="mujoco"))
    spread_env = envs.make("valve", ValveConfig(backend="mujoco", target_spread_deg=30.0))
    goal = observation_slice("target_angle_rad")
    fixed, drawn = [], []
    for key in keys:
        state = fixed_env.reset_with(fixed_env.sys, key)
        fixed.append(float(state.info["target_angle_rad"]))
        state = spread_env.reset_with(spread_env.sys, key)
        drawn.append(math.degrees(float(state.info["target_angle_rad"])))
        assert float(state.obs[goal][0]) == pytest.approx(math.radians(drawn[-1]), abs=1e-6)
        assert float(state.info["angle_error_deg"]) == pytest.approx(drawn[-1], abs=1e-3)  # valve starts at 0
    assert fixed == [pytest.approx(-math.radians(45.0))] * len(keys)
    assert len(set(drawn)) == len(keys) and all(-75.0 <= d <= -15.0 for d in drawn), drawn
    both_env = envs.make("valve", ValveConfig(backend="mujoco", target_random_direction=True))
    signs = {math.copysign(1.0, float(both_env.reset_with(both_env.sys, k).info["target_angle_rad"]))
             for k in jax.random.split(jax.random.PRNGKey(1), 12)}
    assert signs == {-1.0, 1.0}
