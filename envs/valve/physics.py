"""The physics behind ValveEnv, one seam with two implementations: MJX, or native MuJoCo.

ValveEnv owns reset, actions, observations, rewards, metrics, randomization, valve motion
and sensor noise, once. Only what sits here differs per backend (`ValveConfig.backend`):
  - the model pytree the env carries (`env.sys`, the thing randomization batches),
  - building the physics data for a reset, stepping it `scene.n_substeps` times,
  - reading back what the env observes (`Frames`) and the grip-site Jacobian.

"mjx": MJX's JAX pipeline (mjx.Model / mjx.Data), compiled into the program.
"mujoco": the C engine through `mujoco.rollout` and a named XLA FFI target (envs/mujoco_batch.py, envs/ffi_callback.py);
  the model pytree holds only the fields randomization varies, and the data pytree carries
  the full physics state, its warm start and the frame sensors the env reads
  (scene.NATIVE_SENSORS). ~600x faster than MJX on a CPU for this scene (BENCHMARKS.md).
"auto": MJX on an accelerator, native MuJoCo on a CPU.

Both read kinematics as mjx.step leaves them: positions of the start of the last substep.
"""

from __future__ import annotations

import dataclasses
from typing import Tuple

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from envs.config_util import fail
from envs.valve import scene
from envs.valve.config import BACKENDS
from envs.valve.randomization import RANDOMIZED_FIELDS

# The MjModel fields randomization.randomize writes per env; the native model pytree holds
# exactly these (full arrays, so the same randomization code serves both backends).
NATIVE_MODEL_FIELDS: Tuple[str, ...] = RANDOMIZED_FIELDS


def resolve_backend(name: str) -> str:
    """'auto' -> 'mjx' on an accelerator, 'mujoco' on a CPU; a concrete name is checked and kept."""
    if name not in BACKENDS:
        fail("backend", name, "allowed values are " + ", ".join(repr(b) for b in BACKENDS))
    if name == "auto":
        return "mjx" if jax.default_backend() != "cpu" else "mujoco"
    if name == "mujoco":
        try:
            import mujoco.rollout  # noqa: F401
        except ImportError as error:  # mujoco < 3.2 has no rollout module
            fail("backend", name, f"needs mujoco.rollout (mujoco >= 3.2), which this machine lacks ({error})")
    return name


@struct.dataclass
class Frames:
    """What the env reads from the physics, for one env (world frame = arm base frame)."""

    grip_pos_m: jax.Array      # [3] grip site
    grip_mat: jax.Array        # [3, 3] grip site orientation, columns = its x, y, z axes
    handle_pos_m: jax.Array    # [3] handle site
    valve_axis: jax.Array      # [3] valve body z axis


def make(config, mj_model, index):
    """The physics object of a resolved backend name in config.backend."""
    if config.backend == "mjx":
        return MjxPhysics(config, mj_model, index)
    if config.backend == "mujoco":
        return MujocoPhysics(config, mj_model, index)
    fail("backend", config.backend, "must be resolved first (resolve_backend): 'mjx' or 'mujoco'")


class MjxPhysics:
    """MJX: the env's data is an mjx.Data and its model an mjx.Model."""

    name = "mjx"

    def __init__(self, config, mj_model, index):
        from envs.mjx_import import mjx
        self._mjx = mjx
        self.config = config
        self.index = index
        # On this process's first device: under jax.distributed, jax.devices()[0] (put_model's
        # default) belongs to process 0. brax's randomization wrapper swaps this per env.
        self.sys = mjx.put_model(mj_model, device=jax.local_devices()[0])
        self._jacobian_root = _check_arm_chain(mj_model, index)

    def make_data(self, model, qpos, ctrl, mocap_pos, mocap_quat):
        mjx = self._mjx
        data = mjx.make_data(model).replace(qpos=qpos, ctrl=ctrl, mocap_pos=mocap_pos, mocap_quat=mocap_quat)
        # Positions only (kinematics, then com_pos for the Jacobian's cdof and subtree_com):
        # everything the first observation and control-law error read. mjx.step recomputes
        # the rest from qpos/qvel/ctrl, so the trajectory is bit-identical to a full
        # mjx.forward here, and every program that resets compiles without a second copy
        # of the contact solver (the reset's compile drops from ~35 s to ~8 s on 2 CPU cores).
        return mjx.com_pos(model, mjx.kinematics(model, data))

    def step(self, model, data):
        return jax.lax.fori_loop(0, self.config.scene.n_substeps, lambda _, d: self._mjx.step(model, d), data)

    def frames(self, data) -> Frames:
        ix = self.index
        return Frames(grip_pos_m=data.site_xpos[ix["grip_site"]], grip_mat=data.site_xmat[ix["grip_site"]],
                      handle_pos_m=data.site_xpos[ix["handle_site"]], valve_axis=data.xmat[ix["valve_body"]][:, 2])

    def grip_jacobian(self, data) -> jax.Array:
        """[6, 6]: mjx.jac's formula on the arm's dofs. Every arm joint is an ancestor of the
        gripper (checked once, in __init__), so mjx.jac's dof mask, a scan over the body tree
        each call, is all ones there and is skipped: the same numbers, without the scan."""
        cdof = data.cdof[self.index["arm_qvel"]]                                   # [6, 6]
        offset = data.site_xpos[self.index["grip_site"]] - data.subtree_com[self._jacobian_root]
        jac_pos = jax.vmap(lambda a: a[3:] + jnp.cross(a[:3], offset))(cdof)       # [6, 3]
        return jnp.concatenate([jac_pos.T, cdof[:, :3].T], axis=0)


def _check_arm_chain(mj_model, index) -> int:
    """The gripper's root body, after checking each arm dof's body is its ancestor."""
    import mujoco
    gripper = mujoco.mj_name2id(mj_model, mujoco.mjtObj.mjOBJ_BODY, "gripper")
    ancestors, body = set(), gripper
    while body > 0:
        ancestors.add(body)
        body = int(mj_model.body_parentid[body])
    for dof in index["arm_qvel"]:
        if int(mj_model.dof_bodyid[dof]) not in ancestors:
            raise ValueError(f"arm dof {dof} does not move the gripper: grip_jacobian needs mjx.jac's mask")
    return int(mj_model.body_rootid[gripper])


@struct.dataclass
class NativeModel:
    """The per-env part of a native model: NATIVE_MODEL_FIELDS as arrays (MjModel's shapes).

    Everything else stays in the host's MjModel. Has the two methods of mjx.Model that
    randomization and brax use (`replace`, from flax, and `tree_replace`)."""

    geom_pos: jax.Array
    geom_friction: jax.Array
    body_mass: jax.Array
    body_inertia: jax.Array
    dof_damping: jax.Array
    dof_frictionloss: jax.Array
    actuator_gainprm: jax.Array
    actuator_biasprm: jax.Array
    actuator_forcerange: jax.Array

    def tree_replace(self, params: dict) -> "NativeModel":
        for name in params:
            if name not in NATIVE_MODEL_FIELDS:
                raise ValueError(f"native model field {name!r} cannot vary per env; those that can: "
                                 f"{', '.join(NATIVE_MODEL_FIELDS)}")
        return self.replace(**params)


assert tuple(f.name for f in dataclasses.fields(NativeModel)) == NATIVE_MODEL_FIELDS, \
    "NativeModel must declare exactly randomization.RANDOMIZED_FIELDS"


@struct.dataclass
class NativeData:
    """One env's native physics data. qpos/qvel/ctrl/mocap_* carry MJX's names, so the env
    reads and writes them alike on both backends. The FULLPHYSICS state (time, qpos, qvel)
    is float64 on the host; here it is split into two float32 halves (hi + lo), so JAX's
    float32 loses nothing between steps, and the qpos/qvel fields are its rounded reading."""

    qpos: jax.Array          # [nq]
    qvel: jax.Array          # [nv]
    ctrl: jax.Array          # [nu], held over the control step's substeps
    mocap_pos: jax.Array     # [nmocap, 3]
    mocap_quat: jax.Array    # [nmocap, 4]
    state_hi: jax.Array      # [nstate] FULLPHYSICS state, float32 high part
    state_lo: jax.Array      # [nstate] and the remainder
    warmstart: jax.Array     # [nv] qacc warm start of the next step's solver
    sensordata: jax.Array    # [nsensordata] scene.NATIVE_SENSORS, at the start of the last substep


def _model_digest(mj_model, n_substeps: int) -> str:
    """12 hex digits naming a compiled MjModel (its binary form) and the substeps per control step."""
    import hashlib
    import mujoco
    buffer = np.zeros(mujoco.mj_sizeModel(mj_model), np.uint8)
    mujoco.mj_saveModel(mj_model, None, buffer)
    return hashlib.sha256(buffer.tobytes() + f"|{n_substeps}|{NATIVE_MODEL_FIELDS}".encode()).hexdigest()[:12]


class MujocoPhysics:
    """Native MuJoCo: rollout's C threads step the whole batch in one host call per control step."""

    name = "mujoco"

    def __init__(self, config, mj_model, index):
        from envs.mujoco_batch import BatchStepper
        if mj_model.nsensordata == 0:
            raise ValueError("the native backend needs the model built with scene.build_model(config, native=True)")
        self.config = config
        self.index = index
        self.mj_model = mj_model
        self.stepper = BatchStepper(mj_model, NATIVE_MODEL_FIELDS)
        slices = self.stepper.state_slices()
        if self.stepper.nstate != slices["act"].stop:
            raise ValueError("the native backend carries time, qpos, qvel and act only; this model has more state "
                             "(history, plugins or plastic)")
        self._qpos, self._qvel = slices["qpos"], slices["qvel"]
        self.n_substeps = config.scene.n_substeps
        self.sim_dt_s = float(mj_model.opt.timestep)
        self.sensor = {}
        start = 0
        for name, _, _, _, size in scene.NATIVE_SENSORS:
            self.sensor[name] = slice(start, start + size)
            start += size
        if start != mj_model.nsensordata:
            raise ValueError(f"sensor layout ({start} values) does not match the model ({mj_model.nsensordata})")
        # The host step as named XLA FFI targets, not pure_callbacks, so programs that step native
        # physics can be stored in the persistent compilation cache (envs/ffi_callback.py). The name
        # carries a digest of the compiled model and the substep count: a later process that builds
        # the same env registers the same name, and a cached program finds its target by it.
        from envs import ffi_callback
        digest = _model_digest(mj_model, self.n_substeps)
        self._step_target = ffi_callback.register(f"netaif_native_step_{digest}", self._fill(self._host_step))
        self._sensors_target = ffi_callback.register(f"netaif_native_sensors_{digest}", self._fill(self._host_sensors))
        device = jax.local_devices()[0]
        self.sys = NativeModel(**{name: jax.device_put(np.asarray(getattr(mj_model, name), np.float32), device)
                                  for name in NATIVE_MODEL_FIELDS})
        self._trailing = [np.ndim(getattr(mj_model, name)) for name in NATIVE_MODEL_FIELDS]

    # ----- JAX side ----------------------------------------------------------------------
    def _fields(self, model: NativeModel):
        return [getattr(model, name) for name in NATIVE_MODEL_FIELDS]

    def make_data(self, model, qpos, ctrl, mocap_pos, mocap_quat) -> NativeData:
        m = self.mj_model
        qvel = jnp.zeros(m.nv, jnp.float32)
        state = jnp.concatenate([jnp.zeros(1), qpos, qvel, jnp.zeros(m.na)]).astype(jnp.float32)
        control = self._control(ctrl, mocap_pos, mocap_quat)
        sensors = self._host_call(self._sensors_target, self._host_sensors,
                                  jax.ShapeDtypeStruct((m.nsensordata,), jnp.float32),
                                  *self._fields(model), state, control)
        return NativeData(qpos=qpos.astype(jnp.float32), qvel=qvel, ctrl=ctrl, mocap_pos=mocap_pos,
                          mocap_quat=mocap_quat, state_hi=state, state_lo=jnp.zeros_like(state),
                          warmstart=jnp.zeros(m.nv, jnp.float32), sensordata=sensors)

    def step(self, model, data: NativeData) -> NativeData:
        m = self.mj_model
        nstate = self.stepper.nstate
        shapes = (jax.ShapeDtypeStruct((nstate,), jnp.float32), jax.ShapeDtypeStruct((nstate,), jnp.float32),
                  jax.ShapeDtypeStruct((m.nv,), jnp.float32), jax.ShapeDtypeStruct((m.nsensordata,), jnp.float32))
        hi, lo, warmstart, sensors = self._host_call(
            self._step_target, self._host_step, shapes, *self._fields(model), data.state_hi, data.state_lo,
            data.warmstart, self._control(data.ctrl, data.mocap_pos, data.mocap_quat))
        state = hi + lo
        return data.replace(qpos=state[self._qpos], qvel=state[self._qvel], state_hi=hi, state_lo=lo,
                            warmstart=warmstart, sensordata=sensors)

    @staticmethod
    def _host_call(target: str, host_fn, shapes, *args):
        """The host function on the batch: the named FFI target on a CPU program (cacheable), a
        pure_callback where the program runs on an accelerator (the targets are CPU-only)."""
        if jax.default_backend() == "cpu":
            return jax.ffi.ffi_call(target, shapes, vmap_method="broadcast_all")(*args)
        return jax.pure_callback(host_fn, shapes, *args, vmap_method="broadcast_all")

    @staticmethod
    def _control(ctrl, mocap_pos, mocap_quat):
        return jnp.concatenate([ctrl, mocap_pos.ravel(), mocap_quat.ravel()]).astype(jnp.float32)

    def frames(self, data: NativeData) -> Frames:
        s, sd = self.sensor, data.sensordata
        grip_mat = jnp.stack([sd[s["grip_xaxis"]], sd[s["grip_yaxis"]], sd[s["grip_zaxis"]]], axis=1)
        return Frames(grip_pos_m=sd[s["grip_pos_m"]], grip_mat=grip_mat, handle_pos_m=sd[s["handle_pos_m"]],
                      valve_axis=sd[s["valve_axis"]])

    def grip_jacobian(self, data: NativeData) -> jax.Array:
        """[6, 6]: each arm hinge's column is [axis x (grip site - anchor); axis] (the same
        numbers as MJX's cdof formula, from the joint frames the sensors report)."""
        s, sd = self.sensor, data.sensordata
        n = len(scene.ARM_JOINTS)
        anchors = jnp.stack([sd[s[f"joint{i + 1}_anchor_m"]] for i in range(n)])   # [6, 3]
        axes = jnp.stack([sd[s[f"joint{i + 1}_axis"]] for i in range(n)])          # [6, 3]
        jac_pos = jnp.cross(axes, sd[s["grip_pos_m"]] - anchors)                     # [6, 3]
        return jnp.concatenate([jac_pos.T, axes.T], axis=0)

    # ----- host side ---------------------------------------------------------------------
    @staticmethod
    def _fill(host_fn):
        """host_fn(*arrays) -> array or tuple, as an ffi_callback function that fills its results."""
        def fill(args, results):
            values = host_fn(*args)
            for result, value in zip(results, values if isinstance(values, tuple) else (values,)):
                result[...] = value
        return fill

    def _host_fields(self, arrays):
        from envs.mujoco_batch import flatten_batch
        n = len(NATIVE_MODEL_FIELDS)
        flat, lead = flatten_batch(arrays, self._trailing + [1] * (len(arrays) - n))
        return dict(zip(NATIVE_MODEL_FIELDS, flat[:n])), flat[n:], lead

    def _host_sensors(self, *arrays):
        """Sensor values at the given state (rollout's first step computes them before it integrates)."""
        fields, (state, control), lead = self._host_fields(arrays)
        _, sensors = self.stepper.rollout(fields, state.astype(np.float64), np.zeros((state.shape[0], self.mj_model.nv)),
                                          control, nstep=1)
        return sensors[:, 0].astype(np.float32).reshape(lead + (-1,))

    def _host_step(self, *arrays):
        from envs.mujoco_batch import join64, split64
        fields, (hi, lo, warmstart, control), lead = self._host_fields(arrays)
        state = join64(hi, lo)
        states, sensors = self.stepper.rollout(fields, state, warmstart, control, nstep=self.n_substeps)
        last = states[:, -1]
        before = states[:, -2] if self.n_substeps > 1 else state
        # MuJoCo's own warm start is the last step's qacc, which rollout does not return; the
        # velocity change over that step is the acceleration it integrated (a solver start,
        # not a result: the solver iterates from it to its tolerance, and falls back to the
        # smooth acceleration when that is better).
        with np.errstate(over="ignore", invalid="ignore"):  # a blown-up env: the env freezes it
            next_warmstart = np.nan_to_num((last[:, self._qvel] - before[:, self._qvel]) / self.sim_dt_s,
                                           nan=0.0, posinf=0.0, neginf=0.0)
        new_hi, new_lo = split64(last)
        shape = lambda x: x.reshape(lead + x.shape[1:])  # noqa: E731
        return (shape(new_hi), shape(new_lo), shape(next_warmstart.astype(np.float32)),
                shape(sensors[:, -1].astype(np.float32)))
