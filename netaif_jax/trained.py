"""The trained-controller protocol: start a run's networks from the weights of an earlier run.

The paper's Section 4 deploys the trained network's stored weights "without requiring
retraining"; its Experiment 3 tests that network under valve motion and sensor noise.
`load(path)` reads the trained networks of a run folder's orbax checkpoint or of a controller
file (`netaif export`); `assign` picks each env's network (RunConfig.init.assignment); `apply`
puts those weights into a freshly initialised Carry, so everything else of the run (valves,
models, noise, clocks, signals) is the new run's own. What Algorithm 1 does afterwards is
RunConfig.init.mode, resolved into network.redraws by config.resolve_init.
Nothing here changes a run from random weights: RunConfig.init.path empty means no start.
"""

from __future__ import annotations

import dataclasses
import os
from typing import Dict, Optional, Sequence, Tuple

import numpy as np

from envs.config_util import ConfigError, fail
from envs.valve.config import SHAPES
from netaif_jax.config import TRAINED_NETWORK_FIELDS, RunConfig


@dataclasses.dataclass
class TrainedNetworks:
    """N stored networks, as numpy arrays with a leading axis N.

    w_ih [N, I, H], w_hh [N, H, H], w_ho [N, H, O]; position_* the same shapes (int32,
    uniselector positions); uniselector_table [N, U]; final_error_deg [N] |valve error| at the
    end of training (inf where unknown); shape_ids [N] int32 handle shape (-1: any).
    config: the training run's RunConfig; source: what is recorded in init.source.
    """

    w_ih: np.ndarray
    w_hh: np.ndarray
    w_ho: np.ndarray
    position_ih: np.ndarray
    position_hh: np.ndarray
    position_ho: np.ndarray
    uniselector_table: np.ndarray
    final_error_deg: np.ndarray
    shape_ids: np.ndarray
    config: RunConfig
    source: Dict

    @property
    def count(self) -> int:
        return int(self.final_error_deg.shape[0])


def _checkpoint_dir(path: str) -> Optional[str]:
    for candidate in (os.path.join(path, "checkpoints"), path):
        if os.path.isdir(candidate):
            return candidate
    return None


def load(path: str, step: Optional[int] = None) -> TrainedNetworks:
    """The trained networks stored at `path`: a run folder (or its checkpoints/ folder) or a
    controller file. Fails with a clear error on anything else."""
    if not path:
        fail("init.path", path, "is empty: there is no trained start to load")
    if os.path.isfile(path):
        return _from_controller(path)
    directory = _checkpoint_dir(path)
    if directory is None:
        fail("init.path", path, "must be a run folder with checkpoints (netaif run --checkpoint-every) "
             "or a controller file (netaif export); nothing is there")
    return _from_checkpoint(directory, step)


def _from_checkpoint(directory: str, step: Optional[int]) -> TrainedNetworks:
    import jax
    from netaif_jax import checkpoint, rollout
    if checkpoint.latest_step(directory) is None:
        fail("init.path", directory, "holds no checkpoint: train with netaif run --checkpoint-every K")
    record = checkpoint.read_record(directory, step)
    config = RunConfig.from_dict(record["config"])
    experiment = rollout.Experiment(config)
    params, carry, done, record = checkpoint.restore(directory, experiment, step)
    state = jax.tree_util.tree_map(np.asarray, carry.net_state)
    table = np.asarray(params.uniselector_table)
    final = np.abs(np.asarray(carry.env_state.info["angle_error_deg"]))
    source = {"kind": "run", "path": os.path.abspath(directory), "iterations_done": int(done),
              "seed": config.seed, "envs": config.envs, "config": config.to_dict(),
              "converged": int(np.sum(final <= config.tolerance_deg))}
    return TrainedNetworks(state.w_ih, state.w_hh, state.w_ho, state.position_ih, state.position_hh,
                           state.position_ho, table, final, np.asarray(carry.shape_ids, np.int32), config, source)


def _from_controller(path: str) -> TrainedNetworks:
    from netaif_jax import deploy, export, topology
    from netaif_jax.config import n_channels
    manifest, tensors = deploy.read_artifact(path)
    config = RunConfig.from_dict(manifest["source"]["config"])
    channels = n_channels()
    topo = topology.build(config.network, channels, channels)
    _, _, blocks = export.edges(topo)
    dense = {"ih": np.zeros(topo.input_hidden.shape, np.float32), "hh": np.zeros(topo.hidden_hidden.shape, np.float32),
             "ho": np.zeros(topo.hidden_output.shape, np.float32)}
    positions = {name: np.zeros(a.shape, np.int32) for name, a in dense.items()}
    weights = tensors["weights"].astype(np.float32)
    stored_positions = tensors["positions"].astype(np.int32)
    start = 0
    for name, rows, cols in blocks:
        stop = start + len(rows)
        dense[name][rows, cols] = weights[start:stop]
        if stored_positions.size:
            positions[name][rows, cols] = stored_positions[start:stop]
        start = stop
    table = tensors["uniselector_table"].astype(np.float32)
    if not table.size:   # stored empty when the distribution is not the uniselector
        table = np.zeros(config.network.uniselector_positions, np.float32)
    index = int(manifest["source"].get("env_index", 0))
    # The exported network's own handle (source.shape; files before it: the run's, if one shape).
    shape = manifest["source"].get("shape", config.env.shape)
    shape_id = SHAPES.index(shape) if shape in SHAPES else -1
    final = float(manifest["source"].get("final_error_deg", np.inf))
    source = {"kind": "controller", "path": os.path.abspath(path), "env_index": index,
              "iterations_done": int(manifest["source"].get("iterations_done", manifest.get("exported_iteration", 0))),
              "seed": config.seed, "envs": config.envs, "config": config.to_dict()}
    one = lambda a: a[None]  # noqa: E731
    return TrainedNetworks(one(dense["ih"]), one(dense["hh"]), one(dense["ho"]), one(positions["ih"]),
                           one(positions["hh"]), one(positions["ho"]), one(table), np.asarray([final], np.float32),
                           np.asarray([shape_id], np.int32), config, source)


# A trained run folder's validated choice of networks: {"init_networks": [i, ...], "chosen_by": ...,
# ...}, written when a validation's rule has chosen (scripts/experiment3/select_networks.py's
# select.json names the candidates; the record says which rule judged them).
# RunConfig.init.networks_from_deployment reads it.
DEPLOYMENT_FILE = "deployment.json"


def deployment_networks(path: str) -> Tuple[int, ...]:
    """The stored networks the folder's deployment.json names (empty: the folder has none;
    ConfigError: a file whose init_networks is not a list of indices)."""
    import json
    file = os.path.join(path, DEPLOYMENT_FILE) if os.path.isdir(path) else ""
    if not file or not os.path.exists(file):
        return ()
    with open(file) as f:
        record = json.load(f)
    chosen = record.get("init_networks")
    if not isinstance(chosen, list) or not chosen or not all(isinstance(i, int) and i >= 0 for i in chosen):
        raise ConfigError(f"{file}: 'init_networks' must be a non-empty list of stored network indices, "
                          f"got {chosen!r}")
    return tuple(chosen)


def resolve_networks(run: RunConfig) -> RunConfig:
    """`run` with init.networks filled in from its trained folder's deployment.json, where the
    run names none and init.networks_from_deployment is on (the default); unchanged otherwise.
    Every runner starts through it (loader), and api.run writes the result into config.json."""
    init = run.init
    if not init.path or init.networks or not init.networks_from_deployment:
        return run
    chosen = deployment_networks(init.path)
    return run.replace(**{"init.networks": chosen}) if chosen else run


def check_compatible(trained: TrainedNetworks, run: RunConfig) -> None:
    """The run must read the stored weights as the training run did: same wiring and scales."""
    for name in TRAINED_NETWORK_FIELDS:
        theirs, ours = getattr(trained.config.network, name), getattr(run.network, name)
        if theirs != ours:
            fail(f"network.{name}", ours, f"must equal the trained networks' {theirs!r} (init.path "
                 f"{trained.source['path']!r}): stored weights mean something else under another value")


def assign(trained: TrainedNetworks, shape_ids: np.ndarray, assignment: str,
           networks: Sequence[int] = (), seed: int = 0, tolerance_deg: float = 0.5) -> np.ndarray:
    """Index [B] of the stored network each env gets, for the envs' handle shapes [B].

    own_index: the k-th env of a shape gets the (k mod N_shape)-th stored network of that shape
    (a run laid out as its source, env i gets network i; networks of any shape, -1, serve every
    shape); best_per_shape: every env the lowest-final-error network of its shape (ties: the
    lowest index); best: the lowest-final-error network; sample_per_shape: the envs of a shape
    get distinct networks of that shape, drawn (a permutation by `seed`, cycled when there are
    more envs than networks) from those that ended training inside tolerance_deg (all of the
    shape's if none did), so a row without per-env randomness still has n distinct networks and
    its spread is the spread over networks. `networks` (init.networks), where
    given, are the only stored networks any of them picks from, in the order given. A
    controller file (N = 1) gives its one network to every env."""
    shape_ids = np.asarray(shape_ids)
    n = trained.count
    allowed = _allowed(trained, networks)
    if n == 1:
        return np.zeros(shape_ids.shape[0], np.int64)
    if assignment == "own_index":
        chosen = np.empty(shape_ids.shape[0], np.int64)
        for shape in np.unique(shape_ids):
            candidates = _of_shape(trained, int(shape), allowed)
            mine = np.nonzero(shape_ids == shape)[0]
            chosen[mine] = candidates[np.arange(mine.size) % candidates.size]
        return chosen
    if assignment == "best":
        return np.full(shape_ids.shape[0], int(allowed[np.argmin(trained.final_error_deg[allowed])]))
    if assignment == "sample_per_shape":
        chosen = np.empty(shape_ids.shape[0], np.int64)
        rng = np.random.default_rng(seed)
        for shape in np.unique(shape_ids):
            candidates = _of_shape(trained, int(shape), allowed)
            good = candidates[np.abs(trained.final_error_deg[candidates]) <= tolerance_deg]
            pool = rng.permutation(good if good.size else candidates)
            mine = np.nonzero(shape_ids == shape)[0]
            chosen[mine] = pool[np.arange(mine.size) % pool.size]
        return chosen
    if assignment != "best_per_shape":
        fail("init.assignment", assignment, "allowed values are 'own_index', 'best_per_shape', 'best', "
             "'sample_per_shape'")
    chosen = np.empty(shape_ids.shape[0], np.int64)
    for shape in np.unique(shape_ids):
        candidates = _of_shape(trained, int(shape), allowed)
        chosen[shape_ids == shape] = candidates[np.argmin(trained.final_error_deg[candidates])]
    return chosen


def _allowed(trained: TrainedNetworks, networks: Sequence[int]) -> np.ndarray:
    """The stored network indices an assignment may pick from: `networks`, or all."""
    if not len(networks):
        return np.arange(trained.count)
    allowed = np.asarray(networks, np.int64)
    if allowed.max() >= trained.count:
        fail("init.networks", tuple(networks), f"must name stored networks 0..{trained.count - 1} of "
             f"init.path {trained.source.get('path')!r}")
    return allowed


def _of_shape(trained: TrainedNetworks, shape: int, allowed: Optional[np.ndarray] = None) -> np.ndarray:
    """Indices of the stored networks (among `allowed`, default all) trained on handle `shape`
    (or on any, -1)."""
    allowed = np.arange(trained.count) if allowed is None else allowed
    candidates = allowed[(trained.shape_ids[allowed] == shape) | (trained.shape_ids[allowed] < 0)]
    if candidates.size == 0:
        raise ConfigError(f"config field 'init.path' = {trained.source.get('path')!r} is not allowed: its trained "
                          f"networks{' in init.networks' if allowed.size < trained.count else ''} hold no "
                          f"{SHAPES[shape]} handle; train on it (env.shape), name one, or use init.assignment 'best'")
    return candidates


def chosen_record(trained: TrainedNetworks, chosen: np.ndarray) -> Dict:
    """init.source: the training run's record plus which networks were used (a short summary)."""
    unique = np.unique(chosen)
    record = dict(trained.source)
    record["networks_used"] = int(unique.size)
    record["networks_used_indices"] = [int(i) for i in unique[:64]]
    finite = trained.final_error_deg[unique]
    finite = finite[np.isfinite(finite)]
    record["used_final_error_deg_max"] = float(finite.max()) if finite.size else None
    return record


def loader(run: RunConfig):
    """The stored networks of run.init.path, checked against `run`, and a `prepare(params,
    carry)` for rollout.run_chunks that gives each env its assigned network by the carry's
    shape ids: the one way every runner (api.run, the grid runner, plant_change) starts. The
    networks assigned are init.networks, or the folder's deployment.json (resolve_networks)."""
    run = resolve_networks(run)
    networks = load(run.init.path)
    check_compatible(networks, run)

    def prepare_for(params_in_axes):
        def prepare(params, carry):
            chosen = assign(networks, np.asarray(carry.shape_ids), run.init.assignment, run.init.networks,
                            seed=run.seed, tolerance_deg=run.tolerance_deg)
            return apply(carry, params, params_in_axes, networks, chosen)
        return prepare

    return networks, prepare_for


def apply(carry, params, params_in_axes, trained: TrainedNetworks, chosen: np.ndarray):
    """(params, carry) with every env's weights, uniselector positions and table replaced by its
    chosen network's [B]. Signals, clocks, keys and the essential test's memory stay the fresh
    ones: a deployed network starts its episode as a trained network on a new valve."""
    import jax.numpy as jnp
    take = lambda a, like: jnp.asarray(a[chosen], like.dtype)  # noqa: E731
    net = carry.net_state
    net = net.replace(w_ih=take(trained.w_ih, net.w_ih), w_hh=take(trained.w_hh, net.w_hh),
                      w_ho=take(trained.w_ho, net.w_ho), position_ih=take(trained.position_ih, net.position_ih),
                      position_hh=take(trained.position_hh, net.position_hh),
                      position_ho=take(trained.position_ho, net.position_ho))
    if params_in_axes.uniselector_table == 0:
        params = params.replace(uniselector_table=take(trained.uniselector_table, params.uniselector_table))
    return params, carry.replace(net_state=net)
