"""The valve-turning environment: `reset(rng) -> State` and `step(state, action) -> State`.

One env on two physics backends (`config.backend`: MJX, or native MuJoCo through
mujoco.rollout; envs/valve/physics.py is the seam). Everything but the physics step and
what is read from it (frames, the grip-site Jacobian) is this one implementation.

It subclasses brax's `Env` and uses brax's `State`, so `brax.training` can train on it
directly (brax swaps `env.sys` per environment for domain randomization). Everything
NetAIF, the baselines and the experiments need is in `state.info` under explicit names;
the observation is one flat vector because brax SAC refuses dicts. This module knows
nothing of NetAIF.

The observed valve pose is filtered here (config.filter; envs/valve/filters.py), so every
method sees the same filtered observation. With filter.kind "none" and no experiment values
(`apply_experiment`) the program is exactly the unfiltered one: both are static branches.

A physics blow-up (non-finite or runaway state) or a non-finite action marks that
environment failed: its previous, finite state is kept and `done` is set, so no NaN
reaches the observation, the reward or any other environment of the batch.
"""

from __future__ import annotations

from typing import Optional, Tuple

import jax
import jax.numpy as jnp

from envs.mjx_import import mjx  # noqa: F401  first: quiets mjx's warp message before brax imports mjx
from brax.envs.base import Env, State  # noqa: E402

from envs.valve import filters, perturbation, physics, randomization, scene
from envs.valve.config import SHAPES, ValveConfig, default_config

# Flat observation layout: (name, size). Angles in rad, positions in m, in the arm base frame.
OBSERVATION_FIELDS: Tuple[Tuple[str, int], ...] = (
    ("arm_qpos_rad", 6),
    ("arm_qvel_rad_s", 6),
    ("finger_qpos_m", 2),
    ("grip_pos_m", 3),
    ("grip_axis", 3),               # tool z axis (approach direction), unit vector
    ("observed_handle_pos_m", 3),   # noisy when disturbance.location_noise_m > 0
    ("observed_valve_axis", 3),
    ("observed_valve_angle_rad", 1),
    ("target_angle_rad", 1),        # the goal: given to every method alike
    ("observed_angle_error_rad", 1),  # target - observed angle
    ("previous_action", 7),
)
OBSERVATION_SIZE = sum(size for _, size in OBSERVATION_FIELDS)
ACTION_SIZE = 7  # six arm joint-target deltas, then one gripper opening delta (both fingers)
FINGER_SPEED_M_PER_STEP = 0.002  # gripper opening change per control step at |action| = 1


def observation_slice(name: str) -> slice:
    """Where field `name` of OBSERVATION_FIELDS sits in the flat observation."""
    start = 0
    for field, size in OBSERVATION_FIELDS:
        if field == name:
            return slice(start, start + size)
        start += size
    raise KeyError(f"unknown observation field {name!r}; known: {[f for f, _ in OBSERVATION_FIELDS]}")


def angle_reward(abs_error_deg: jax.Array, config: ValveConfig) -> jax.Array:
    """The goal term of the reward, a function of |desired - achieved| only (HER relabels it).

    dense: -|error| / target; sparse: -1 outside the success tolerance, else 0; shaped: dense
    plus near_bonus * (1 - tanh(|error| / near_scale_deg)) plus success_bonus inside the tolerance.
    """
    if config.reward == "sparse":
        return -(abs_error_deg > config.success_tolerance_deg).astype(jnp.float32)
    dense = -abs_error_deg / config.target_deg
    if config.reward == "shaped":
        w = config.shaping
        return (dense + w.near_bonus * (1.0 - jnp.tanh(abs_error_deg / w.near_scale_deg))
                + w.success_bonus * (abs_error_deg < config.success_tolerance_deg))
    return dense


class ValveEnv(Env):
    """A Lite6-like arm with a parallel gripper turning a hinged valve to a target angle."""

    def __init__(self, config: Optional[ValveConfig] = None, **overrides):
        config = config or default_config()
        if overrides:
            config = config.replace(**overrides)
        # "auto" becomes the backend this machine runs, so env.config says what ran.
        config = config.replace(backend=physics.resolve_backend(config.backend))
        self.config = config
        self.mj_model = scene.build_model(config, native=config.backend == "mujoco")
        self.index = scene.ids(self.mj_model)
        self._handle_z = self.mj_model.geom_pos[self.index["handle_geoms"], 2].copy()
        # The default model has only this config's handle in reach; "mixed" starts on the
        # square and gets its per-environment shapes from `randomize`.
        shape = SHAPES.index(config.shape) if config.shape in SHAPES else 0
        for i, geom in enumerate(self.index["handle_geoms"]):
            self.mj_model.geom_pos[geom, 2] = self._handle_z[i] + (i != shape) * scene.PARK_OFFSET_M
        self.physics = physics.make(config, self.mj_model, self.index)
        self.sys = self.physics.sys
        self.grasp_qpos = scene.grasp_qpos(config)
        self.home_qpos = scene.home_qpos()
        self._ctrl_low = jnp.asarray(self.mj_model.actuator_ctrlrange[:, 0])
        self._ctrl_high = jnp.asarray(self.mj_model.actuator_ctrlrange[:, 1])

    # ----- brax Env interface -------------------------------------------------------------
    @property
    def observation_size(self) -> int:
        return OBSERVATION_SIZE

    @property
    def action_size(self) -> int:
        return ACTION_SIZE

    @property
    def backend(self) -> str:
        """The physics backend that runs: "mjx" or "mujoco" (config.backend, resolved)."""
        return self.physics.name

    @property
    def compiler_options(self):
        """XLA options for a program that steps this env (envs.mjx_import.compiler_options):
        on a CPU, MJX's compile without XLA's fusion emitters; None elsewhere."""
        from envs import mjx_import
        return mjx_import.compiler_options(self.backend)

    @property
    def dt(self) -> float:
        return self.config.scene.ctrl_dt_s

    def reset(self, rng: jax.Array) -> State:
        return self.reset_with(self.sys, rng)

    def step(self, state: State, action: jax.Array) -> State:
        return self.step_with(self.sys, state, action)

    # ----- batching helpers ---------------------------------------------------------------
    def randomize(self, rng: jax.Array, shape_ids: Optional[jax.Array] = None):
        """(batched model, in_axes) for keys [B, 2]: shapes and the config's case. See randomization.py."""
        return randomization.randomize(self.sys, rng, self.config, shape_ids)

    def default_shape_ids(self, n_envs: int):
        """Handle shape per env [B] for this config: fixed, or cycling for 'mixed'."""
        return randomization.shape_ids_for(self.config, n_envs)

    def brax_randomization_fn(self):
        """`randomization_fn(sys, rng)` for brax.training, with this env's config."""
        return lambda sys, rng: randomization.randomize(sys, rng, self.config)

    # ----- pure core ----------------------------------------------------------------------
    def shape_id(self, model) -> jax.Array:
        """Index into SHAPES of the handle that `model` keeps in reach (the others are parked)."""
        return jnp.argmin(model.geom_pos[self.index["handle_geoms"], 2]).astype(jnp.int32)

    def reset_with(self, model, rng: jax.Array) -> State:
        """Initial state for one environment of `model`. Deterministic but for the noise keys."""
        cfg = self.config
        ix = self.index
        qpos = jnp.asarray(self.mj_model.qpos0)
        ctrl = jnp.zeros(self.mj_model.nu)
        if cfg.task == "turn":  # the paper's simplified task: the gripper is already closed on the handle
            arm_q = jnp.asarray(self.grasp_qpos)
            finger_q = cfg.scene.handle_half_width_m
            finger_ctrl = scene.CLOSED_FINGER_CTRL
        else:
            arm_q = jnp.asarray(self.home_qpos)
            finger_q = cfg.scene.finger_open_m
            finger_ctrl = cfg.scene.finger_open_m
        qpos = qpos.at[ix["arm_qpos"]].set(arm_q).at[ix["finger_qpos"]].set(finger_q)
        ctrl = ctrl.at[ix["arm_actuators"]].set(arm_q).at[ix["finger_actuators"]].set(finger_ctrl)
        base = self._valve_base_body()
        data = self.physics.make_data(model, qpos, ctrl, jnp.asarray(self.mj_model.body_pos[None, base]),
                                      jnp.asarray(self.mj_model.body_quat[None, base]))
        rng, obs_key = jax.random.split(rng)
        target = jnp.asarray(cfg.target_angle_rad, dtype=jnp.float32)
        if cfg.target_spread_deg > 0 or cfg.target_random_direction:  # static: the fixed goal's program is unchanged
            rng, goal_key, sign_key = jax.random.split(rng, 3)
            magnitude = cfg.target_deg + cfg.target_spread_deg * jax.random.uniform(goal_key, (), minval=-1.0, maxval=1.0)
            sign = jnp.where(jax.random.bernoulli(sign_key), -1.0, 1.0) if cfg.target_random_direction else jnp.sign(target)
            target = sign * jnp.radians(jnp.clip(magnitude, 1.0, 179.0))
        phase_key = None
        if cfg.disturbance.circle_phase == "random":  # static: a zero phase draws nothing, as before
            rng, phase_key = jax.random.split(rng)
        info = {
            "rng": rng,
            "time_s": jnp.zeros(()),
            "shape_id": self.shape_id(model),
            "target_angle_rad": target,
            "failed": jnp.zeros(()),
            "motion": perturbation.init_motion(cfg.disturbance, phase_key),
            "previous_action": jnp.zeros(ACTION_SIZE),
        }
        info.update(self._measure(data, obs_key, info["target_angle_rad"]))
        self._filter(info, first=True)
        zero = jnp.zeros(())
        metrics = self._metrics(info, {"angle": zero, "effort": zero, "shaping": zero}, zero)
        state = State(pipeline_state=data, obs=self._observation(data, info), reward=zero,
                      done=zero, metrics=metrics, info=info)
        if cfg.disturbance_draw == "one_row":   # static: every other config's reset is unchanged
            state = self.apply_experiment(state, *self._draw_one_row(state.info["rng"]))
        return state

    def _draw_one_row(self, rng: jax.Array) -> Tuple[jax.Array, jax.Array]:
        """(disturbance_gain [6], filter_stages [2]) of one env's drawn Tables 5-6 row
        (disturbance_draw "one_row"): a row of perturbation.SCALED_FIELDS or none, evenly; its
        level U(0, 1); for a noise row a filter case A (none), B (Kalman) or C (Kalman + low-pass)."""
        k_row, k_level, k_case = jax.random.split(jax.random.fold_in(rng, 0x5EED), 3)
        rows = len(perturbation.SCALED_FIELDS)
        row = jax.random.randint(k_row, (), 0, rows + 1)        # == rows: undisturbed
        gain = jnp.where(jnp.arange(rows) == row, jax.random.uniform(k_level), 0.0)
        noise_row = row >= perturbation.SCALED_FIELDS.index("location_noise_m")
        case = jnp.where(noise_row & (row < rows), jax.random.randint(k_case, (), 0, 3), 0)
        stages = jnp.stack([case >= 1, case >= 2]).astype(jnp.float32)
        return gain, stages

    def step_with(self, model, state: State, action: jax.Array) -> State:
        """One control step (ctrl_dt) of `scene.n_substeps` physics steps for one environment."""
        cfg = self.config
        ix = self.index
        data_before = state.pipeline_state
        info = dict(state.info)
        previous_action = info["previous_action"]
        action_finite = jnp.all(jnp.isfinite(action))
        # Arm channels up to the speed limit's command, the gripper to 1 (static: the default,
        # 1 everywhere, keeps its program).
        limit = 1.0 if cfg.arm_action_limit == 1.0 else jnp.asarray(cfg.action_limits, jnp.float32)
        action = jnp.where(jnp.isfinite(action), jnp.clip(action, -limit, limit), 0.0)

        ctrl = data_before.ctrl
        ctrl = ctrl.at[ix["arm_actuators"]].add(cfg.action_scale_rad * action[:6])
        ctrl = ctrl.at[ix["finger_actuators"]].add(FINGER_SPEED_M_PER_STEP * action[6])
        ctrl = jnp.clip(ctrl, self._ctrl_low, self._ctrl_high)
        data = data_before.replace(ctrl=ctrl)

        rng, motion_key, obs_key = jax.random.split(info["rng"], 3)
        time_s = info["time_s"] + cfg.scene.ctrl_dt_s
        disturbance = self._disturbance(info)
        if cfg.disturbance.moves_valve:  # static: scenes without motion pay nothing for it
            motion, offset_m, tilt_rad = perturbation.step_motion(
                info["motion"], motion_key, time_s, cfg.scene.ctrl_dt_s, disturbance)
            base = self._valve_base_body()
            data = data.replace(
                mocap_pos=(jnp.asarray(self.mj_model.body_pos[base]) + offset_m)[None],
                mocap_quat=perturbation.tilt_quat(tilt_rad)[None])
            info["motion"] = motion

        data = self.physics.step(model, data)

        qvel_ok = jnp.all(jnp.abs(data.qvel) < cfg.max_joint_speed_rad_s)
        finite = jnp.all(jnp.isfinite(data.qpos)) & jnp.all(jnp.isfinite(data.qvel))
        failed_now = ~(finite & qvel_ok & action_finite)
        # `done` stays set in an un-reset rollout (NetAIF), and brax's AutoReset clears it.
        frozen = failed_now | (state.done > 0)
        data = jax.tree_util.tree_map(lambda new, old: jnp.where(frozen, old, new), data, data_before)

        info["rng"] = rng
        info["time_s"] = time_s
        info["failed"] = jnp.maximum(info["failed"], failed_now.astype(jnp.float32))
        info["previous_action"] = action
        info.update(self._measure(data, obs_key, info["target_angle_rad"], disturbance))
        self._filter(info, first=False)
        reward, terms = self._reward(info, action, previous_action, data)
        reward = jnp.where(frozen, 0.0, reward)
        done = jnp.maximum(state.done, failed_now.astype(jnp.float32))
        # Keep keys wrappers added (brax's EvalWrapper puts 'reward' in at reset).
        metrics = {**state.metrics, **self._metrics(info, terms, failed_now.astype(jnp.float32))}
        return state.replace(pipeline_state=data, obs=self._observation(data, info), reward=reward,
                             done=done, metrics=metrics, info=info)

    def apply_experiment(self, state: State, disturbance_gain: jax.Array, filter_stages: jax.Array) -> State:
        """Per-env experiment values on a freshly reset state of one env (vmap for a batch).

        disturbance_gain [6]: factors in [0, 1] on the config's disturbance amplitudes, speeds
        and noise sds (perturbation.SCALED_FIELDS order); filter_stages [2]: Kalman on,
        low-pass on (as floats), overriding filter.kind. Stored in info["experiment"], read by
        every later step; the first observation is re-drawn with them (and the filter
        restarted from it). This lets one compiled program run a whole grid of disturbance
        levels and filter cases: the values are data, not config.
        """
        info = dict(state.info)
        info["experiment"] = {"disturbance_gain": jnp.asarray(disturbance_gain, jnp.float32),
                              "filter_stages": jnp.asarray(filter_stages, jnp.float32)}
        rng, obs_key = jax.random.split(info["rng"])
        info["rng"] = rng
        data = state.pipeline_state
        info.update(self._measure(data, obs_key, info["target_angle_rad"], self._disturbance(info)))
        self._filter(info, first=True)
        return state.replace(obs=self._observation(data, info), info=info)

    def grip_jacobian(self, model, data) -> jax.Array:
        """Jacobian [6, 6] of the grip site (rows: linear m, angular rad; columns: arm joints)."""
        return self.physics.grip_jacobian(data)

    # ----- pieces -------------------------------------------------------------------------
    def _valve_base_body(self) -> int:
        import mujoco
        return mujoco.mj_name2id(self.mj_model, mujoco.mjtObj.mjOBJ_BODY, "valve_base")

    def _disturbance(self, info):
        """The disturbance numbers of one env: the config's, or scaled by its experiment gains."""
        if "experiment" in info:  # static: present only after apply_experiment
            return perturbation.scaled(self.config.disturbance, info["experiment"]["disturbance_gain"])
        return self.config.disturbance

    def _filter(self, info: dict, first: bool) -> None:
        """Replaces info's observed pose by its filtered value (in place); keeps the raw one.

        Static: with filter.kind "none" and no experiment this adds nothing to the program.
        """
        cfg = self.config.filter
        if cfg.kind == "none" and "experiment" not in info:
            return
        raw = (info["observed_handle_pos_m"], info["observed_valve_angle_rad"], info["observed_valve_axis"])
        info["raw_observed_handle_pos_m"], info["raw_observed_valve_angle_rad"], info["raw_observed_valve_axis"] = raw
        if first:
            info["filter"] = filters.init(cfg, *raw)
            return
        stages = info["experiment"]["filter_stages"] if "experiment" in info else None
        info["filter"], filtered = filters.step(cfg, info["filter"], *raw, self.config.scene.ctrl_dt_s, stages)
        info["observed_handle_pos_m"], info["observed_valve_angle_rad"], info["observed_valve_axis"] = filtered

    def _measure(self, data, obs_key, target_angle_rad, disturbance=None) -> dict:
        """True and observed task quantities for one environment (what info carries)."""
        ix = self.index
        frames = self.physics.frames(data)
        valve_angle = data.qpos[ix["valve_qpos"]]
        handle_pos = frames.handle_pos_m
        valve_axis = frames.valve_axis
        obs_pos, obs_angle, obs_axis = perturbation.observe(
            obs_key, handle_pos, valve_angle, valve_axis,
            self.config.disturbance if disturbance is None else disturbance)
        return {
            "valve_angle_rad": valve_angle,
            "angle_error_deg": jnp.degrees(target_angle_rad - valve_angle),
            "handle_pos_m": handle_pos,
            "valve_axis": valve_axis,
            "grip_pos_m": frames.grip_pos_m,
            "grip_mat": frames.grip_mat,
            "finger_qpos_m": data.qpos[ix["finger_qpos"]],
            "observed_handle_pos_m": obs_pos,
            "observed_valve_angle_rad": obs_angle,
            "observed_valve_axis": obs_axis,
        }

    def _observation(self, data, info) -> jax.Array:
        ix = self.index
        obs = jnp.concatenate([
            data.qpos[ix["arm_qpos"]],
            data.qvel[ix["arm_qvel"]],
            info["finger_qpos_m"],
            info["grip_pos_m"],
            info["grip_mat"][:, 2],
            info["observed_handle_pos_m"],
            info["observed_valve_axis"],
            info["observed_valve_angle_rad"][None],
            info["target_angle_rad"][None],
            (info["target_angle_rad"] - info["observed_valve_angle_rad"])[None],
            info["previous_action"],
        ])
        return jnp.where(jnp.isfinite(obs), obs, 0.0)

    def _reward(self, info, action, previous_action, data):
        """(reward, {"angle", "effort", "shaping"} terms); reward = their sum, minus the reach
        distance in the `full` task for dense.

        dense: -|angle error| / |target| - effort. sparse (FetchReach-style, as in the paper's RL
        runs): -1 per step until within tolerance. shaped: the angle term with its near and
        success bonuses (angle_reward), the effort, and shaping = -(action-rate, arm joint
        velocity and grip-distance costs), which replaces the full task's reach term.
        """
        cfg = self.config
        angle_term = angle_reward(jnp.abs(info["angle_error_deg"]), cfg)
        zero = jnp.zeros((), jnp.float32)
        if cfg.reward == "sparse":
            return angle_term, {"angle": angle_term, "effort": zero, "shaping": zero}
        effort = -1e-3 * jnp.sum(action ** 2)
        shaping = zero
        grip_distance_m = jnp.linalg.norm(info["grip_pos_m"] - info["handle_pos_m"])
        if cfg.reward == "shaped":
            w = cfg.shaping
            shaping = -(w.action_rate_cost * jnp.sum((action - previous_action) ** 2)
                        + w.joint_velocity_cost * jnp.sum(data.qvel[self.index["arm_qvel"]] ** 2)
                        + w.grip_cost_per_m * grip_distance_m)
        reward = angle_term + effort + shaping
        if cfg.task == "full" and cfg.reward == "dense":
            reward = reward - 5.0 * grip_distance_m
        return reward, {"angle": angle_term, "effort": effort, "shaping": shaping}

    def _metrics(self, info, terms, failed_now) -> dict:
        error_deg = jnp.abs(info["angle_error_deg"])
        return {
            "angle_error_deg": error_deg,
            "success": (error_deg < self.config.success_tolerance_deg).astype(jnp.float32),
            "grip_distance_m": jnp.linalg.norm(info["grip_pos_m"] - info["handle_pos_m"]),
            "reward_angle": jnp.asarray(terms["angle"], jnp.float32),
            "reward_effort": jnp.asarray(terms["effort"], jnp.float32),
            "reward_shaping": jnp.asarray(terms["shaping"], jnp.float32),
            "failed": failed_now,
        }


def batched(env: ValveEnv, models, in_axes):
    """(reset(keys [B]) -> State[B], step(State[B], actions [B, 7]) -> State[B]) over per-env models."""
    reset = jax.vmap(env.reset_with, in_axes=(in_axes, 0))
    step = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))
    return (lambda keys: reset(models, keys)), (lambda states, actions: step(models, states, actions))
