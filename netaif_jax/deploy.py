"""The NetAIF controller runtime for robots: NumPy only, no JAX, no MuJoCo.

`Controller.load("controller.netaif")` reads a deployment artifact (a safetensors file:
little-endian tensors plus a JSON manifest in its metadata, never pickle), checks its
format version and sha256 checksum, and `controller.step(observation) -> motor command`
runs the task control law (own forward kinematics for the grip-site Jacobian) and
Algorithm 1 on edge lists. It must never import jax, mujoco or anything in `envs/`: a test
runs it where `import jax` fails.
"""

from __future__ import annotations

import hashlib
import json
import math
import struct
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
    header: Dict[str, object] = {"__metadata__": {"netaif_manifest": _canonical(manifest).decode(),
                                                  "netaif_sha256": checksum(manifest, tensors)}}
    offset, blobs = 0, []
    for name in sorted(tensors):
        array = np.ascontiguousarray(tensors[name])
        blob = array.astype(array.dtype.newbyteorder("<"), copy=False).tobytes()
        header[name] = {"dtype": _DTYPE_NAMES[array.dtype], "shape": list(array.shape),
                        "data_offsets": [offset, offset + len(blob)]}
        offset += len(blob)
        blobs.append(blob)
    text = json.dumps(header, separators=(",", ":")).encode()
    text += b" " * (-len(text) % 8)  # safetensors pads the header to 8 bytes
    data = struct.pack("<Q", len(text)) + text + b"".join(blobs)
    with open(path, "wb") as f:
        f.write(data)
    return len(data)


def read_artifact(path: str) -> Tuple[dict, Dict[str, np.ndarray]]:
    """(manifest, tensors) of a controller file, after checking format, version, checksum and keys."""
    with open(path, "rb") as f:
        data = f.read()
    where = f"controller file {path!r}"
    if len(data) < 8:
        raise ArtifactError(f"{where} is {len(data)} bytes long: not a NetAIF controller (truncated?)")
    (header_len,) = struct.unpack("<Q", data[:8])
    if header_len > len(data) - 8:
        raise ArtifactError(f"{where}: header length {header_len} exceeds the file's {len(data)} bytes "
                            "(corrupted or not a safetensors file)")
    try:
        header = json.loads(data[8:8 + header_len])
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ArtifactError(f"{where}: header is not valid JSON ({error}); the file is corrupted") from None
    meta = header.pop("__metadata__", None)
    if not isinstance(meta, dict) or "netaif_manifest" not in meta:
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
    body = data[8 + header_len:]
    tensors = {}
    for name, info in header.items():
        try:
            dtype = _DTYPES[info["dtype"]]
            start, end = info["data_offsets"]
            shape = tuple(info["shape"])
        except (KeyError, TypeError, ValueError):
            raise ArtifactError(f"{where}: tensor {name!r} has a malformed header entry {info!r}") from None
        if not 0 <= start <= end <= len(body) or end - start != np.dtype(dtype).itemsize * math.prod(shape):
            raise ArtifactError(f"{where}: tensor {name!r} lies outside the file or has the wrong size "
                                "(truncated or corrupted)")
        tensors[name] = np.frombuffer(body[start:end], dtype=np.dtype(dtype).newbyteorder("<")).astype(
            dtype).reshape(shape)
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
        f32 = np.float32
        self.threshold, self.weight_scale = f32(o["threshold"]), f32(o["weight_scale"])
        self.output_gain, self.hidden_clip = f32(o["output_gain"]), f32(o["hidden_clip"])
        self.test_interval, self.essential_interval = int(o["test_interval"]), int(o["essential_interval"])
        self.essential_shrink, self.essential_floor = f32(o["essential_shrink"]), f32(o["essential_floor"])
        # Added after format 1 shipped: files without it mean Ashby's immediate step (1).
        self.essential_patience = int(o.get("essential_patience", 1))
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
            self.refractory = self.exported["refractory"].astype(np.int32).copy()
            self.iteration = self.exported_iteration
        else:
            self.hidden = np.zeros(self.n_hidden, np.float32)
            self.output = np.zeros(self.n_outputs, np.float32)
            self.reference = np.zeros(self.n_inputs, np.float32)
            self.strikes = np.zeros(self.n_inputs, np.int32)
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
        if self.test_interval:
            reset &= self.refractory == 0
        if self.essential_test != "none" and self.iteration > 0 and self.iteration % self.essential_interval == 0:
            reset |= self._essential(inputs)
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
            np.minimum(np.maximum(command, -1.0, out=command), 1.0, out=command)
        elif self.output_mapping == "tanh":
            command = np.tanh(command)
        self.weights, self.hidden, self.output = w, hidden, output
        self.iteration += 1
        self.resets_last = int(idx.size)
        self.resets_total += self.resets_last
        return command

    def _essential(self, inputs: np.ndarray) -> np.ndarray:
        """Edges Ashby's essential-variable test redraws at this (test) iteration
        (see network._essential_redraw); step calls it every essential_interval iterations."""
        none = np.zeros(self.n_edges, bool)
        magnitude = np.abs(inputs)
        keep = np.float32(1.0) - self.essential_shrink
        reference = self.reference
        self.reference = magnitude.copy()
        if self.essential_test == "network":
            norm = np.linalg.norm(inputs)
            failed = np.full(self.n_inputs, (norm > self.essential_floor) & (norm > keep * np.linalg.norm(reference)))
        else:
            failed = (magnitude > self.essential_floor) & (magnitude > keep * reference)
        self.strikes = np.where(failed, self.strikes + 1, 0).astype(np.int32)
        bad = self.strikes >= self.essential_patience
        self.strikes[bad] = 0
        if self.essential_test == "network":
            return none | bool(bad[0])
        bad_padded = np.append(bad, False)  # index -1: edges no channel owns
        return bad_padded[self.edge_input_channel] | bad_padded[self.edge_output_channel]
