"""The NetAIF controller runtime for robots: NumPy only, no JAX, no MuJoCo.

`Controller.load("controller.netaif")` reads a deployment artifact (a safetensors file:
little-endian tensors plus a JSON manifest in its metadata, never pickle; read and written by
the safetensors library), checks its
format version and sha256 checksum, and `controller.step(observation) -> motor command`
runs the task control law (own forward kinematics for the grip-site Jacobian) and
Algorithm 1 on edge lists. It must never import jax, mujoco or anything in `envs/`: a test
runs it where `import jax` fails.
"""

from __future__ import annotations

import hashlib
import json
import time
from typing import Callable, Dict, Optional, Tuple

import numpy as np

FORMAT = "netaif-controller"
FORMAT_VERSION = 1
# Manifest keys the runtime needs, as dotted paths: a file lacking one is refused by name.
REQUIRED_KEYS = (
    "format", "format_version", "topology.n_inputs", "topology.n_hidden", "topology.n_outputs",
    "options.signal_rule", "options.weight_distribution", "options.output_mapping",
    "options.essential_test", "options.uniselector_positions", "options.threshold",
    "options.weight_scale", "options.output_gain", "options.hidden_clip", "options.test_interval",
    "options.essential_interval", "options.essential_shrink", "options.essential_floor",
    "control_law.task", "control_law.angle_gain", "control_law.position_gain", "control_law.damping",
    "control_law.gripper_gain", "kinematics.bodies", "kinematics.site_pos", "observation.fields",
    "action.size", "action.finger_target_delta_m_per_unit", "action.finger_target_range_m",
    "action.initial_finger_target_m", "control_dt_s", "source.config_sha256",
)
REQUIRED_TENSORS = ("edge_src", "edge_dst", "weights", "positions", "uniselector_table",
                    "exported_hidden", "exported_output", "exported_essential_reference",
                    "exported_refractory")
_DTYPES = {"F32": np.float32, "F64": np.float64, "I32": np.int32, "I16": np.int16, "I64": np.int64,
           "U8": np.uint8}
_DTYPE_NAMES = {np.dtype(v): k for k, v in _DTYPES.items()}


class ArtifactError(ValueError):
    """A controller file that must not be run: the message says what is wrong with it."""


# ----- the file format ------------------------------------------------------------------------
def checksum(manifest: dict, tensors: Dict[str, np.ndarray]) -> str:
    """sha256 of the canonical manifest JSON and every tensor (name, dtype, shape, bytes), by name."""
    digest = hashlib.sha256(_canonical(manifest))
    for name in sorted(tensors):
        array = np.ascontiguousarray(tensors[name])
        digest.update(f"{name}|{_DTYPE_NAMES[array.dtype]}|{list(array.shape)}|".encode())
        digest.update(array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes())
    return digest.hexdigest()


def _canonical(manifest: dict) -> bytes:
    return json.dumps(manifest, sort_keys=True, separators=(",", ":")).encode()


def write_artifact(path: str, manifest: dict, tensors: Dict[str, np.ndarray]) -> int:
    """Writes a safetensors file with the manifest and its checksum in `__metadata__`. Returns bytes."""
    from safetensors.numpy import save
    metadata = {"netaif_manifest": _canonical(manifest).decode(), "netaif_sha256": checksum(manifest, tensors)}
    little_endian = {name: np.ascontiguousarray(a).astype(np.asarray(a).dtype.newbyteorder("<"), copy=False)
                     for name, a in tensors.items()}
    data = save(little_endian, metadata=metadata)
    with open(path, "wb") as f:
        f.write(data)
    return len(data)


def read_artifact(path: str) -> Tuple[dict, Dict[str, np.ndarray]]:
    """(manifest, tensors) of a controller file, after checking format, version, checksum and keys.

    safetensors parses the file (and refuses malformed headers, offsets and sizes); on top of it
    this checks what makes it a NetAIF controller: the manifest, its version and the checksum."""
    from safetensors import SafetensorError, safe_open
    where = f"controller file {path!r}"
    try:
        with safe_open(path, framework="np") as f:
            meta = f.metadata() or {}
            tensors = {name: np.asarray(f.get_tensor(name)) for name in f.keys()}
    except (SafetensorError, OSError, ValueError) as error:
        raise ArtifactError(f"{where} is not a NetAIF controller: safetensors cannot read it ({error}); "
                            "the file is truncated or corrupted") from None
    if "netaif_manifest" not in meta:
        raise ArtifactError(f"{where}: missing key '__metadata__.netaif_manifest': not a NetAIF controller")
    try:
        manifest = json.loads(meta["netaif_manifest"])
    except json.JSONDecodeError as error:
        raise ArtifactError(f"{where}: manifest is not valid JSON ({error}); the file is corrupted") from None
    if manifest.get("format") != FORMAT:
        raise ArtifactError(f"{where}: format is {manifest.get('format')!r}, expected {FORMAT!r}")
    if manifest.get("format_version") != FORMAT_VERSION:
        raise ArtifactError(f"{where}: format_version {manifest.get('format_version')!r} is not supported; "
                            f"this runtime reads version {FORMAT_VERSION} (export again, or update netaif_jax)")
    expected = meta.get("netaif_sha256")
    actual = checksum(manifest, tensors)
    if expected != actual:
        raise ArtifactError(f"{where}: checksum mismatch (stored {expected}, computed {actual}): "
                            "the file is corrupted or was modified; refusing to run it")
    for key in REQUIRED_KEYS:
        node = manifest
        for part in key.split("."):
            if not isinstance(node, dict) or part not in node:
                raise ArtifactError(f"{where}: manifest is missing key {key!r}")
            node = node[part]
    for name in REQUIRED_TENSORS:
        if name not in tensors:
            raise ArtifactError(f"{where}: missing tensor {name!r}")
    return manifest, tensors


# ----- Algorithm 1 on edge lists ---------------------------------------------------------------
class Network:
    """One NetAIF network on its connections only (E edges), equal to network.apply.

    Edges are ordered input->hidden, hidden->hidden, hidden->output. Edge e carries the
    signal of source node edge_src[e] in the vector [inputs (I), hidden_prev (H)] to node
    edge_dst[e] of [hidden (H), outputs (O)]. Candidate redraws come from a NumPy
    Generator (its own stream; JAX's threefry stream is not reproduced), or are passed in.
    """

    def __init__(self, manifest: dict, tensors: Dict[str, np.ndarray], seed: int = 0):
        o = manifest["options"]
        t = manifest["topology"]
        self.n_inputs, self.n_hidden, self.n_outputs = int(t["n_inputs"]), int(t["n_hidden"]), int(t["n_outputs"])
        self.signal_rule, self.distribution = o["signal_rule"], o["weight_distribution"]
        self.output_mapping, self.essential_test = o["output_mapping"], o["essential_test"]
        self.uniselector_positions = int(o["uniselector_positions"])
        # network.redraws (files before the option: "on"): "essential" drops the threshold rule,
        # "off" every redraw (a frozen network, the trained protocol's default).
        self.redraws = o.get("redraws", "on")
        if self.redraws not in ("on", "essential", "off"):
            raise ArtifactError(f"options.redraws = {self.redraws!r} is not one this runtime knows "
                                "('on', 'essential', 'off')")
        f32 = np.float32
        self.threshold, self.weight_scale = f32(o["threshold"]), f32(o["weight_scale"])
        self.output_gain, self.hidden_clip = f32(o["output_gain"]), f32(o["hidden_clip"])
        self.command_limit = f32(o.get("command_limit", 1.0))  # artifacts before the option: the env's range
        self.speed_limit_command_cap = float(o.get("speed_limit_command_cap", 0.0))  # files before it: none
        self.test_interval, self.essential_interval = int(o["test_interval"]), int(o["essential_interval"])
        self.essential_shrink, self.essential_floor = f32(o["essential_shrink"]), f32(o["essential_floor"])
        # Added after format 1 shipped: files without it mean Ashby's immediate step (1).
        self.essential_patience = int(o.get("essential_patience", 1))
        self.essential_growth = f32(o.get("essential_growth", 0.0))
        self.essential_shrink_max = f32(o.get("essential_shrink_max", 0.0))
        # network.essential_noise (files before the options: off)
        self.essential_smoothing = f32(o.get("essential_smoothing", 0.0))
        self.essential_noise_margin = f32(o.get("essential_noise_margin", 0.0))
        self.essential_noise_rate = f32(1.0 / int(o.get("essential_noise_window", 50)))
        self.src = tensors["edge_src"].astype(np.intp)
        self.dst = tensors["edge_dst"].astype(np.intp)
        n_forward = int(np.sum(self.dst < self.n_hidden))  # edges into hidden nodes come first
        if not np.all(self.dst[:n_forward] < self.n_hidden) or not np.all(self.dst[n_forward:] >= self.n_hidden):
            raise ArtifactError("edge_dst: edges into hidden nodes must precede edges into outputs")
        self.n_into_hidden = n_forward
        self.src_of_output_edges = self.src[n_forward:] - self.n_inputs   # hidden index
        self.dst_of_output_edges = self.dst[n_forward:] - self.n_hidden   # output index
        self.dst_of_hidden_edges = self.dst[:n_forward]
        # Essential test "channel": error input i owns the edges leaving input i and entering output i.
        n_ch = min(self.n_inputs, self.n_outputs)
        self.edge_input_channel = np.where(self.src < self.n_inputs, self.src, -1)
        self.edge_input_channel[n_forward:] = -1
        self.edge_output_channel = np.full(len(self.src), -1)
        out_ch = self.dst_of_output_edges
        self.edge_output_channel[n_forward:] = np.where(out_ch < n_ch, out_ch, -1)
        self.exported_weights = tensors["weights"].astype(np.float32)
        zeros_if_empty = lambda a: a if a.size else np.zeros(len(self.src), a.dtype)  # unused: stored empty
        self.exported_positions = zeros_if_empty(tensors["positions"].astype(np.int32))
        self.table = tensors["uniselector_table"].astype(np.float32)
        self.exported = {k: tensors[f"exported_{k}"] for k in ("hidden", "output", "essential_reference")}
        self.exported["essential_strikes"] = tensors.get(
            "exported_essential_strikes", np.zeros(self.n_inputs, np.int32)).astype(np.int32)
        self.exported["essential_best"] = tensors.get(
            "exported_essential_best", np.full(self.n_inputs, np.inf, np.float32)).astype(np.float32)
        for name in ("essential_smoothed", "error_previous", "error_before_previous", "noise_variance"):
            self.exported[name] = tensors.get(f"exported_{name}", np.zeros(self.n_inputs, np.float32)).astype(np.float32)
        self.exported["refractory"] = zeros_if_empty(tensors["exported_refractory"].astype(np.int32))
        self.exported_iteration = int(manifest.get("exported_iteration", 0))
        self.rng = np.random.default_rng(seed)
        self._source = np.zeros(self.n_inputs + self.n_hidden, np.float32)  # step's scratch buffers
        self._reset = np.zeros(len(self.src), bool)
        self._signal = np.zeros(len(self.src), np.float32)
        self.reset()

    @property
    def n_edges(self) -> int:
        return len(self.src)

    def reset(self, from_export: bool = False, seed: Optional[int] = None) -> None:
        """Trained weights, zero signals and clocks; from_export: the whole state as exported."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.weights = self.exported_weights.copy()
        self.positions = self.exported_positions.copy()
        if from_export:
            self.hidden = self.exported["hidden"].astype(np.float32).copy()
            self.output = self.exported["output"].astype(np.float32).copy()
            self.reference = self.exported["essential_reference"].astype(np.float32).copy()
            self.strikes = self.exported["essential_strikes"].copy()
            self.best = self.exported["essential_best"].copy()
            self.smoothed = self.exported["essential_smoothed"].copy()
            self.previous = self.exported["error_previous"].copy()
            self.before_previous = self.exported["error_before_previous"].copy()
            self.noise_variance = self.exported["noise_variance"].copy()
            self.refractory = self.exported["refractory"].astype(np.int32).copy()
            self.iteration = self.exported_iteration
        else:
            self.hidden = np.zeros(self.n_hidden, np.float32)
            self.output = np.zeros(self.n_outputs, np.float32)
            self.reference = np.zeros(self.n_inputs, np.float32)
            self.strikes = np.zeros(self.n_inputs, np.int32)
            self.best = np.full(self.n_inputs, np.inf, np.float32)
            self.smoothed = np.zeros(self.n_inputs, np.float32)
            self.previous = np.zeros(self.n_inputs, np.float32)
            self.before_previous = np.zeros(self.n_inputs, np.float32)
            self.noise_variance = np.zeros(self.n_inputs, np.float32)
            self.refractory = np.zeros(self.n_edges, np.int32)
            self.iteration = 0
        self.resets_total = 0
        self.resets_last = 0

    def _draw(self, reset: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        n = len(reset)
        if self.distribution == "uniform":
            values = self.rng.random(n, np.float32)
            values *= np.float32(2.0)
            values -= np.float32(1.0)
            values *= self.weight_scale  # the same float32 operations, in place
            return values, None  # None: positions stay (only the uniselector steps them)
        if self.distribution == "gaussian":
            return self.rng.standard_normal(n, np.float32) * self.weight_scale, None
        positions = (self.positions[reset] + 1) % self.uniselector_positions
        return self.table[positions], positions

    def step(self, error: np.ndarray, candidates: Optional[Tuple[np.ndarray, np.ndarray]] = None) -> np.ndarray:
        """One iteration of Algorithm 1 on error [I]; returns the motor command [O].

        candidates: optional (values [E], positions [E]) per edge, e.g. JAX's draw for this
        iteration in edge order; without it, resetting edges draw from this network's Generator.
        """
        inputs = np.asarray(error, np.float32)
        hidden_prev, w = self.hidden, self.weights
        source = self._source
        source[:self.n_inputs] = inputs
        source[self.n_inputs:] = hidden_prev
        taken = source.take(self.src)  # each edge's source signal [E]
        carried = taken * w
        if self.signal_rule == "carried":
            signal = np.abs(carried, out=self._signal)
        elif self.signal_rule == "presynaptic":
            signal = np.abs(source)[self.src]
        else:
            signal = np.abs(np.concatenate((hidden_prev, self.output)))[self.dst]
        reset = np.greater(signal, self.threshold, out=self._reset)
        if self.redraws != "on":
            reset[:] = False
        elif self.test_interval:
            reset &= self.refractory == 0
        tested, margin = self._essential_noise(inputs)
        if self.essential_test != "none" and self.redraws != "off":
            due = self.iteration > 0 and self.iteration % self.essential_interval == 0
            if due or self.essential_growth > 0:  # the growth bound is tested every iteration
                reset |= self._essential(tested, due, margin)
        idx = reset.nonzero()[0]
        if idx.size:
            if candidates is None:
                values, positions = self._draw(idx)
            else:
                values, positions = candidates[0][idx], candidates[1][idx]
            w[idx] = values  # in place: self.weights is this network's own copy
            if positions is not None:
                self.positions[idx] = positions
            np.multiply(taken, w, out=carried)
        if self.test_interval:  # the per-edge refractory clock, in place (int32 throughout)
            clock = self.refractory
            clock -= 1
            np.maximum(clock, 0, out=clock)
            clock[idx] = self.test_interval
        k = self.n_into_hidden
        hidden = np.bincount(self.dst_of_hidden_edges, carried[:k], self.n_hidden).astype(np.float32)
        if self.hidden_clip > 0:  # np.clip's Python wrapper costs more than these two ufuncs
            np.minimum(np.maximum(hidden, -self.hidden_clip, out=hidden), self.hidden_clip, out=hidden)
        output = np.bincount(self.dst_of_output_edges, hidden.take(self.src_of_output_edges) * w[k:],
                             self.n_outputs).astype(np.float32)
        command = self.output_gain * output
        if self.output_mapping == "clip":
            np.minimum(np.maximum(command, -self.command_limit, out=command), self.command_limit, out=command)
        elif self.output_mapping == "tanh":
            command = self.command_limit * np.tanh(command)
        self.weights, self.hidden, self.output = w, hidden, output
        self.iteration += 1
        self.resets_last = int(idx.size)
        self.resets_total += self.resets_last
        return command

    def _essential_noise(self, inputs: np.ndarray):
        """network.essential_noise: (the error the tests read [I], their noise margin [I]); updates
        the smoothed error, the last two errors and the noise variance (every iteration)."""
        alpha = self.essential_smoothing
        one = np.float32(1.0)
        smoothed = inputs.copy() if self.iteration == 0 or alpha <= 0 else (alpha * self.smoothed + (one - alpha) * inputs)
        if self.iteration >= 2 and self.essential_noise_margin > 0:
            second = inputs - np.float32(2.0) * self.previous + self.before_previous
            self.noise_variance = (self.noise_variance + self.essential_noise_rate * (
                second * second / np.float32(6.0) - self.noise_variance)).astype(np.float32)
        self.smoothed = smoothed.astype(np.float32)
        self.before_previous, self.previous = self.previous, inputs.copy()
        if self.essential_noise_margin > 0:
            passed = np.sqrt((one - alpha) / (one + alpha))
            margin = (self.essential_noise_margin * passed * np.sqrt(self.noise_variance)).astype(np.float32)
        else:
            margin = np.zeros(self.n_inputs, np.float32)
        return (self.smoothed if alpha > 0 else inputs), margin

    def _essential(self, inputs: np.ndarray, due: bool = True, margin: Optional[np.ndarray] = None) -> np.ndarray:
        """Edges Ashby's essential-variable tests redraw at this iteration (see
        network._essential_redraw): the interval test when `due`, the growth bound always;
        inputs: the error the tests read, margin: their noise margin (network.essential_noise)."""
        magnitude = np.abs(inputs)
        margin = np.zeros(self.n_inputs, np.float32) if margin is None else margin
        if self.essential_test == "network":
            margin = np.full(self.n_inputs, np.linalg.norm(margin), np.float32)
        floor = np.maximum(self.essential_floor, margin)
        bad = np.zeros(self.n_inputs, bool)
        if due:
            keep = np.float32(1.0) - self.essential_shrink
            reference = self.reference
            self.reference = magnitude.copy()
            def kept(ref):  # network._kept_level
                level = keep * ref
                return np.maximum(level, ref - self.essential_shrink_max) if self.essential_shrink_max > 0 else level
            if self.essential_test == "network":
                norm = np.linalg.norm(inputs)
                failed = (norm > floor) & (norm > kept(np.linalg.norm(reference)) + margin)
            else:
                failed = (magnitude > floor) & (magnitude > kept(reference) + margin)
            self.strikes = np.where(failed, self.strikes + 1, 0).astype(np.int32)
            bad = self.strikes >= self.essential_patience
        size = np.full(self.n_inputs, np.linalg.norm(inputs), np.float32) if self.essential_test == "network" \
            else magnitude
        if self.essential_growth > 0:
            bad = bad | ((size > floor) & (size > (np.float32(1.0) + self.essential_growth) * self.best + margin))
        self.strikes[bad] = 0
        self.best = np.where(bad, size, np.minimum(self.best, size)).astype(np.float32)
        if self.essential_test == "network":
            return np.full(self.n_edges, bool(bad[0]))
        bad_padded = np.append(bad, False)  # index -1: edges no channel owns
        return bad_padded[self.edge_input_channel] | bad_padded[self.edge_output_channel]


# ----- the task control law --------------------------------------------------------------------
class Kinematics:
    """Forward kinematics of the arm's hinge chain and the grip-site Jacobian [6, n_joints].

    MuJoCo's convention (body frame = parent * (pos, quat), then the hinge turns about its
    axis through its anchor). Each joint's transform is P + sin(q) Q + (1 - cos(q)) R with
    4x4 constants (fixed bodies folded in), so a step costs ~25 small NumPy operations.
    """

    def __init__(self, spec: dict):
        fixed = np.eye(4)
        p_list, q_list, r_list, axes, anchors, q0 = [], [], [], [], [], []
        for body in spec["bodies"]:  # root to tip; each with at most one hinge joint
            frame = np.eye(4)
            frame[:3, :3] = _quat_to_mat(np.asarray(body["quat"], float))
            frame[:3, 3] = body["pos"]
            fixed = fixed @ frame
            joint = body.get("joint")
            if joint is None:
                continue
            axis = np.asarray(joint["axis"], float)
            axis = axis / np.linalg.norm(axis)
            jpos = np.asarray(joint["pos"], float)
            to_anchor, from_anchor, k4 = np.eye(4), np.eye(4), np.zeros((4, 4))
            to_anchor[:3, 3], from_anchor[:3, 3] = jpos, -jpos
            k4[:3, :3] = [[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]]
            m = fixed @ to_anchor
            p_list.append(m @ from_anchor)
            q_list.append(m @ k4 @ from_anchor)
            r_list.append(m @ k4 @ k4 @ from_anchor)
            axes.append(axis)
            anchors.append(np.append(jpos, 1.0))
            q0.append(float(joint.get("qpos0", 0.0)))
            fixed = np.eye(4)
        self.n_joints = len(axes)
        self.p, self.q, self.r = np.array(p_list), np.array(q_list), np.array(r_list)   # [n, 4, 4]
        self.axes = np.array(axes)[:, :, None]                                         # [n, 3, 1]
        self.anchors = np.array(anchors)[:, :, None]                                   # [n, 4, 1]
        self.qpos0 = np.array(q0)
        self.site = fixed @ np.append(np.asarray(spec["site_pos"], float), 1.0)       # in the last joint's frame
        self._frames = np.empty((self.n_joints, 4, 4))

    def site_jacobian(self, qpos: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(Jacobian [6, n] rows linear m/rad then angular, site position [3]) at joint angles qpos."""
        angle = np.asarray(qpos, float) - self.qpos0
        local = self.p + np.sin(angle)[:, None, None] * self.q + (1.0 - np.cos(angle))[:, None, None] * self.r
        frames = self._frames
        frames[0] = local[0]
        for k in range(1, self.n_joints):
            np.matmul(frames[k - 1], local[k], out=frames[k])
        axes = (frames[:, :3, :3] @ self.axes)[:, :, 0]          # [n, 3] world joint axes
        site = frames[-1, :3] @ self.site
        lever = site - (frames[:, :3] @ self.anchors)[:, :, 0]
        jacobian = np.empty((6, self.n_joints))
        jacobian[:3] = (axes[:, _YZX] * lever[:, _ZXY] - axes[:, _ZXY] * lever[:, _YZX]).T  # axis x lever
        jacobian[3:] = axes.T
        return jacobian, site


_YZX, _ZXY = np.array([1, 2, 0]), np.array([2, 0, 1])


def _quat_to_mat(q: np.ndarray) -> np.ndarray:
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


class TurnLaw:
    """control_laws.turn_error on the flat observation: [dq_1..dq_6, gripper] (desired - current)."""

    def __init__(self, manifest: dict):
        law = manifest["control_law"]
        if law["task"] != "turn":
            raise ArtifactError(f"control_law.task {law['task']!r}: this runtime implements 'turn' only")
        self.angle_gain, self.position_gain = float(law["angle_gain"]), float(law["position_gain"])
        self.damping, self.gripper_gain = float(law["damping"]), float(law["gripper_gain"])
        self.max_angle_error_rad = float(law.get("max_angle_error_rad", 0.0))  # artifacts before it: off
        self.grasp_position_trust = float(law.get("grasp_position_trust", 0.0))   # control_laws.held_pose
        self.grasp_axis_trust = float(law.get("grasp_axis_trust", 0.0))
        if float(law.get("held_angle_time_s", 0.0)) > 0:   # needs the tool's twist: not in this runtime
            raise ArtifactError(f"control_law.held_angle_time_s={law['held_angle_time_s']}: the held-angle "
                                "estimate is not in this runtime; export with it at 0")
        # The law's state (control_laws.LawState): feed-forward of the observed pose's rate
        # (lead_time_s) and the held grasp's smoothed position offset (held_position_time_s,
        # held_position_deadband_m), as control_laws.led_pose and held_estimate compute them.
        self.lead_time_s = float(law.get("lead_time_s", 0.0))
        self.held_position_time_s = float(law.get("held_position_time_s", 0.0))
        self.held_position_deadband_m = float(law.get("held_position_deadband_m", 0.0))
        self.control_dt_s = float(manifest["control_dt_s"])
        self.reset()
        self.kinematics = Kinematics(manifest["kinematics"])
        self.slices, start = {}, 0
        for name, size in manifest["observation"]["fields"]:
            self.slices[name] = slice(start, start + size)
            start += size
        self.observation_size = start
        self.damping_eye = self.damping ** 2 * np.eye(6)

    def reset(self) -> None:
        """A new episode: the law's state as control_laws.init_law_state gives it."""
        self.steps, self.held_steps = 0, 0
        self.previous_pos, self.previous_axis = np.zeros(3), np.zeros(3)
        self.pos_rate, self.axis_rate = np.zeros(3), np.zeros(3)
        self.handle_offset = np.zeros(3)

    @staticmethod
    def _gain(dt_s: float, time_s: float) -> float:
        return -np.expm1(-dt_s / max(time_s, 1e-9))   # control_laws._smoothing_gain

    def _lead(self, pos: np.ndarray, axis: np.ndarray):
        """control_laws.led_pose: where the handle will be lead_time_s on (its smoothed rate)."""
        dt = self.control_dt_s
        gain = self._gain(dt, LEAD_RATE_TIME_S)
        if self.steps > 0:
            self.pos_rate = self.pos_rate + gain * ((pos - self.previous_pos) / dt - self.pos_rate)
            self.axis_rate = self.axis_rate + gain * ((axis - self.previous_axis) / dt - self.axis_rate)
        else:
            self.pos_rate, self.axis_rate = np.zeros(3), np.zeros(3)
        self.steps += 1
        self.previous_pos, self.previous_axis = pos.copy(), axis.copy()
        if self.lead_time_s <= 0:
            return pos, axis
        led_axis = axis + self.lead_time_s * self.axis_rate
        return pos + self.lead_time_s * self.pos_rate, led_axis / max(float(np.linalg.norm(led_axis)), 1e-9)

    def _held_position(self, observed_pos: np.ndarray, grip: np.ndarray) -> np.ndarray:
        """control_laws.held_estimate's position: grip + its smoothed offset, less the deadband."""
        self.held_steps += 1
        gain = self._gain(self.control_dt_s, self.held_position_time_s)
        self.handle_offset = self.handle_offset + gain * (observed_pos - grip - self.handle_offset)
        size = float(np.linalg.norm(self.handle_offset))
        shrink = 1.0
        if self.held_position_deadband_m > 0:
            shrink = max(size - self.held_position_deadband_m, 0.0) / max(size, 1e-12)
        return grip + shrink * self.handle_offset

    def error(self, observation: np.ndarray, finger_target_m: float) -> np.ndarray:
        """The turn law's error [7] for one observation [45]; advances the law's state (lead,
        held offset) by one control step, as control_laws.turn_error does."""
        obs = np.asarray(observation, float)
        if obs.shape != (self.observation_size,):
            raise ValueError(f"observation must have shape ({self.observation_size},), got {obs.shape}")
        s = self.slices
        observed_pos, axis = self._lead(obs[s["observed_handle_pos_m"]], obs[s["observed_valve_axis"]])
        handle = observed_pos
        if self.grasp_position_trust > 0:   # control_laws.held_pose: the turn task holds from the start
            w = self.grasp_position_trust
            handle = (1.0 - w) * handle + w * obs[s["grip_pos_m"]]
        if self.grasp_axis_trust > 0:
            w = self.grasp_axis_trust
            axis = (1.0 - w) * axis - w * obs[s["grip_axis"]]
            axis = axis / max(float(np.linalg.norm(axis)), 1e-9)
        if self.held_position_time_s > 0:   # control_laws.held_estimate replaces the trust blend
            handle = self._held_position(observed_pos, obs[s["grip_pos_m"]])
        angle_error = obs[s["target_angle_rad"]][0] - obs[s["observed_valve_angle_rad"]][0]
        if self.max_angle_error_rad > 0:   # control_laws.governed_angle_error
            angle_error = float(np.clip(angle_error, -self.max_angle_error_rad, self.max_angle_error_rad))
        twist = self.angle_gain * angle_error * axis
        position_error = handle - obs[s["grip_pos_m"]]
        tool = obs[s["grip_axis"]]
        alignment = tool[_ZXY] * axis[_YZX] - tool[_YZX] * axis[_ZXY]   # tool x (-axis)
        jacobian, _ = self.kinematics.site_jacobian(obs[s["arm_qpos_rad"]])
        task_error = np.concatenate([self.position_gain * position_error, alignment + twist])
        dq = jacobian.T @ np.linalg.solve(jacobian @ jacobian.T + self.damping_eye, task_error)
        gripper = self.gripper_gain * (0.0 - finger_target_m)
        return np.append(dq, gripper).astype(np.float32)


# control_laws.LEAD_RATE_TIME_S, mirrored (this module imports no jax; tests/test_deploy.py checks
# the two agree).
LEAD_RATE_TIME_S = 0.05


# ----- the controller --------------------------------------------------------------------------
class Controller:
    """Observation in, motor command out, at a fixed control rate; keeps its hidden state.

    The motor command [7] in [-1, 1] is what the env's action is: joint-target deltas of
    action.arm_target_delta_rad_per_unit rad per unit, and a gripper opening delta.
    """

    def __init__(self, manifest: dict, tensors: Dict[str, np.ndarray], seed: int = 0):
        self.manifest = manifest
        self.network = Network(manifest, tensors, seed)
        self.law = TurnLaw(manifest)
        action = manifest["action"]
        self.finger_delta_m = float(action["finger_target_delta_m_per_unit"])
        self.finger_low, self.finger_high = (float(v) for v in action["finger_target_range_m"])
        self.initial_finger_target_m = float(action["initial_finger_target_m"])
        self.control_dt_s = float(manifest["control_dt_s"])
        # Letting go of a valve out of reach (init.release_distance_m; files before it: off).
        release = manifest.get("release", {})
        self.release_distance_m = float(release.get("distance_m", 0.0))
        self.release_after_steps = int(release.get("after_steps", 0))
        self.release_reads = str(release.get("reads", "observed"))   # control_laws.release_distance_m
        self.reset()

    @classmethod
    def load(cls, path: str, seed: int = 0) -> "Controller":
        """Reads and verifies a controller file (raises ArtifactError naming what is wrong)."""
        manifest, tensors = read_artifact(path)
        return cls(manifest, tensors, seed)

    def deploy_under(self, arm_action_limit: float) -> None:
        """Deploy under the robot's speed limit, as a frozen trained start in JAX does
        (netaif_jax.config.deployed_command_limit): a frozen network with the clip mapping bounds
        its commands by the robot's arm limit (arm_speed_limit x control_dt / arm_target_delta)
        instead of its own cap, which only kept redraws from flinging the arm. Commands below the
        old cap are unchanged. Redrawing networks and tanh keep their cap. A file exported with
        init.speed_limit_command_cap > 0 is bounded by min(cap, arm limit), as in JAX
        (config.frozen_speed_limit_bound)."""
        net = self.network
        if net.redraws == "off" and net.output_mapping == "clip":
            cap = net.speed_limit_command_cap
            bound = min(cap, float(arm_action_limit)) if cap > 0 else max(float(net.command_limit), float(arm_action_limit))
            net.command_limit = np.float32(bound)

    def reset(self, from_export: bool = False, seed: Optional[int] = None,
              finger_target_m: Optional[float] = None) -> None:
        """A new episode: trained weights, zero signals (from_export: the exported state)."""
        self.network.reset(from_export=from_export, seed=seed)
        self.law.reset()
        self.finger_target_m = self.initial_finger_target_m if finger_target_m is None else finger_target_m
        self.far_steps, self.released_at = 0, -1

    @property
    def released(self) -> bool:
        """Whether this episode has let go (its commands are zero from then on)."""
        return self.release_after_steps > 0 and self.far_steps >= self.release_after_steps

    def error(self, observation: np.ndarray) -> np.ndarray:
        """The control law's prediction error [7] for this observation."""
        return self.law.error(observation, self.finger_target_m)

    def step(self, observation: np.ndarray) -> np.ndarray:
        """One control step: observation [45] -> motor command [7]. A file that may let go
        (release.after_steps > 0) commands zero once the observed handle has stayed farther than
        release.distance_m from the grip for that many steps (control_laws.release_count), and
        from then on for the episode."""
        command = self.network.step(self.error(observation))
        if self.release_after_steps > 0:
            if not self.released:   # the turn law holds the grasp from its first step
                s = self.law.slices
                obs = np.asarray(observation, np.float32)
                distance = float(np.linalg.norm(obs[s["observed_handle_pos_m"]] - obs[s["grip_pos_m"]]))
                if self.release_reads == "law":   # the law's handle estimate: the grasp-trust blend
                    distance = float(np.float32(1.0 - self.law.grasp_position_trust) * np.float32(distance))
                self.far_steps = self.far_steps + 1 if distance > self.release_distance_m else 0
            if self.released:
                command = np.zeros_like(command)
                if self.released_at < 0:
                    self.released_at = self.network.iteration   # as rollout's net_state.iteration
        self._track(command)
        return command

    def step_error(self, error: np.ndarray, candidates=None) -> np.ndarray:
        """One control step on a given error vector (the network alone); candidates as Network.step."""
        command = self.network.step(error, candidates)
        self._track(command)
        return command

    def _track(self, command: np.ndarray) -> None:
        # The gripper error needs the commanded opening, which the observation lacks:
        # integrate our own commands the way the robot does (clip to [-1, 1], then the range).
        delta = self.finger_delta_m * min(max(float(command[6]), -1.0), 1.0)
        self.finger_target_m = min(max(self.finger_target_m + delta, self.finger_low), self.finger_high)

    def run(self, sense: Callable[[], np.ndarray], act: Callable[[np.ndarray], None], steps: int,
            rate_hz: Optional[float] = None) -> dict:
        """Drives a robot at a fixed rate: sense -> step -> act every 1/rate_hz s (default: control_dt_s).

        Sleeps to each deadline; a step that overruns its period starts the next at once.
        Returns {'steps', 'overruns', 'step_latency_s' [steps]}.
        """
        period = 1.0 / rate_hz if rate_hz else self.control_dt_s
        latency = np.zeros(steps)
        overruns = 0
        deadline = time.perf_counter()
        for k in range(steps):
            start = time.perf_counter()
            act(self.step(sense()))
            latency[k] = time.perf_counter() - start
            deadline += period
            wait = deadline - time.perf_counter()
            if wait > 0:
                time.sleep(wait)
            else:
                overruns += 1
                deadline = time.perf_counter()
        return {"steps": steps, "overruns": overruns, "step_latency_s": latency}
