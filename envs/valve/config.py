"""Every default of the valve-turning environment, in one frozen, JSON round-tripping config.

A config is validated when it is built, so a wrong value fails here, long before any MJX
compile, with a message naming the field, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
from typing import Optional, Tuple

from envs.config_util import (check_choice, check_positive_int, check_range, fail, from_dict,
                              from_json, replace, to_dict, to_json)

SHAPES: Tuple[str, ...] = ("square", "triangle", "circle")
SHAPE_CHOICES: Tuple[str, ...] = SHAPES + ("mixed",)  # "mixed": shapes cycle across the batch
TASKS: Tuple[str, ...] = ("turn", "full")
CASES: Tuple[str, ...] = ("default", "A", "B", "C")
DIRECTIONS: Tuple[str, ...] = ("clockwise", "counterclockwise")
CONES: Tuple[str, ...] = ("elliptic", "pyramidal")
# The round handle's collision geom. MJX 4.1's capsule-cylinder contact is wrong for a
# squeezed cylinder (docs/backends/README.md); capsule-capsule is one contact on the
# segments' closest points, as native MuJoCo gives for either.
CIRCLE_GEOMS: Tuple[str, ...] = ("cylinder", "capsule")
REWARDS: Tuple[str, ...] = ("dense", "shaped", "sparse")
FILTERS: Tuple[str, ...] = ("none", "kalman", "kalman+lowpass")  # paper Table 6 cases A, B, C
DISTURBANCE_DRAWS: Tuple[str, ...] = ("none", "one_row")
# Physics implementation behind the env (envs/valve/physics.py): MJX's JAX pipeline, the
# native MuJoCo C engine (through mujoco.rollout), or "auto": MJX on an accelerator, native
# MuJoCo on a CPU. Runs record the resolved name.
BACKENDS: Tuple[str, ...] = ("auto", "mjx", "mujoco")


# Named solver and time-step settings of the MJX scene. Never edit one: a preset is what
# makes an earlier number reproducible. Add a new one instead (BENCHMARKS.md, "Physics presets").
PHYSICS_PRESETS = {
    # Until 2026-12-15 the only setting: 10 Newton / 10 line-search iterations, elliptic
    # cones with impratio 10, two 5 ms substeps per 10 ms control step.
    "legacy-10-iterations": {"sim_dt_s": 0.005, "solver_iterations": 10, "ls_iterations": 10,
                             "solver_tolerance": 1e-8, "cone": "elliptic", "impratio": 10.0},
    # Opt-in, faster: fewer iterations, same contact model and time step (BENCHMARKS.md,
    # "Physics presets"):
    # at 4 or 5 Newton iterations NetAIF's moving triangle grasps slip off, at 3 a held circle
    # creeps 23 deg in 10 s with no command.
    "newton-8": {"sim_dt_s": 0.005, "solver_iterations": 8, "ls_iterations": 8,
                 "solver_tolerance": 1e-8, "cone": "elliptic", "impratio": 10.0},
    "newton-6": {"sim_dt_s": 0.005, "solver_iterations": 6, "ls_iterations": 6,
                 "solver_tolerance": 1e-8, "cone": "elliptic", "impratio": 10.0},
}
# The default stays the legacy setting: newton-8 holds every honesty test on the CPU but
# changes the sim-to-sim result (tests/test_deploy.py: the exported controller, converged in
# MJX, ends 3.6-7.8 deg off in native MuJoCo), and no GPU run at scale has compared them yet.
DEFAULT_PHYSICS_PRESET = "legacy-10-iterations"
PRESET_FIELDS: Tuple[str, ...] = ("sim_dt_s", "solver_iterations", "ls_iterations", "solver_tolerance", "cone",
                                  "impratio")


@dataclasses.dataclass(frozen=True)
class SceneConfig:
    """Geometry of the generated MJCF (metres, radians, kilograms)."""

    handle_half_width_m: float = 0.02   # square half-side = circle radius = triangle half-extent across the grip
    handle_half_height_m: float = 0.015
    valve_pos_m: Tuple[float, float, float] = (0.30, 0.0, 0.12)  # hinge base, in the arm base frame
    finger_radius_m: float = 0.008       # capsule finger pads: MJX collides capsules with box, mesh and cylinder
    finger_half_length_m: float = 0.015
    finger_open_m: float = 0.04          # travel of each finger from closed (0) to fully open
    gripper_kp: float = 1000.0           # N/m; squeeze force = kp * handle half-width, clipped by grip_force_n
    grip_force_n: float = 20.0
    # The circle handle's geom: "capsule" (radius = handle_half_width_m, cylindrical half-height
    # handle_half_height_m, rounded caps of that radius above and below) or "cylinder" (the same
    # side, a flat top). Its side, where the pads squeeze it, is the same either way. Capsule
    # since 2026-12-18 (issue 33, docs/backends/README.md): MJX collides capsule-capsule right
    # and capsule-cylinder wrong, and native MuJoCo gives the same numbers for both.
    circle_geom: str = "capsule"
    # The circle's own contact softness (MuJoCo's solref = (timeconst_s, dampratio) and
    # solimp = (dmin, dmax, width_m)). None keeps the handle class's 0.01 1 / 0.95 0.99 0.001,
    # shared by every handle and pad. Set, the circle geom gets priority 1, so its contacts
    # with the pads use these numbers and the square's and triangle's stay as they are.
    circle_solref: Optional[Tuple[float, float]] = None
    circle_solimp: Optional[Tuple[float, float, float]] = None
    ctrl_dt_s: float = 0.01
    # The solver and time step come from a named preset (PHYSICS_PRESETS); None takes the
    # preset's value, and a built config holds the resolved numbers, so config.json records
    # them. To choose them yourself, set physics_preset="custom".
    physics_preset: str = DEFAULT_PHYSICS_PRESET
    sim_dt_s: Optional[float] = None
    solver_iterations: Optional[int] = None
    ls_iterations: Optional[int] = None
    solver_tolerance: Optional[float] = None
    cone: Optional[str] = None
    impratio: Optional[float] = None

    # replace(physics_preset=...) re-resolves these unless the same call sets them
    # (envs/config_util.py reads the three class attributes below).
    _preset_field = "physics_preset"
    _preset_fields = PRESET_FIELDS
    # A scene dict with solver numbers but no preset was written before presets (2026-12-15):
    # it loads as the setting it ran under.
    _preset_before_presets = "legacy-10-iterations"
    # A scene a run wrote (every one holds solver_iterations) before circle_geom existed ran
    # with the cylinder circle: it loads as that (envs/config_util.from_dict).
    _written_marker = "solver_iterations"
    _values_before_fields = {"circle_geom": "cylinder"}

    def __post_init__(self):
        check_range("scene.handle_half_width_m", self.handle_half_width_m, 0.005, 0.035)
        check_range("scene.handle_half_height_m", self.handle_half_height_m, 0.005, 0.05)
        if len(self.valve_pos_m) != 3:
            fail("scene.valve_pos_m", self.valve_pos_m, "must be three numbers (x, y, z) in metres")
        check_range("scene.finger_radius_m", self.finger_radius_m, 0.002, 0.02)
        check_range("scene.finger_open_m", self.finger_open_m, self.handle_half_width_m + 0.005, 0.08)
        check_range("scene.gripper_kp", self.gripper_kp, 0.0, low_inclusive=False)
        check_range("scene.grip_force_n", self.grip_force_n, 0.0, low_inclusive=False)
        check_choice("scene.circle_geom", self.circle_geom, CIRCLE_GEOMS)
        if self.circle_solref is not None:
            if len(self.circle_solref) != 2:
                fail("scene.circle_solref", self.circle_solref, "must be two numbers (timeconst_s, dampratio) or None")
            check_range("scene.circle_solref[0]", self.circle_solref[0], 0.0, 1.0, low_inclusive=False)
            check_range("scene.circle_solref[1]", self.circle_solref[1], 0.0, 10.0, low_inclusive=False)
        if self.circle_solimp is not None:
            if len(self.circle_solimp) != 3:
                fail("scene.circle_solimp", self.circle_solimp, "must be three numbers (dmin, dmax, width_m) or None")
            check_range("scene.circle_solimp[0]", self.circle_solimp[0], 0.0, 1.0, low_inclusive=False, high_inclusive=False)
            check_range("scene.circle_solimp[1]", self.circle_solimp[1], 0.0, 1.0, low_inclusive=False, high_inclusive=False)
            check_range("scene.circle_solimp[2]", self.circle_solimp[2], 0.0, 0.1, low_inclusive=False)
        self._resolve_preset()
        check_range("scene.sim_dt_s", self.sim_dt_s, 1e-4, 0.02)
        check_range("scene.ctrl_dt_s", self.ctrl_dt_s, self.sim_dt_s, 0.2)
        ratio = self.ctrl_dt_s / self.sim_dt_s
        if abs(ratio - round(ratio)) > 1e-6:
            fail("scene.ctrl_dt_s", self.ctrl_dt_s, f"must be an integer multiple of sim_dt_s={self.sim_dt_s}")
        check_positive_int("scene.solver_iterations", self.solver_iterations)
        check_positive_int("scene.ls_iterations", self.ls_iterations)
        check_choice("scene.cone", self.cone, CONES)
        check_range("scene.impratio", self.impratio, 1.0, 100.0)
        check_range("scene.solver_tolerance", self.solver_tolerance, 0.0, 1e-2)

    def _resolve_preset(self) -> None:
        check_choice("scene.physics_preset", self.physics_preset, tuple(PHYSICS_PRESETS) + ("custom",))
        base = PHYSICS_PRESETS[DEFAULT_PHYSICS_PRESET if self.physics_preset == "custom" else self.physics_preset]
        for name in PRESET_FIELDS:
            value = getattr(self, name)
            if value is None:
                object.__setattr__(self, name, base[name])   # frozen: resolving is part of construction
            elif self.physics_preset != "custom" and value != base[name]:
                fail(f"scene.{name}", value, f"is set by scene.physics_preset={self.physics_preset!r} to "
                     f"{base[name]!r}; leave it out, or set scene.physics_preset='custom' to choose it")

    @property
    def n_substeps(self) -> int:
        return int(round(self.ctrl_dt_s / self.sim_dt_s))


@dataclasses.dataclass(frozen=True)
class PhysicsConfig:
    """Default physical properties; the randomization cases scale these per environment."""

    friction: float = 1.0                 # sliding friction coefficient of finger pads and handles
    valve_mass_kg: float = 0.5
    valve_damping_nms: float = 0.1        # rotational damping, N*m*s/rad
    valve_frictionloss_nm: float = 0.05   # dry resistance of the valve hinge, N*m
    motor_strength: float = 1.0           # scales arm actuator gains and torque limits

    def __post_init__(self):
        check_range("physics.friction", self.friction, 0.0, 5.0, low_inclusive=False)
        check_range("physics.valve_mass_kg", self.valve_mass_kg, 0.0, 50.0, low_inclusive=False)
        check_range("physics.valve_damping_nms", self.valve_damping_nms, 0.0, 10.0)
        check_range("physics.valve_frictionloss_nm", self.valve_frictionloss_nm, 0.0, 10.0)
        check_range("physics.motor_strength", self.motor_strength, 0.0, 10.0, low_inclusive=False)


CIRCLE_CONVENTIONS = ("through_start", "centred")
CIRCLE_PHASES = ("zero", "random")


@dataclasses.dataclass(frozen=True)
class DisturbanceConfig:
    """Valve motion and sensor noise (paper Tables 5-6). Zero means off."""

    location_circle_amplitude_m: float = 0.0     # valve base moves on a horizontal circle
    orientation_circle_amplitude_deg: float = 0.0  # valve axis precesses on a cone
    circle_frequency_hz: float = 0.1
    location_walk_speed_m_s: float = 0.0          # random walk of the valve base
    orientation_walk_speed_deg_s: float = 0.0     # random walk of the valve axis tilt
    location_noise_m: float = 0.0                 # Gaussian sd on the observed valve position
    orientation_noise_deg: float = 0.0            # Gaussian sd on the observed valve angle and tilt
    # The paper gives each motion one number ("circular 5 cm at 0.1 Hz", "random walk 0.2 m/s"),
    # not its shape; two readings each (docs/robustness/README.md quotes its words):
    # circle_convention: "through_start", a circle of radius amplitude through the start pose (the
    # largest deviation is twice the amplitude), or "centred", a circle of radius amplitude about
    # the start pose (the largest deviation is the amplitude; the 2 s ramp spirals out to it).
    circle_convention: str = "through_start"
    # circle_phase: where on its circle an episode's valve starts. "zero": the same point every
    # episode, so a circle row without sensor noise is one deterministic episode per network and
    # shape (its 256 envs are copies); "random": each episode draws its start phase U(0, 2 pi) at
    # reset, so the row's envs are distinct episodes of the same motion (issue 47: a row's n).
    circle_phase: str = "zero"
    # walk_persistence_s: 0, a fresh random direction every control step (a jitter whose net drift
    # is small), or > 0, a direction that itself turns as a random walk with this correlation time
    # (s): the valve drifts at the walk's speed, changing course over about this long.
    walk_persistence_s: float = 0.0

    def __post_init__(self):
        for f in dataclasses.fields(self):
            if f.name not in ("circle_convention", "circle_phase"):
                check_range(f"disturbance.{f.name}", getattr(self, f.name), 0.0)
        check_choice("disturbance.circle_convention", self.circle_convention, CIRCLE_CONVENTIONS)
        check_choice("disturbance.circle_phase", self.circle_phase, CIRCLE_PHASES)
        check_range("disturbance.location_circle_amplitude_m", self.location_circle_amplitude_m, 0.0, 0.5)
        check_range("disturbance.orientation_circle_amplitude_deg", self.orientation_circle_amplitude_deg, 0.0, 60.0)

    @property
    def moves_valve(self) -> bool:
        return (self.location_circle_amplitude_m > 0 or self.orientation_circle_amplitude_deg > 0
                or self.location_walk_speed_m_s > 0 or self.orientation_walk_speed_deg_s > 0)


@dataclasses.dataclass(frozen=True)
class FilterConfig:
    """Filtering of the observed valve pose (paper Table 6; envs/valve/filters.py).

    kind: "none" (case A), "kalman" (case B: constant-velocity Kalman filter per channel) or
    "kalman+lowpass" (case C: its output through a first-order low-pass filter). The noise
    figures are what the Kalman filter *assumes*, not the sensor noise the env adds
    (disturbance.*_noise_*): a filter is tuned once and then meets whatever noise comes.
    """

    kind: str = "none"
    position_measurement_sd_m: float = 0.01        # assumed sd of the observed handle position
    position_accel_sd_m_s2: float = 0.1            # white-acceleration density of the valve's motion
    orientation_measurement_sd_deg: float = 5.0    # assumed sd of the observed angle and axis
    orientation_accel_sd_deg_s2: float = 20.0
    cutoff_hz: float = 1.0                         # low-pass cutoff (discretized with scene.ctrl_dt_s)

    def __post_init__(self):
        check_choice("filter.kind", self.kind, FILTERS)
        for name in ("position_measurement_sd_m", "position_accel_sd_m_s2", "orientation_measurement_sd_deg",
                     "orientation_accel_sd_deg_s2"):
            check_range(f"filter.{name}", getattr(self, name), 0.0, low_inclusive=False)
        check_range("filter.cutoff_hz", self.cutoff_hz, 0.0, low_inclusive=False)


@dataclasses.dataclass(frozen=True)
class ShapingConfig:
    """Weights of reward="shaped", after ROBEL's D'Claw Turn and MuJoCo Playground's manipulation
    rewards: the dense angle term plus bonuses near and inside the goal, and costs on jerky
    actions, fast joints and a gripper that leaves the handle. Per control step."""

    near_bonus: float = 0.5            # + near_bonus * (1 - tanh(|error| / near_scale_deg))
    near_scale_deg: float = 3.0
    success_bonus: float = 1.0         # + inside success_tolerance_deg
    action_rate_cost: float = 0.02     # - cost * |action - previous action|^2 (actions in [-1, 1])
    joint_velocity_cost: float = 0.01  # - cost * |arm joint velocities|^2, (rad/s)^2
    grip_cost_per_m: float = 20.0      # - cost * |grip site - handle| in metres: 1 cm off costs 0.2

    def __post_init__(self):
        for f in dataclasses.fields(self):
            check_range(f"shaping.{f.name}", getattr(self, f.name), 0.0)
        check_range("shaping.near_scale_deg", self.near_scale_deg, 0.0, 90.0, low_inclusive=False)


@dataclasses.dataclass(frozen=True)
class ValveConfig:
    """The valve-turning environment: task, goal, shapes, randomization case and disturbances."""

    backend: str = "auto"                  # "mjx", "mujoco" (native C engine) or "auto" (see BACKENDS)
    task: str = "turn"                     # "turn": starts grasped (paper's simplified task); "full": reach, grasp, turn
    shape: str = "square"                  # one of SHAPES, or "mixed" to cycle all three across the batch
    target_deg: float = 45.0               # magnitude of the goal rotation
    direction: str = "clockwise"           # seen from above, looking down the valve axis
    # Goal randomization (an RL training option; 0 everywhere else): each reset draws the goal's
    # magnitude uniformly from target_deg +- target_spread_deg, clipped to [1, 179] deg, in
    # `direction`. A goal-conditioned policy then sees states near many goals in one episode
    # count, not only near the one it is judged on.
    target_spread_deg: float = 0.0
    # Also draw the goal's direction (clockwise or counterclockwise, even odds) at each reset:
    # the initial error then has either sign, so a policy must read the error's sign to turn.
    target_random_direction: bool = False
    case: str = "default"                  # "default", "A" (all physics random), "B" (motor torque), "C" (less friction)
    deviation: float = 0.0                 # fraction of the default each case deviates by (0.75 in Tables 3-4)
    episode_length: int = 1000             # control steps before a time-out
    # Largest joint-target change per control step per unit action: 0.5 rad/s at 100 Hz,
    # well inside the Lite6's 3.1 rad/s. At 2 rad/s a random controller flings the arm off
    # the handle before any test can catch it (measured with NetAIF).
    action_scale_rad: float = 0.005
    # The arm's joint-speed limit, apart from the action scale (rad/s). 0: the action scale's own
    # cap, action_scale_rad / ctrl_dt_s (0.5 rad/s), actions clipped to [-1, 1] (the online
    # learner's: a random redraw cannot fling the arm). > 0: arm actions are clipped to
    # +-(limit x ctrl_dt_s / action_scale_rad) instead, so a command below 1 moves the target
    # exactly as before (the loop gain is unchanged) and a larger one moves it faster, up to
    # this speed: what a trained controller may deploy under (the Lite6 moves 3.1 rad/s).
    # A policy whose actions are bounded to [-1, 1] (brax's tanh) is unchanged by it.
    arm_speed_limit_rad_s: float = 0.0
    reward: str = "dense"
    success_tolerance_deg: float = 0.5
    max_joint_speed_rad_s: float = 50.0    # a state faster than this is a physics blow-up, marked failed
    scene: SceneConfig = dataclasses.field(default_factory=SceneConfig)
    physics: PhysicsConfig = dataclasses.field(default_factory=PhysicsConfig)
    disturbance: DisturbanceConfig = dataclasses.field(default_factory=DisturbanceConfig)
    filter: FilterConfig = dataclasses.field(default_factory=FilterConfig)
    shaping: ShapingConfig = dataclasses.field(default_factory=ShapingConfig)   # read when reward="shaped"
    # An RL training option (a disturbance-trained policy; "none" everywhere else): "one_row"
    # has every reset draw one of Tables 5-6's disturbances for its env, or none (seven even
    # choices: the six of perturbation.SCALED_FIELDS and none), at a level drawn U(0, 1) of the
    # config's (disturbance.* holds each row's largest level), and for a noise row a filter case
    # A, B or C at even odds (the filter's settings are filter.*). As per-env experiment values
    # (apply_experiment), so one compiled program trains on the mixture.
    disturbance_draw: str = "none"

    def __post_init__(self):
        check_choice("backend", self.backend, BACKENDS)
        check_choice("task", self.task, TASKS)
        check_choice("shape", self.shape, SHAPE_CHOICES)
        check_range("target_deg", self.target_deg, 0.0, 180.0, low_inclusive=False)
        check_choice("direction", self.direction, DIRECTIONS)
        check_range("target_spread_deg", self.target_spread_deg, 0.0, 90.0)
        if not isinstance(self.target_random_direction, bool):
            fail("target_random_direction", self.target_random_direction, "must be true or false")
        check_choice("case", self.case, CASES)
        check_choice("disturbance_draw", self.disturbance_draw, DISTURBANCE_DRAWS)
        check_range("deviation", self.deviation, 0.0, 1.0)
        check_positive_int("episode_length", self.episode_length)
        check_range("action_scale_rad", self.action_scale_rad, 0.0, 0.5, low_inclusive=False)
        check_range("arm_speed_limit_rad_s", self.arm_speed_limit_rad_s, 0.0, 50.0)
        check_choice("reward", self.reward, REWARDS)
        check_range("success_tolerance_deg", self.success_tolerance_deg, 0.0, 45.0, low_inclusive=False)
        check_range("max_joint_speed_rad_s", self.max_joint_speed_rad_s, 0.0, low_inclusive=False)
        for name, cls in (("scene", SceneConfig), ("physics", PhysicsConfig),
                          ("disturbance", DisturbanceConfig), ("filter", FilterConfig), ("shaping", ShapingConfig)):
            if not isinstance(getattr(self, name), cls):
                fail(name, getattr(self, name), f"must be a {cls.__name__}")
        nyquist_hz = 0.5 / self.scene.ctrl_dt_s  # the filter runs once per control step
        check_range("filter.cutoff_hz", self.filter.cutoff_hz, 0.0, nyquist_hz, low_inclusive=False,
                    high_inclusive=False)

    @property
    def arm_action_limit(self) -> float:
        """The largest |arm action| the env applies (1 unless arm_speed_limit_rad_s is set)."""
        if self.arm_speed_limit_rad_s <= 0:
            return 1.0
        return self.arm_speed_limit_rad_s * self.scene.ctrl_dt_s / self.action_scale_rad

    @property
    def action_limits(self) -> tuple:
        """The largest |action| per channel, [7]: the six arm joints' arm_action_limit, then the
        gripper's 1. Every controller that bounds its commands (the env, the native runner, PD)
        reads this one property, so they cannot disagree."""
        return (self.arm_action_limit,) * 6 + (1.0,)

    @property
    def target_angle_rad(self) -> float:
        """Signed goal of the hinge angle: clockwise seen from above is negative about +z."""
        import math
        sign = -1.0 if self.direction == "clockwise" else 1.0
        return sign * math.radians(self.target_deg)

    def to_dict(self) -> dict:
        return to_dict(self)

    def to_json(self) -> str:
        return to_json(self)

    @classmethod
    def from_dict(cls, data) -> "ValveConfig":
        return from_dict(cls, data)

    @classmethod
    def from_json(cls, text: str) -> "ValveConfig":
        return from_json(cls, text)

    def replace(self, **changes) -> "ValveConfig":
        """Copy with changes; dotted keys reach nested fields, e.g. replace(**{'physics.friction': 0.5})."""
        return replace(self, **changes)


def default_config() -> ValveConfig:
    return ValveConfig()
