"""Builds the valve-turning scene as MJCF text from a ValveConfig: no files, no meshes for the arm.

The arm follows the UFactory Lite6's public kinematics, link masses and torque limits, as
MuJoCo Menagerie's model gives them (`ufactory_lite6/lite6.xml`,
https://github.com/google-deepmind/mujoco_menagerie/blob/main/ufactory_lite6/lite6.xml),
modelled with primitive geoms. Only the finger pads and the valve handle collide (contype 2
-> conaffinity 2), which keeps the contact set at two capsules against three handles. MJX
cannot collide box-cylinder or mesh-cylinder, hence capsule pads.

All three handle shapes live on the valve body; the environment parks the two inactive
ones far away per environment (geom_pos), so one compiled model serves a mixed batch.
"""

from __future__ import annotations

import dataclasses
import functools
import math
from typing import Dict, Tuple

import numpy as np

from envs.valve.config import SHAPES, SceneConfig, ValveConfig

ARM_JOINTS = ("joint1", "joint2", "joint3", "joint4", "joint5", "joint6")
FINGER_JOINTS = ("finger_left", "finger_right")
HANDLE_GEOMS = {shape: f"handle_{shape}" for shape in SHAPES}
VALVE_JOINT = "valve_hinge"
GRIP_SITE = "grip_site"
HANDLE_SITE = "handle_site"
STEM_LENGTH_M = 0.10
PARK_OFFSET_M = 1.0  # how far an inactive handle is moved along the valve axis: out of every finger's reach

# Public Lite6 figures, as in MuJoCo Menagerie's ufactory_lite6/lite6.xml: joint ranges (rad),
# torque limits (N*m, its actuators' forcerange), link masses (kg), position-servo gains (its
# kp 2000, kv 200), the home keyframe, and the kinematic chain (body offsets and frame
# rotations) of the arm. Menagerie's links carry offset, rotated inertias; ours sit at the joint
# origins, its principal inertias rounded onto the link frame's axes.
JOINT_RANGES = ((-6.28319, 6.28319), (-2.61799, 2.61799), (-0.061087, 5.23599),
                (-6.28319, 6.28319), (-2.1642, 2.1642), (-6.28319, 6.28319))
TORQUE_LIMITS_NM = (50.0, 50.0, 32.0, 32.0, 32.0, 20.0)
LINK_MASSES_KG = (1.411, 1.34, 0.953, 1.284, 0.804, 0.13)
ARM_KP, ARM_KV = 2000.0, 200.0
HOME_QPOS = (0.0, 0.0, 1.57, 0.0, 1.57, 0.0)

# (pos, quat) of each link frame in its parent, then a capsule (fromto, in the link frame)
# that stands in for the link's shape, and the link's inertia (diagonal, kg*m^2).
_LINKS = (
    ("0 0 0.2435", "1 0 0 0", "0 0 -0.08 0 0 0.02", "0.00145 0.00135 0.00085"),
    ("0 0 0", "-1 1 1 1", "0 0 0 0.2002 0 0", "0.0056 0.0052 0.0012"),
    ("0.2002 0 0", "0 -0.707107 -0.707107 0", "0 0 0 0.087 -0.2 0", "0.00185 0.00176 0.0007"),
    ("0.087 -0.22761 0", "0.707107 0.707107 0 0", "0 0 0 0 0 -0.05", "0.0037 0.0035 0.0011"),
    ("0 0 0", "0.707107 0.707107 0 0", "0 0 0 0 0.05 0", "0.00057 0.00053 0.00051"),
    ("0 0.0625 0", "0.707107 -0.707107 0 0", "0 0 0 0 0 0.02", "0.00015 0.000086 0.000077"),
)
PALM_OFFSET_M = 0.035       # palm centre below the flange, along the tool axis
FINGER_BASE_M = 0.06        # where the finger bodies hang, below the flange
CLOSED_FINGER_CTRL = 0.0    # finger target when closing: squeezes with kp * handle half-width


def _triangle_vertices(half_width: float, half_height: float) -> np.ndarray:
    """An equilateral prism with a face across the grip axis (y) and its apex opposite.

    The extent along y is symmetric about the hinge axis (face at -h, apex at +h), so a
    parallel gripper centred on the axis touches face and apex at the same opening as
    the square and the circle of the same half-width.
    """
    side = 4.0 * half_width / math.sqrt(3.0)
    corners = ((-side / 2, -half_width), (side / 2, -half_width), (0.0, half_width))
    return np.array([(x, y, z) for z in (-half_height, half_height) for (x, y) in corners])


# What the native MuJoCo backend reads back from C after each step (envs/valve/physics.py):
# frame sensors, (name, MJCF sensor type, objtype, object, size). MJX reads the same
# quantities straight from mjx.Data, so its model has no sensors. The arm joints sit at
# their link frames' origins about the link z axis, so each link's frame gives the joint's
# anchor and axis, which is all the grip-site Jacobian needs (a hinge's column is
# [axis x (site - anchor); axis]).
NATIVE_SENSORS: Tuple[Tuple[str, str, str, str, int], ...] = (
    ("grip_pos_m", "framepos", "site", GRIP_SITE, 3),
    ("grip_xaxis", "framexaxis", "site", GRIP_SITE, 3),
    ("grip_yaxis", "frameyaxis", "site", GRIP_SITE, 3),
    ("grip_zaxis", "framezaxis", "site", GRIP_SITE, 3),
    ("handle_pos_m", "framepos", "site", HANDLE_SITE, 3),
    ("valve_axis", "framezaxis", "xbody", "valve", 3),
) + tuple((f"joint{i + 1}_anchor_m", "framepos", "xbody", f"link{i + 1}", 3) for i in range(len(ARM_JOINTS))) \
  + tuple((f"joint{i + 1}_axis", "framezaxis", "xbody", f"link{i + 1}", 3) for i in range(len(ARM_JOINTS)))


def build_mjcf(config: ValveConfig, native: bool = False) -> str:
    """MJCF text of the whole scene for `config` (its scene and physics defaults).

    native: for the native MuJoCo backend, add NATIVE_SENSORS and turn off MuJoCo's
    automatic reset on a numerical blow-up (MJX has none; the env itself detects a blow-up
    and freezes that env, on both backends). Neither changes the physics.
    """
    s: SceneConfig = config.scene
    p = config.physics
    hw, hh = s.handle_half_width_m, s.handle_half_height_m
    valve_radius = 0.05
    # A solid disk of the valve's mass: the inertia the hinge sees.
    izz = 0.5 * p.valve_mass_kg * valve_radius ** 2
    ixx = 0.25 * p.valve_mass_kg * valve_radius ** 2
    # Pads are capsules lying across the grip (along tool x): flat along x, so a squeezed
    # triangle rests face-and-apex like between flat jaws, and MJX collides them with box,
    # mesh and cylinder handles alike. Upright capsules act as point fingers and spin the
    # triangle into its shortest chord.
    pad = 1.25 * hw
    pad_z = s.finger_half_length_m
    tri = " ".join(f"{v:.6f}" for v in _triangle_vertices(hw, hh).ravel())

    links_xml = ""
    closing = ""
    for i, (pos, quat, fromto, inertia) in enumerate(_LINKS):
        low, high = JOINT_RANGES[i]
        links_xml += f"""
      <body name="link{i + 1}" pos="{pos}" quat="{quat}">
        <inertial pos="0 0 0" mass="{LINK_MASSES_KG[i]}" diaginertia="{inertia}"/>
        <joint name="{ARM_JOINTS[i]}" range="{low} {high}"/>
        <geom class="visual" type="capsule" size="0.03" fromto="{fromto}"/>"""
        closing = "\n      </body>" + closing
    gripper_xml = f"""
        <body name="gripper" pos="0 0 0">
          <inertial pos="0 0 {PALM_OFFSET_M}" mass="0.25" diaginertia="0.0002 0.0002 0.0002"/>
          <geom class="visual" type="box" size="0.015 0.05 0.012" pos="0 0 {PALM_OFFSET_M}"/>
          <site name="{GRIP_SITE}" pos="0 0 {FINGER_BASE_M + s.finger_half_length_m}" size="0.004"/>
          <body name="finger_left" pos="0 0 {FINGER_BASE_M}">
            <inertial pos="0 0 {s.finger_half_length_m}" mass="0.03" diaginertia="5e-6 5e-6 5e-6"/>
            <joint name="finger_left" type="slide" axis="0 1 0" range="0 {s.finger_open_m}" armature="0.01" damping="2"/>
            <geom class="visual" type="box" size="0.006 0.004 {s.finger_half_length_m}" pos="0 {s.finger_radius_m + 0.004} {s.finger_half_length_m}"/>
            <geom name="pad_left" class="pad" fromto="{-pad} {s.finger_radius_m} {pad_z} {pad} {s.finger_radius_m} {pad_z}"/>
          </body>
          <body name="finger_right" pos="0 0 {FINGER_BASE_M}">
            <inertial pos="0 0 {s.finger_half_length_m}" mass="0.03" diaginertia="5e-6 5e-6 5e-6"/>
            <joint name="finger_right" type="slide" axis="0 -1 0" range="0 {s.finger_open_m}" armature="0.01" damping="2"/>
            <geom class="visual" type="box" size="0.006 0.004 {s.finger_half_length_m}" pos="0 {-s.finger_radius_m - 0.004} {s.finger_half_length_m}"/>
            <geom name="pad_right" class="pad" fromto="{-pad} {-s.finger_radius_m} {pad_z} {pad} {-s.finger_radius_m} {pad_z}"/>
          </body>
        </body>"""

    vx, vy, vz = s.valve_pos_m
    handle_z = STEM_LENGTH_M
    # physics.motor_strength scales the arm's servo gains and torque limits together, as the
    # randomization cases do per env (1.0 writes the same numbers as before it was read here).
    m = p.motor_strength
    actuators = "\n".join(
        f'    <position name="act_{j}" joint="{j}" kp="{ARM_KP * m if m != 1.0 else ARM_KP}" '
        f'kv="{ARM_KV * m if m != 1.0 else ARM_KV}" '
        f'forcerange="{-t * m} {t * m}" ctrlrange="{lo} {hi}"/>'
        for j, t, (lo, hi) in zip(ARM_JOINTS, TORQUE_LIMITS_NM, JOINT_RANGES))
    actuators += "\n" + "\n".join(
        f'    <position name="act_{j}" joint="{j}" kp="{s.gripper_kp}" kv="20" '
        f'forcerange="{-s.grip_force_n} {s.grip_force_n}" ctrlrange="0 {s.finger_open_m}"/>'
        for j in FINGER_JOINTS)

    return f"""<mujoco model="netaif_valve">
  <compiler angle="radian" autolimits="true"/>
  <option timestep="{s.sim_dt_s}" integrator="implicitfast" cone="{s.cone}" impratio="{s.impratio}"
          iterations="{s.solver_iterations}" ls_iterations="{s.ls_iterations}" tolerance="{s.solver_tolerance}"
          jacobian="dense">
    <flag eulerdamp="disable"{' autoreset="disable"' if native else ''}/>
  </option>
  <asset>
    <mesh name="triangle_prism" vertex="{tri}"/>
  </asset>
  <default>
    <joint axis="0 0 1" damping="1" armature="0.1"/>
    <geom contype="0" conaffinity="0" friction="{p.friction} 0.005 0.0001"/>
    <default class="visual">
      <geom contype="0" conaffinity="0" mass="0" rgba="0.85 0.85 0.88 1"/>
    </default>
    <default class="pad">
      <geom type="capsule" size="{s.finger_radius_m}" contype="2" conaffinity="0" condim="3" mass="0"
            solref="0.01 1" solimp="0.95 0.99 0.001" rgba="0.2 0.2 0.2 1"/>
    </default>
    <default class="handle">
      <geom contype="0" conaffinity="2" condim="3" mass="0" solref="0.01 1" solimp="0.95 0.99 0.001"
            rgba="0.8 0.3 0.2 1"/>
    </default>
  </default>
  <worldbody>
    <light pos="0.3 -0.6 1.2" dir="0 0.5 -1"/>
    <geom name="floor" type="plane" size="1 1 0.01" rgba="0.3 0.35 0.4 1"/>
    <body name="arm_base">
      <geom class="visual" type="cylinder" size="0.05 0.06" pos="0 0 0.06"/>{links_xml}{gripper_xml}{closing}
    </body>
    <body name="valve_base" mocap="true" pos="{vx} {vy} {vz}">
      <geom class="visual" type="cylinder" size="0.03 0.02" pos="0 0 0" rgba="0.4 0.4 0.45 1"/>
      <body name="valve">
        <inertial pos="0 0 {handle_z}" mass="{p.valve_mass_kg}" diaginertia="{ixx} {ixx} {izz}"/>
        <joint name="{VALVE_JOINT}" type="hinge" axis="0 0 1" damping="{p.valve_damping_nms}"
               frictionloss="{p.valve_frictionloss_nm}" armature="0.001"/>
        <geom class="visual" type="cylinder" size="0.008 {STEM_LENGTH_M / 2}" pos="0 0 {STEM_LENGTH_M / 2}"/>
        <geom name="{HANDLE_GEOMS['square']}" class="handle" type="box" size="{hw} {hw} {hh}" pos="0 0 {handle_z}"/>
        <geom name="{HANDLE_GEOMS['triangle']}" class="handle" type="mesh" mesh="triangle_prism" pos="0 0 {handle_z}"/>
        <geom name="{HANDLE_GEOMS['circle']}" class="handle" type="{s.circle_geom}" size="{hw} {hh}" pos="0 0 {handle_z}"{_circle_contact_xml(s)}/>
        <site name="{HANDLE_SITE}" pos="0 0 {handle_z}" size="0.004"/>
      </body>
    </body>
  </worldbody>
  <actuator>
{actuators}
  </actuator>{_native_sensor_xml() if native else ""}
</mujoco>
"""


def _circle_contact_xml(s) -> str:
    """The circle geom's own solref/solimp attributes (scene.circle_solref/_solimp), if set.

    priority="1" makes MuJoCo and MJX take the circle's parameters for its pad contacts
    outright instead of mixing them with the pad's, so the pads' contacts with the square
    and the triangle keep the shared class values.
    """
    attrs = ""
    if s.circle_solref is not None:
        attrs += ' solref="{} {}"'.format(*s.circle_solref)
    if s.circle_solimp is not None:
        attrs += ' solimp="{} {} {}"'.format(*s.circle_solimp)
    return ' priority="1"' + attrs if attrs else ""


def _native_sensor_xml() -> str:
    lines = "".join(f'\n    <{kind} name="{name}" objtype="{objtype}" objname="{obj}"/>'
                    for name, kind, objtype, obj, _ in NATIVE_SENSORS)
    return f"\n  <sensor>{lines}\n  </sensor>"


def _compile(mjcf: str):
    import mujoco
    return mujoco.MjModel.from_xml_string(mjcf)


def build_model(config: ValveConfig, native: bool = False):
    """A fresh native mujoco.MjModel of the scene (compiling takes about a millisecond)."""
    return _compile(build_mjcf(config, native))


def ids(model) -> Dict[str, object]:
    """Indices the environment needs, looked up by name once."""
    import mujoco
    name2id = lambda kind, name: mujoco.mj_name2id(model, kind, name)
    J, G, S, A, B = (mujoco.mjtObj.mjOBJ_JOINT, mujoco.mjtObj.mjOBJ_GEOM, mujoco.mjtObj.mjOBJ_SITE,
                     mujoco.mjtObj.mjOBJ_ACTUATOR, mujoco.mjtObj.mjOBJ_BODY)
    arm_joints = [name2id(J, j) for j in ARM_JOINTS]
    finger_joints = [name2id(J, j) for j in FINGER_JOINTS]
    valve_joint = name2id(J, VALVE_JOINT)
    return {
        "arm_qpos": np.array([model.jnt_qposadr[j] for j in arm_joints]),
        "arm_qvel": np.array([model.jnt_dofadr[j] for j in arm_joints]),
        "finger_qpos": np.array([model.jnt_qposadr[j] for j in finger_joints]),
        "valve_qpos": int(model.jnt_qposadr[valve_joint]),
        "valve_dof": int(model.jnt_dofadr[valve_joint]),
        "handle_geoms": np.array([name2id(G, HANDLE_GEOMS[s]) for s in SHAPES]),
        "pad_geoms": np.array([name2id(G, "pad_left"), name2id(G, "pad_right")]),
        "grip_site": name2id(S, GRIP_SITE),
        "handle_site": name2id(S, HANDLE_SITE),
        "valve_body": name2id(B, "valve"),
        "valve_base_mocap": int(model.body_mocapid[name2id(B, "valve_base")]),
        "arm_actuators": np.array([name2id(A, f"act_{j}") for j in ARM_JOINTS]),
        "finger_actuators": np.array([name2id(A, f"act_{j}") for j in FINGER_JOINTS]),
    }


@functools.lru_cache(maxsize=32)
def _grasp_qpos_cached(mjcf: str) -> Tuple[float, ...]:
    import mujoco
    model = _compile(mjcf)
    data = mujoco.MjData(model)
    index = ids(model)
    mujoco.mj_resetData(model, data)
    data.qpos[index["arm_qpos"]] = HOME_QPOS
    mujoco.mj_kinematics(model, data)
    target_pos = data.site_xpos[index["handle_site"]].copy()
    # Tool frame at the grasp: x along world x, y along world -y, z pointing down (as at home).
    target_mat = np.diag([1.0, -1.0, -1.0])
    jac_pos = np.zeros((3, model.nv))
    jac_rot = np.zeros((3, model.nv))
    dofs = index["arm_qvel"]
    for _ in range(500):  # damped least squares with a step cap; converges in ~50 steps from home
        mujoco.mj_kinematics(model, data)
        mujoco.mj_comPos(model, data)  # mj_jacSite reads the com-based frames
        site_mat = data.site_xmat[index["grip_site"]].reshape(3, 3)
        pos_err = target_pos - data.site_xpos[index["grip_site"]]
        rot_err = 0.5 * sum(np.cross(site_mat[:, k], target_mat[:, k]) for k in range(3))
        err = np.concatenate([pos_err, rot_err])
        if np.linalg.norm(err) < 1e-9:
            break
        mujoco.mj_jacSite(model, data, jac_pos, jac_rot, index["grip_site"])
        jac = np.vstack([jac_pos[:, dofs], jac_rot[:, dofs]])
        dq = jac.T @ np.linalg.solve(jac @ jac.T + 1e-4 * np.eye(6), err)
        data.qpos[index["arm_qpos"]] += dq * min(1.0, 0.2 / (np.abs(dq).max() + 1e-12))
    if np.linalg.norm(err) > 1e-6:
        raise RuntimeError(f"grasp pose IK did not converge (residual {np.linalg.norm(err):.2e}); "
                           "is scene.valve_pos_m within the arm's reach?")
    return tuple(float(q) for q in data.qpos[index["arm_qpos"]])


def grasp_qpos(config: ValveConfig) -> np.ndarray:
    """Arm joint angles [6] that put the grip site on the handle centre, tool axis down the valve axis."""
    return np.array(_grasp_qpos_cached(build_mjcf(config)))


def home_qpos() -> np.ndarray:
    return np.array(HOME_QPOS)


@functools.lru_cache(maxsize=32)
def _holding_strength_cached(mjcf: str, poses: Tuple[Tuple[float, ...], ...]) -> float:
    import mujoco
    model = _compile(mjcf)
    data = mujoco.MjData(model)
    index = ids(model)
    limits = model.actuator_forcerange[index["arm_actuators"], 1]
    need = 0.0
    for pose in poses:
        mujoco.mj_resetData(model, data)
        data.qpos[index["arm_qpos"]] = pose
        mujoco.mj_forward(model, data)   # at rest: qfrc_bias is the arm's own weight
        need = max(need, float(np.max(np.abs(data.qfrc_bias[index["arm_qvel"]]) / limits)))
    return need


def holding_strength(config: ValveConfig) -> float:
    """The smallest arm motor strength (randomization's factor: torque limits x s) that holds the
    arm still against its own weight at both the home pose and the grasp pose: max over the six
    joints of |gravity torque| / torque limit (about 0.18 for the default scene: joint 3 at the
    grasp). Below it no controller can lift the arm to the handle, so an env there fails for
    physical reasons (metrics' "underpowered"); just above it the arm has almost no torque left
    to move with. Ignores the servo's velocity term, so it is a necessary condition, not enough.
    """
    default = dataclasses.replace(config, physics=dataclasses.replace(config.physics, motor_strength=1.0))
    poses = (tuple(HOME_QPOS),) + tuple(tuple(grasp_qpos(dataclasses.replace(default, shape=shape)))
                                        for shape in SHAPES)
    return _holding_strength_cached(build_mjcf(default), poses)
