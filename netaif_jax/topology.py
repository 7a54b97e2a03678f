"""Static wiring of a NetAIF network as 0/1 masks inside fixed-size padded matrices.

Layers: inputs (one per error channel), hidden layers, outputs (one per motor command).
All hidden nodes share one hidden vector, so Algorithm 1's `hidden_prev @ W_hh` carries the
forward links between hidden layers (one layer per iteration), and, with feedback, the
backward links and the recurrence within each layer (paper Fig. 2).

Stride s between layers A and B: node b of B listens to node a of A iff (a - b) mod s == 0.
Stride 1 is full connectivity; stride = number of channels splits the network into
independent per-channel blocks. Padding nodes have no links, so topologies padded to the
same size share array shapes and vmap together. Never put padding into the counts.
"""

from __future__ import annotations

import dataclasses
from typing import Tuple

import numpy as np

from netaif_jax.config import NetworkConfig, validate_topology


@dataclasses.dataclass(frozen=True)
class Topology:
    """Masks (float32 0/1) and layer bookkeeping; numpy, built once per config.

    input_hidden: [n_inputs, H]; hidden_hidden: [H, H]; hidden_output: [H, n_outputs],
    with H = padded hidden size. layer_of_hidden: [H] layer index of each hidden node (-1 padding).
    """

    input_hidden: np.ndarray
    hidden_hidden: np.ndarray
    hidden_output: np.ndarray
    layer_of_hidden: np.ndarray
    n_inputs: int
    n_outputs: int
    hidden_widths: Tuple[int, ...]

    @property
    def n_hidden_padded(self) -> int:
        return self.hidden_hidden.shape[0]

    @property
    def nodes(self) -> int:
        return self.n_inputs + int(sum(self.hidden_widths)) + self.n_outputs

    @property
    def connections(self) -> int:
        return int(self.input_hidden.sum() + self.hidden_hidden.sum() + self.hidden_output.sum())

    @property
    def bytes(self) -> int:
        """Storage as the paper's Table 7 counts it: 8 bytes a connection, 4 a node.

        (A float32 weight plus an int32 index per connection, a float32 signal per node;
        this reproduces Table 7 exactly: 8 * 1,872 + 4 * 332 = 16,304.)
        """
        return 8 * self.connections + 4 * self.nodes

    def counts(self) -> dict:
        return {"nodes": self.nodes, "connections": self.connections, "bytes": self.bytes}


def _strided(n_from: int, n_to: int, stride: int) -> np.ndarray:
    a = np.arange(n_from)[:, None]
    b = np.arange(n_to)[None, :]
    return ((a - b) % stride == 0).astype(np.float32)


def build(config: NetworkConfig, n_inputs: int, n_outputs: int) -> Topology:
    """Masks for `config`, padded to config.padded_hidden (or exact)."""
    validate_topology(config, n_inputs, n_outputs)
    widths = tuple(config.hidden_widths)
    n_hidden = int(sum(widths))
    padded = max(config.padded_hidden, n_hidden)
    starts = np.concatenate([[0], np.cumsum(widths)])
    layer_of = np.full(padded, -1, dtype=np.int32)
    for layer, (lo, hi) in enumerate(zip(starts[:-1], starts[1:])):
        layer_of[lo:hi] = layer

    w_ih = np.zeros((n_inputs, padded), np.float32)
    w_ih[:, starts[0]:starts[1]] = _strided(n_inputs, widths[0], config.strides[0])
    w_hh = np.zeros((padded, padded), np.float32)
    for layer in range(len(widths)):
        lo, hi = starts[layer], starts[layer + 1]
        if layer + 1 < len(widths):
            nlo, nhi = starts[layer + 1], starts[layer + 2]
            forward = _strided(widths[layer], widths[layer + 1], config.strides[layer + 1])
            w_hh[lo:hi, nlo:nhi] = forward
            if config.feedback:
                w_hh[nlo:nhi, lo:hi] = forward.T
        if config.feedback:
            w_hh[lo:hi, lo:hi] = _strided(widths[layer], widths[layer], config.strides[layer])
    w_ho = np.zeros((padded, n_outputs), np.float32)
    lo, hi = starts[-2], starts[-1]
    w_ho[lo:hi, :] = _strided(widths[-1], n_outputs, config.strides[-1])
    return Topology(w_ih, w_hh, w_ho, layer_of, n_inputs, n_outputs, widths)
