"""One valve env on native MuJoCo with NumPy alone (no JAX): the deployment-side twin of
env.py's ValveEnv (same scene, reset, action mapping and observation), which drives the
exported NumPy controller in sim-to-sim checks (`netaif deploy-check`). Batched native
physics inside the compiled programs is ValveEnv's `backend="mujoco"` (physics.py), not this.

Everything here mirrors env.py (ValveEnv.reset_with / step_with / _observation) and
randomization.py (shapes, cases A/B/C) with NumPy and mujoco only: no JAX, no NetAIF.
Valve motion and sensor noise are not reproduced yet (refused with a clear error).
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
        if config.disturbance.moves_valve or config.disturbance.location_noise_m > 0 \
                or config.disturbance.orientation_noise_deg > 0:
            fail("disturbance", config.disturbance.__dict__,
                 "the native MuJoCo runner does not reproduce valve motion or sensor noise yet")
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
        self.factors = property_factors(np.random.default_rng(seed), cfg)
        self._apply_model(self.factors)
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
        mj.mj_forward(self.model, d)
        self.previous_action = np.zeros(ACTION_SIZE)
        self.failed = False
        self.time_s = 0.0
        return self.observation()

    def step(self, action: np.ndarray) -> np.ndarray:
        """One control step: action [7] in [-1, 1] -> ctrl deltas, n_substeps mj_step calls."""
        mj, cfg, ix, d = self._mujoco, self.config, self.index, self.data
        action = np.asarray(action, float)
        finite = np.isfinite(action)
        action = np.where(finite, np.clip(action, -1.0, 1.0), 0.0)
        if self.failed:
            self.previous_action = action
            return self.observation()
        saved = (d.qpos.copy(), d.qvel.copy(), d.act.copy(), d.ctrl.copy(), d.time)
        ctrl = d.ctrl.copy()
        ctrl[ix["arm_actuators"]] += cfg.action_scale_rad * action[:6]
        ctrl[ix["finger_actuators"]] += FINGER_SPEED_M_PER_STEP * action[6]
        d.ctrl[:] = np.clip(ctrl, self.ctrl_low, self.ctrl_high)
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
        return self.observation()

    @property
    def valve_angle_rad(self) -> float:
        return float(self.data.qpos[self.index["valve_qpos"]])

    @property
    def angle_error_deg(self) -> float:
        """target - valve angle, degrees (signed, as env.py's info['angle_error_deg'])."""
        return float(np.degrees(self.config.target_angle_rad - self.valve_angle_rad))

    def observation(self) -> np.ndarray:
        """The flat observation of env.OBSERVATION_FIELDS (no sensor noise)."""
        d, ix = self.data, self.index
        target = self.config.target_angle_rad
        angle = self.valve_angle_rad
        obs = np.concatenate([
            d.qpos[ix["arm_qpos"]], d.qvel[ix["arm_qvel"]], d.qpos[ix["finger_qpos"]],
            d.site_xpos[ix["grip_site"]], d.site_xmat[ix["grip_site"]].reshape(3, 3)[:, 2],
            d.site_xpos[ix["handle_site"]], d.xmat[ix["valve_body"]].reshape(3, 3)[:, 2],
            [angle, target, target - angle], self.previous_action])
        return np.where(np.isfinite(obs), obs, 0.0)
