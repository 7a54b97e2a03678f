"""One valve env on native MuJoCo with NumPy alone (no JAX): the deployment-side twin of
env.py's ValveEnv (same scene, reset, action mapping and observation), which drives the
exported NumPy controller in sim-to-sim checks (`netaif deploy-check`). Batched native
physics inside the compiled programs is ValveEnv's `backend="mujoco"` (physics.py), not this.

Everything here mirrors env.py (ValveEnv.reset_with / step_with / _observation) and
randomization.py (shapes, cases A/B/C), perturbation.py (valve motion, sensor noise) and
filters.py (Kalman, low-pass) with NumPy and mujoco only: no JAX, no NetAIF. Random draws come
from a NumPy Generator, so a seed gives other valves, walks and noise than JAX's stream does:
the two paths agree in distribution (a test compares their accuracy), not draw by draw.
"""

from __future__ import annotations

import time
from typing import Optional

import numpy as np

from envs.config_util import fail
from envs.valve import scene
from envs.valve.config import SHAPES, ValveConfig
from envs.valve.randomization import CASE_PROPERTIES, FACTOR_FLOOR, PROPERTIES

ACTION_SIZE = 7
FINGER_SPEED_M_PER_STEP = 0.002  # = env.FINGER_SPEED_M_PER_STEP (env.py imports jax, so not imported)
RAMP_S = 2.0                     # = perturbation.RAMP_S (perturbation.py imports jax)
INITIAL_RATE_VARIANCE = 1.0      # = filters.INITIAL_RATE_VARIANCE
DEG = np.pi / 180.0


def _unit(v: np.ndarray) -> np.ndarray:
    return v / max(float(np.linalg.norm(v)), 1e-9)


class Disturbance:
    """perturbation.step_motion / observe and filters.init / step for one env, in NumPy.

    `config` is the env's ValveConfig (its disturbance and filter); every number and formula
    is the JAX one (float64 here; the JAX path is float32).
    """

    def __init__(self, config: ValveConfig):
        self.cfg = config.disturbance
        self.filter = config.filter
        self.dt_s = config.scene.ctrl_dt_s
        f = self.filter
        self.measurement_sd = np.asarray([f.position_measurement_sd_m] * 3 + [f.orientation_measurement_sd_deg * DEG] * 4)
        self.accel_sd = np.asarray([f.position_accel_sd_m_s2] * 3 + [f.orientation_accel_sd_deg_s2 * DEG] * 4)
        self.lowpass_alpha = 1.0 - np.exp(-2.0 * np.pi * f.cutoff_hz * self.dt_s)   # filters.lowpass_alpha
        self.reset(np.random.default_rng(0))

    def reset(self, rng: np.random.Generator) -> None:
        self.rng = rng
        self.walk_location_m = np.zeros(3)
        self.walk_tilt_rad = np.zeros(2)
        self.walk_location_direction = np.zeros(3)   # persistent walk only (walk_persistence_s > 0)
        self.walk_tilt_direction = np.zeros(2)
        # perturbation.init_motion: the circles' start phase (rad), drawn only when asked for
        self.circle_phase_rad = rng.uniform(0.0, 2.0 * np.pi) if self.cfg.circle_phase == "random" else 0.0
        self.kalman = None

    def motion(self, time_s: float):
        """perturbation.step_motion: (location offset m [3], tilt rad [2]) at time_s."""
        c = self.cfg
        if c.walk_persistence_s > 0:   # perturbation._turn
            def turn(direction):
                if not np.any(direction):
                    return _unit(self.rng.standard_normal(direction.shape))
                return _unit(direction + np.sqrt(2 * self.dt_s / c.walk_persistence_s)
                             * self.rng.standard_normal(direction.shape))
            self.walk_location_direction = turn(self.walk_location_direction)
            self.walk_tilt_direction = turn(self.walk_tilt_direction)
            loc_dir, tilt_dir = self.walk_location_direction, self.walk_tilt_direction
        else:
            loc_dir, tilt_dir = _unit(self.rng.standard_normal(3)), _unit(self.rng.standard_normal(2))
        self.walk_location_m = self.walk_location_m + c.location_walk_speed_m_s * self.dt_s * loc_dir
        self.walk_tilt_rad = self.walk_tilt_rad + c.orientation_walk_speed_deg_s * DEG * self.dt_s * tilt_dir
        omega = 2.0 * np.pi * c.circle_frequency_hz
        ramp = min(max(time_s / RAMP_S, 0.0), 1.0)
        through = 1.0 if c.circle_convention == "through_start" else 0.0
        phase = self.circle_phase_rad
        cos_t, sin_t = np.cos(omega * time_s + phase), np.sin(omega * time_s + phase)
        circle = np.asarray([cos_t - through * np.cos(phase), sin_t - through * np.sin(phase)])
        location = self.walk_location_m + np.concatenate([c.location_circle_amplitude_m * ramp * circle, [0.0]])
        tilt = self.walk_tilt_rad + c.orientation_circle_amplitude_deg * DEG * ramp * np.asarray(
            [sin_t - through * np.sin(phase), through * np.cos(phase) - cos_t])
        return location, tilt

    @staticmethod
    def tilt_quat(tilt_rad: np.ndarray) -> np.ndarray:
        """perturbation.tilt_quat: (w, x, y, z) of the rotation by (tilt_x, tilt_y, 0)."""
        rotvec = np.concatenate([tilt_rad, [0.0]])
        angle = float(np.linalg.norm(rotvec))
        axis = rotvec / max(angle, 1e-12)
        return np.concatenate([[np.cos(angle / 2)], np.sin(angle / 2) * axis])

    def observe(self, handle_pos_m, valve_angle_rad, valve_axis):
        """perturbation.observe, then the filter (filters.init on the first call, else step)."""
        c = self.cfg
        if c.location_noise_m > 0 or c.orientation_noise_deg > 0:
            sigma = c.orientation_noise_deg * DEG
            handle_pos_m = handle_pos_m + c.location_noise_m * self.rng.standard_normal(3)
            valve_angle_rad = valve_angle_rad + sigma * self.rng.standard_normal()
            valve_axis = valve_axis + sigma * self.rng.standard_normal(3)
        z = np.concatenate([handle_pos_m, [valve_angle_rad], _unit(valve_axis)])
        if self.filter.kind == "none":
            return z[:3], float(z[3]), _unit(z[4:])
        if self.kalman is None:   # filters.init: the first observation, zero rate
            cov = np.zeros((7, 2, 2))
            cov[:, 0, 0] = self.measurement_sd ** 2
            cov[:, 1, 1] = INITIAL_RATE_VARIANCE
            self.kalman = [z.copy(), np.zeros(7), cov]
            self.lowpass = z.copy()
            return z[:3], float(z[3]), _unit(z[4:])
        value, rate, cov = self.kalman   # filters.kalman_step
        dt, q, r = self.dt_s, self.accel_sd ** 2, self.measurement_sd ** 2
        value = value + dt * rate
        p00, p01, p11 = cov[:, 0, 0], cov[:, 0, 1], cov[:, 1, 1]
        p00 = p00 + 2 * dt * p01 + dt * dt * p11 + q * dt ** 3 / 3
        p01 = p01 + dt * p11 + q * dt ** 2 / 2
        p11 = p11 + q * dt
        innovation = z - value
        k0, k1 = p00 / (p00 + r), p01 / (p00 + r)
        value, rate = value + k0 * innovation, rate + k1 * innovation
        cov = np.stack([np.stack([(1 - k0) * p00, (1 - k0) * p01], -1), np.stack([(1 - k0) * p01, p11 - k1 * p01], -1)], -2)
        self.kalman = [value, rate, cov]
        first = value if self.filter.kind in ("kalman", "kalman+lowpass") else z
        self.lowpass = self.lowpass + self.lowpass_alpha * (first - self.lowpass)
        out = self.lowpass if self.filter.kind == "kalman+lowpass" else first
        return out[:3], float(out[3]), _unit(out[4:])


def property_factors(rng: np.random.Generator, config: ValveConfig) -> dict:
    """randomization.property_factors with a NumPy stream: same distributions, other draws."""
    d = config.deviation
    factors = {name: (rng.uniform(1.0 - d, 1.0 + d) if name in CASE_PROPERTIES[config.case] else 1.0)
               for name in PROPERTIES}
    if config.case == "C":
        factors["friction"] *= 1.0 - d
    return {name: max(f, FACTOR_FLOOR) for name, f in factors.items()}


class NativeValve:
    """One valve environment on mujoco.MjModel/MjData. reset(seed) -> obs; step(action) -> obs."""

    def __init__(self, config: ValveConfig, shape: Optional[str] = None):
        import mujoco
        self._mujoco = mujoco
        shape = shape or config.shape
        if shape not in SHAPES:
            fail("shape", shape, f"the native runner needs one handle shape: one of {', '.join(SHAPES)}")
        self.config = config
        self.shape_id = SHAPES.index(shape)
        self.model = scene.build_model(config)
        self.index = scene.ids(self.model)
        self._defaults = {name: getattr(self.model, name).copy() for name in (
            "geom_pos", "geom_friction", "body_mass", "body_inertia", "dof_damping", "dof_frictionloss",
            "actuator_gainprm", "actuator_biasprm", "actuator_forcerange")}
        self.data = mujoco.MjData(self.model)
        self.grasp_qpos = scene.grasp_qpos(config)
        self.home_qpos = scene.home_qpos()
        self.ctrl_low = self.model.actuator_ctrlrange[:, 0].copy()
        self.ctrl_high = self.model.actuator_ctrlrange[:, 1].copy()
        self.physics_step_s = []
        self.factors = {}
        self.disturbance = Disturbance(config)
        self.valve_base = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_BODY, "valve_base")
        self.valve_mocap = int(self.model.body_mocapid[self.valve_base])
        self.valve_base_pos = self.model.body_pos[self.valve_base].copy()

    def _apply_model(self, factors: dict) -> None:
        """Shape parking and case factors on the model, as randomization.randomize does per env."""
        m, ix, d = self.model, self.index, self._defaults
        for name, value in d.items():
            getattr(m, name)[...] = value
        handles = ix["handle_geoms"]
        m.geom_pos[handles, 2] = d["geom_pos"][handles, 2] + (np.arange(len(SHAPES)) != self.shape_id) * scene.PARK_OFFSET_M
        m.geom_friction[handles, 0] *= factors["friction"]
        m.geom_friction[ix["pad_geoms"], 0] *= factors["friction"]
        m.body_mass[ix["valve_body"]] *= factors["valve_mass"]
        m.body_inertia[ix["valve_body"]] *= factors["valve_mass"]
        m.dof_damping[ix["valve_dof"]] *= factors["valve_damping"]
        m.dof_frictionloss[ix["valve_dof"]] *= factors["valve_frictionloss"]
        arm = ix["arm_actuators"]
        s = factors["motor_strength"]
        m.actuator_gainprm[arm, 0] *= s
        m.actuator_biasprm[arm, 1] *= s
        m.actuator_biasprm[arm, 2] *= s
        m.actuator_forcerange[arm] *= s

    def reset(self, seed: int = 0) -> np.ndarray:
        """A new episode (case factors drawn from `seed`); returns the observation [45]."""
        mj, cfg, ix = self._mujoco, self.config, self.index
        rng = np.random.default_rng(seed)
        self.factors = property_factors(rng, cfg)
        self._apply_model(self.factors)
        self.disturbance.reset(rng)   # walks and noise draw from the episode's own stream
        mj.mj_resetData(self.model, self.data)
        d = self.data
        if cfg.task == "turn":  # grasped, as env.py's reset_with
            arm_q, finger_q, finger_ctrl = self.grasp_qpos, cfg.scene.handle_half_width_m, scene.CLOSED_FINGER_CTRL
        else:
            arm_q, finger_q, finger_ctrl = self.home_qpos, cfg.scene.finger_open_m, cfg.scene.finger_open_m
        d.qpos[ix["arm_qpos"]] = arm_q
        d.qpos[ix["finger_qpos"]] = finger_q
        d.ctrl[:] = 0.0
        d.ctrl[ix["arm_actuators"]] = arm_q
        d.ctrl[ix["finger_actuators"]] = finger_ctrl
        if self.valve_mocap >= 0:
            d.mocap_pos[self.valve_mocap] = self.valve_base_pos
            d.mocap_quat[self.valve_mocap] = self.model.body_quat[self.valve_base]
        mj.mj_forward(self.model, d)
        self.previous_action = np.zeros(ACTION_SIZE)
        self.failed = False
        self.time_s = 0.0
        self._observe()
        return self.observation()

    def step(self, action: np.ndarray) -> np.ndarray:
        """One control step: action [7] (arm channels up to config.arm_action_limit, the gripper's
        to 1) -> ctrl deltas, n_substeps mj_step calls."""
        mj, cfg, ix, d = self._mujoco, self.config, self.index, self.data
        action = np.asarray(action, float)
        finite = np.isfinite(action)
        limit = np.asarray(cfg.action_limits)   # env.step_with's clip
        action = np.where(finite, np.clip(action, -limit, limit), 0.0)
        if self.failed:
            self.previous_action = action
            return self.observation()
        saved = (d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(), d.time)
        ctrl = d.ctrl.copy()
        ctrl[ix["arm_actuators"]] += cfg.action_scale_rad * action[:6]
        ctrl[ix["finger_actuators"]] += FINGER_SPEED_M_PER_STEP * action[6]
        d.ctrl[:] = np.clip(ctrl, self.ctrl_low, self.ctrl_high)
        if cfg.disturbance.moves_valve:   # env.step_with: the valve base moves before the physics
            offset_m, tilt_rad = self.disturbance.motion(self.time_s + cfg.scene.ctrl_dt_s)
            d.mocap_pos[self.valve_mocap] = self.valve_base_pos + offset_m
            d.mocap_quat[self.valve_mocap] = Disturbance.tilt_quat(tilt_rad)
        for _ in range(cfg.scene.n_substeps):
            start = time.perf_counter()
            mj.mj_step(self.model, d)
            self.physics_step_s.append(time.perf_counter() - start)
        ok = np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)) \
            and np.all(np.abs(d.qvel) < cfg.max_joint_speed_rad_s) and finite.all()
        if not ok:  # as env.py: keep the last finite state and mark the episode failed
            d.qpos[:], d.qvel[:], d.act[:], d.ctrl[:], d.time = saved
            mj.mj_forward(self.model, d)
            self.failed = True
        self.time_s += cfg.scene.ctrl_dt_s
        self.previous_action = action
        self._observe()
        return self.observation()

    @property
    def valve_angle_rad(self) -> float:
        return float(self.data.qpos[self.index["valve_qpos"]])

    @property
    def angle_error_deg(self) -> float:
        """target - valve angle, degrees (signed, as env.py's info['angle_error_deg'])."""
        return float(np.degrees(self.config.target_angle_rad - self.valve_angle_rad))

    def _observe(self) -> None:
        """The observed valve pose after this step: noisy and filtered as the env's config says."""
        d, ix = self.data, self.index
        self.observed = self.disturbance.observe(d.site_xpos[ix["handle_site"]].copy(), self.valve_angle_rad,
                                                 d.xmat[ix["valve_body"]].reshape(3, 3)[:, 2].copy())

    def observation(self) -> np.ndarray:
        """The flat observation of env.OBSERVATION_FIELDS (the valve pose as observed)."""
        d, ix = self.data, self.index
        target = self.config.target_angle_rad
        handle, angle, axis = self.observed
        obs = np.concatenate([
            d.qpos[ix["arm_qpos"]], d.qvel[ix["arm_qvel"]], d.qpos[ix["finger_qpos"]],
            d.site_xpos[ix["grip_site"]], d.site_xmat[ix["grip_site"]].reshape(3, 3)[:, 2],
            handle, axis, [angle, target, target - angle], self.previous_action])
        return np.where(np.isfinite(obs), obs, 0.0)
