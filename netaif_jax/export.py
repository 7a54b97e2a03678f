"""From a checkpoint to deployment artifacts: the NumPy controller file and a StableHLO step.

`controller_artifact(experiment, params, carry, env_index)` gathers one network's trained
weights onto its connections (edge lists: 8 bytes a connection, 4 a node, as the paper's
Table 7 counts) and the manifest deploy.py needs; `stablehlo_step` serializes the jitted
network step with jax.export for JAX users. Nothing here runs at deploy time.
"""

from __future__ import annotations

import hashlib
import json
from typing import Dict, Tuple

import jax
import jax.numpy as jnp
import numpy as np

from netaif_jax import deploy, network
from netaif_jax.config import deployed_command_limit, release_steps

UNITS = {
    "observation": "rad, rad/s, m and unit vectors in the arm base frame (field names carry units)",
    "error": "arm: joint-space change rad (damped least-squares step); gripper: gripper_gain * m",
    "command": "dimensionless in [-1, 1]: arm joint-target delta = command * arm_target_delta_rad_per_unit; "
               "finger target delta = command * finger_target_delta_m_per_unit",
}


def config_sha256(run) -> str:
    """sha256 of the resolved RunConfig's canonical JSON: ties an artifact to its experiment."""
    return hashlib.sha256(json.dumps(run.to_dict(), sort_keys=True, separators=(",", ":")).encode()).hexdigest()


def edges(topology) -> Tuple[np.ndarray, np.ndarray, list]:
    """(src [E], dst [E], blocks): connection list in deploy.Network's node numbering.

    src indexes [inputs (I), hidden (H)], dst indexes [hidden (H), outputs (O)]; edges run
    input->hidden, then hidden->hidden, then hidden->output, each in row-major mask order.
    blocks: [(name, rows, cols)] to gather weights with.
    """
    n_in, n_hidden = topology.input_hidden.shape
    ih = np.nonzero(topology.input_hidden)
    hh = np.nonzero(topology.hidden_hidden)
    ho = np.nonzero(topology.hidden_output)
    src = np.concatenate([ih[0], n_in + hh[0], n_in + ho[0]])
    dst = np.concatenate([ih[1], hh[1], n_hidden + ho[1]])
    return src, dst, [("ih", *ih), ("hh", *hh), ("ho", *ho)]


def gather(blocks, ih, hh, ho) -> np.ndarray:
    """Per-edge values [E] of three dense [I,H], [H,H], [H,O] arrays, in edges() order."""
    dense = {"ih": np.asarray(ih), "hh": np.asarray(hh), "ho": np.asarray(ho)}
    return np.concatenate([dense[name][rows, cols] for name, rows, cols in blocks])


def kinematics(mj_model, index) -> dict:
    """The arm's chain from the world to the grip site, for deploy.Kinematics (MuJoCo's convention)."""
    import mujoco
    site = index["grip_site"]
    body = int(mj_model.site_bodyid[site])
    chain = []
    while body != 0:
        chain.append(body)
        body = int(mj_model.body_parentid[body])
    bodies = []
    for b in reversed(chain):
        entry = {"name": mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_BODY, b),
                 "pos": mj_model.body_pos[b].tolist(), "quat": mj_model.body_quat[b].tolist()}
        joints = [j for j in range(mj_model.njnt) if mj_model.jnt_bodyid[j] == b]
        if len(joints) > 1 or any(mj_model.jnt_type[j] != mujoco.mjtJoint.mjJNT_HINGE for j in joints):
            raise ValueError(f"body {entry['name']!r}: the deploy kinematics handle one hinge per body")
        if joints:
            j = joints[0]
            entry["joint"] = {"name": mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_JOINT, j),
                              "axis": mj_model.jnt_axis[j].tolist(), "pos": mj_model.jnt_pos[j].tolist(),
                              "qpos0": float(mj_model.qpos0[mj_model.jnt_qposadr[j]])}
        bodies.append(entry)
    joint_qpos = [int(mj_model.jnt_qposadr[mj_model.body_jntadr[b]]) for b in reversed(chain)
                  if mj_model.body_jntnum[b]]
    if joint_qpos != [int(q) for q in index["arm_qpos"]]:
        raise ValueError("the grip site's joint chain is not the arm's six joints in order")
    return {"bodies": bodies, "site_pos": mj_model.site_pos[site].tolist(),
            "site": mujoco.mj_id2name(mj_model, mujoco.mjtObj.mjOBJ_SITE, site)}


def controller_artifact(experiment, params, carry, env_index: int, source: dict) -> Tuple[dict, Dict[str, np.ndarray]]:
    """(manifest, tensors) of network `env_index` of a run: what deploy.write_artifact stores."""
    from envs.valve import scene
    from envs.valve.config import SHAPES
    from envs.valve.env import FINGER_SPEED_M_PER_STEP, OBSERVATION_FIELDS, ACTION_SIZE
    run = experiment.run
    if run.env.task != "turn":
        raise ValueError("export: only the 'turn' task's control law runs in deploy.py so far")
    if run.control_law.held_angle_time_s > 0:   # the lead and the held position offset do run there
        raise ValueError(f"export: control_law.held_angle_time_s={run.control_law.held_angle_time_s} (the held-angle "
                         "estimate needs the tool's twist) does not run in deploy.py yet; export a run with it at 0")
    n_envs = int(np.asarray(carry.net_state.iteration).shape[0])
    if not 0 <= env_index < n_envs:
        raise ValueError(f"--env-index {env_index} is out of range: the checkpoint has {n_envs} envs")
    state = jax.tree_util.tree_map(lambda x: np.asarray(x)[env_index], carry.net_state)
    topo = experiment.topology
    src, dst, blocks = edges(topo)
    uses_positions = run.network.weight_distribution == "uniselector"
    tensors = {
        "edge_src": src.astype(np.int16), "edge_dst": dst.astype(np.int16),
        "weights": gather(blocks, state.w_ih, state.w_hh, state.w_ho).astype(np.float32),
        # Positions and test clocks only matter for the uniselector and a test interval.
        "positions": (gather(blocks, state.position_ih, state.position_hh, state.position_ho)
                      if uses_positions else np.zeros(0)).astype(np.int32),
        "uniselector_table": (np.asarray(params.uniselector_table)[env_index] if uses_positions
                              else np.zeros(0)).astype(np.float32),
        "exported_hidden": np.asarray(state.hidden, np.float32),
        "exported_output": np.asarray(state.output, np.float32),
        "exported_essential_reference": np.asarray(state.essential_reference, np.float32),
        "exported_essential_strikes": np.asarray(state.essential_strikes, np.int32),
        "exported_essential_best": np.asarray(state.essential_best, np.float32),
        "exported_essential_smoothed": np.asarray(state.essential_smoothed, np.float32),
        "exported_error_previous": np.asarray(state.error_previous, np.float32),
        "exported_error_before_previous": np.asarray(state.error_before_previous, np.float32),
        "exported_noise_variance": np.asarray(state.noise_variance, np.float32),
        "exported_refractory": (gather(blocks, state.refractory_ih, state.refractory_hh, state.refractory_ho)
                                if run.network.test_interval else np.zeros(0)).astype(np.int32),
    }
    # Unused positions / test clocks are stored empty (the runtime reads them as zeros).
    net = run.network
    env_cfg = run.env
    manifest = {
        "format": deploy.FORMAT, "format_version": deploy.FORMAT_VERSION,
        "topology": {"n_inputs": topo.n_inputs, "n_hidden": topo.n_hidden_padded, "n_outputs": topo.n_outputs,
                     "hidden_widths": list(net.hidden_widths), "strides": list(net.strides),
                     "feedback": net.feedback, **topo.counts()},
        "options": {**network.Choices.of(net)._asdict(),
                    # The clip the run deployed with (wider for a frozen start under the speed limit).
                    "command_limit": deployed_command_limit(run),
                    # init.speed_limit_command_cap of the run (0: none), for deploy_under.
                    "speed_limit_command_cap": float(run.init.speed_limit_command_cap),
                    **{k: getattr(net, k) for k in ("threshold", "weight_scale", "output_gain", "hidden_clip",
                                                    "test_interval", "essential_interval", "essential_shrink",
                                                    "essential_floor", "essential_patience", "essential_growth",
                                                    "essential_shrink_max", "essential_smoothing",
                                                    "essential_noise_margin", "essential_noise_window")}},
        "control_law": {"task": env_cfg.task, **run.control_law.to_dict()},
        # init.release_distance_m of the deployed run: after_steps 0 never lets go (Controller.step).
        "release": {"distance_m": float(run.init.release_distance_m), "after_steps": release_steps(run),
                    "reads": run.init.release_reads},
        "kinematics": kinematics(experiment.env.mj_model, experiment.env.index),
        "observation": {"fields": [list(f) for f in OBSERVATION_FIELDS],
                        "size": sum(size for _, size in OBSERVATION_FIELDS),
                        "error_uses": ["arm_qpos_rad (Jacobian)", "grip_pos_m", "grip_axis", "observed_handle_pos_m",
                                       "observed_valve_axis", "observed_valve_angle_rad", "target_angle_rad"],
                        "error": "turn: dq = J^T (J J^T + damping^2 I)^-1 [position_gain * (handle - grip), "
                                 "grip_axis x -valve_axis + angle_gain * clip(target - angle, +-max_angle_error_rad if > 0) * valve_axis]; "
                                 "gripper = gripper_gain * (0 - commanded finger target)"},
        "action": {"size": ACTION_SIZE, "meaning": ["joint1..joint6 target delta", "finger target delta"],
                   "arm_target_delta_rad_per_unit": env_cfg.action_scale_rad,
                   "finger_target_delta_m_per_unit": FINGER_SPEED_M_PER_STEP,
                   "finger_target_range_m": [0.0, env_cfg.scene.finger_open_m],
                   "initial_finger_target_m": scene.CLOSED_FINGER_CTRL},
        "control_dt_s": env_cfg.scene.ctrl_dt_s,
        "units": UNITS,
        "exported_iteration": int(state.iteration),
        # shape: the exported network's own handle (its env's, also in a mixed-shape run), which
        # deploy-check runs by default; config.env.shape is the run's ("mixed" for a mixed batch).
        "source": {"config_sha256": config_sha256(run), "config": run.to_dict(), "env_index": int(env_index),
                   "shape": SHAPES[int(np.asarray(carry.shape_ids)[env_index])],
                   "jax_version": jax.__version__, **source},
    }
    return manifest, tensors


def one_network(experiment, params, carry, env_index: int):
    """(NetworkParams, NetworkState) of network `env_index` alone, as jax arrays."""
    state = jax.tree_util.tree_map(lambda x: jnp.asarray(np.asarray(x)[env_index]), carry.net_state)
    one = jax.tree_util.tree_map(lambda x, ax: jnp.asarray(x if ax is None else np.asarray(x)[env_index]),
                                 params, experiment.params_in_axes)
    return one, state


def stablehlo_step(experiment, params, carry, env_index: int) -> Tuple[bytes, dict]:
    """jax.export of the jitted network step of one network: (serialized bytes, signature).

    Call: `jax.export.deserialize(blob).call(params_leaves, state_leaves, error [I])` ->
    (new state_leaves, command [O]), leaves in the order `signature` names them
    (jax.tree_util.tree_leaves of one_network's NetworkParams and NetworkState).
    """
    p, one = one_network(experiment, params, carry, env_index)
    p_leaves, p_def = jax.tree_util.tree_flatten(p)
    s_leaves, s_def = jax.tree_util.tree_flatten(one)
    choices = experiment.choices

    def step(params_leaves, state_leaves, error):
        new_state, command = network.step(jax.tree_util.tree_unflatten(p_def, params_leaves),
                                          jax.tree_util.tree_unflatten(s_def, state_leaves), error, choices)
        return jax.tree_util.tree_leaves(new_state), command

    shapes = lambda leaves: [jax.ShapeDtypeStruct(x.shape, x.dtype) for x in leaves]
    exported = jax.export.export(jax.jit(step))(shapes(p_leaves), shapes(s_leaves),
                                                jax.ShapeDtypeStruct((experiment.topology.n_inputs,), jnp.float32))
    names = lambda tree: [jax.tree_util.keystr(k) for k, _ in jax.tree_util.tree_flatten_with_path(tree)[0]]
    signature = {"params": names(p), "state": names(one), "error": [experiment.topology.n_inputs],
                 "choices": choices._asdict(), "jax_version": jax.__version__,
                 "note": "jax.export artifacts stay loadable for about 6 months of JAX releases"}
    return exported.serialize(), signature
