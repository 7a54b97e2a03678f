"""Checkpoints of a NetAIF run with orbax's CheckpointManager: resume bit for bit.

A checkpoint at step `done` holds the arrays (params, Carry: env state, network state with
its PRNG keys, law state, model keys, shape ids) and a JSON record (the resolved RunConfig,
the topology counts, the iteration count). It is a training artifact, opaque to anything
but orbax: the deployment artifact is written by export.py. Never restore into a run whose
config differs: that would silently continue a different experiment.
"""

from __future__ import annotations

import os
from typing import Optional, Tuple

import jax
import jax.numpy as jnp

from envs.config_util import ConfigError
from netaif_jax.config import RunConfig

# 2: the carry's failure bookkeeping (metrics.Outcome) holds its progress window start.
FORMAT = "netaif-checkpoint/2"


def _ocp():
    import orbax.checkpoint as ocp
    return ocp


def manager(directory: str, max_to_keep: Optional[int] = 3):
    """A CheckpointManager on `directory` (created if missing) keeping the last `max_to_keep`."""
    ocp = _ocp()
    options = ocp.CheckpointManagerOptions(max_to_keep=max_to_keep, create=True)
    return ocp.CheckpointManager(os.path.abspath(directory), options=options)


def save(mgr, done: int, params, carry, run: RunConfig, topology_counts: dict, wait: bool = True) -> None:
    """Saves (params, carry) and the run record as step `done` (iterations completed)."""
    ocp = _ocp()
    paths, leaves = _flat({"params": params, "carry": carry})
    from netaif_jax.config import resolve_backend
    record = {"format": FORMAT, "iterations_done": int(done), "config": resolve_backend(run).to_dict(),
              "topology": dict(topology_counts), "leaves": paths}
    mgr.save(int(done), args=ocp.args.Composite(
        state=ocp.args.StandardSave(_nonempty(leaves)),
        record=ocp.args.JsonSave(record)))
    if wait:
        mgr.wait_until_finished()


def latest_step(directory: str) -> Optional[int]:
    """The newest saved step in `directory`, or None when there is none."""
    if not os.path.isdir(directory):
        return None
    return manager(directory).latest_step()


def read_record(directory: str, step: Optional[int] = None) -> dict:
    """The JSON record (config, topology, iterations_done) of a checkpoint; no arrays loaded."""
    ocp = _ocp()
    mgr = manager(directory)
    step = mgr.latest_step() if step is None else step
    if step is None:
        raise ConfigError(f"no checkpoint in {directory!r}")
    return mgr.restore(step, args=ocp.args.Composite(record=ocp.args.JsonRestore()))["record"]


def restore(directory: str, experiment, step: Optional[int] = None,
            template: Optional[tuple] = None) -> Tuple[object, object, int, dict]:
    """(params, carry, iterations_done, record) of a checkpoint, shaped for `experiment`.

    template: (params, carry) arrays or ShapeDtypeStructs of this experiment, if at hand
    (else traced from experiment.init, which costs an MJX trace).

    Refuses a checkpoint written by another config (names the first fields that differ);
    only RESUMABLE_CHANGES (budget, chunking) may differ.
    """
    ocp = _ocp()
    mgr = manager(directory)
    step = mgr.latest_step() if step is None else step
    if step is None:
        raise ConfigError(f"no checkpoint in {directory!r}")
    record = read_record(directory, step)
    if record.get("format") != FORMAT:
        raise ConfigError(f"checkpoint {directory!r} step {step} has format {record.get('format')!r}; "
                          f"this version reads {FORMAT!r}")
    from netaif_jax.config import resolve_backend
    saved = resolve_backend(RunConfig.from_dict(record["config"]))
    if _fixed_part(saved) != _fixed_part(experiment.run):
        differ = _differences(_fixed_part(saved).to_dict(), _fixed_part(experiment.run).to_dict())
        raise ConfigError(f"checkpoint {directory!r} was written by a different config "
                          f"(differs in {', '.join(differ[:5])}); resume with the same config "
                          "or use another --out")
    params, carry = template or jax.eval_shape(experiment.init, jax.random.PRNGKey(0))
    template = {"params": params, "carry": carry}
    paths, abstract = _flat(template)
    if paths != record.get("leaves"):
        raise ConfigError(f"checkpoint {directory!r} step {step} holds a different state layout "
                          "(written by another version of the env or network)")
    state = _restore_arrays(mgr, step, template, abstract)
    return state["params"], state["carry"], int(record["iterations_done"]), record


POLICY_FORMAT = "netaif-policy-checkpoint/1"


def save_policy(directory: str, step: int, params, record: dict) -> None:
    """A trained policy's params (any pytree of arrays, e.g. brax PPO/SAC params) and a JSON
    record (method, hyperparameters, env config) as step `step` (training env steps), with
    the same CheckpointManager layout as runs."""
    ocp = _ocp()
    paths, leaves = _flat(params)
    mgr = manager(directory)
    mgr.save(int(step), args=ocp.args.Composite(
        state=ocp.args.StandardSave(_nonempty(leaves)),
        record=ocp.args.JsonSave({"format": POLICY_FORMAT, "step": int(step), "leaves": paths, **record})))
    mgr.wait_until_finished()


def restore_policy(directory: str, template, step: Optional[int] = None):
    """(params shaped like `template`, record) of a policy checkpoint; refuses another layout."""
    ocp = _ocp()
    mgr = manager(directory)
    step = mgr.latest_step() if step is None else step
    if step is None:
        raise ConfigError(f"no policy checkpoint in {directory!r}")
    record = mgr.restore(step, args=ocp.args.Composite(record=ocp.args.JsonRestore()))["record"]
    paths, abstract = _flat(jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), template))
    if record.get("format") != POLICY_FORMAT or record.get("leaves") != paths:
        raise ConfigError(f"policy checkpoint {directory!r} step {step} does not match the policy's "
                          "parameter layout (another method or network size)")
    return _restore_arrays(mgr, step, template, abstract), record


RUN_STATE_FORMAT = "netaif-rl-run-state/1"


def save_run_state(directory: str, step: int, state, record: dict) -> None:
    """A training run's whole state (any pytree of arrays: parameters, optimizer states,
    envs, replay buffer, keys, counters) and its JSON record as step `step`, written
    atomically (orbax: a temporary folder, then a rename). Only the newest step is kept:
    an older one is never read, and a replay buffer makes each one large."""
    ocp = _ocp()
    paths, leaves = _flat(state)
    mgr = manager(directory, max_to_keep=1)
    mgr.save(int(step), args=ocp.args.Composite(
        state=ocp.args.StandardSave(_nonempty(leaves)),
        record=ocp.args.JsonSave({"format": RUN_STATE_FORMAT, "step": int(step), "leaves": paths, **record})))
    mgr.wait_until_finished()


def read_run_state_record(directory: str) -> Optional[dict]:
    """The record of the newest run state in `directory`, or None when there is none."""
    if latest_step(directory) is None:
        return None
    ocp = _ocp()
    mgr = manager(directory, max_to_keep=1)
    return mgr.restore(mgr.latest_step(), args=ocp.args.Composite(record=ocp.args.JsonRestore()))["record"]


def restore_run_state(directory: str, template):
    """(state shaped like `template`, record) of the newest run state; refuses another layout
    (another method, network or env count), naming the first leaf that differs."""
    record = read_run_state_record(directory)
    if record is None:
        raise ConfigError(f"no run state in {directory!r}")
    paths, abstract = _flat(jax.tree_util.tree_map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), template))
    if record.get("format") != RUN_STATE_FORMAT or record.get("leaves") != paths:
        saved = record.get("leaves") or []
        first = next((f"{a} / {b}" for a, b in zip(saved, paths) if a != b), f"{len(saved)} / {len(paths)} leaves")
        raise ConfigError(f"run state {directory!r} does not match this run's layout (saved / now: {first})")
    mgr = manager(directory, max_to_keep=1)
    state = _restore_arrays(mgr, int(record["step"]), template, abstract)
    # orbax returns what it stored; a leaf's dtype must match the template's exactly so that the
    # restored state hits the same compiled program.
    state = jax.tree_util.tree_map(lambda x, t: jnp.asarray(x, t.dtype), state, template)
    return state, record


def _restore_arrays(mgr, step: int, template, abstract):
    """The arrays of step `step`, shaped as `template` (abstract: its flat leaves); zero-size
    leaves, which orbax does not store, are rebuilt."""
    ocp = _ocp()
    stored = mgr.restore(step, args=ocp.args.Composite(
        state=ocp.args.StandardRestore(_nonempty(abstract))))["state"]
    leaves = [stored[name] if name in stored else jnp.zeros(a.shape, a.dtype)
              for name, a in zip(_names(len(abstract)), abstract)]
    return jax.tree_util.tree_unflatten(jax.tree_util.tree_structure(template), leaves)


def _flat(tree):
    """(key paths as strings, leaves) of a pytree, in flattening order."""
    with_paths = jax.tree_util.tree_flatten_with_path(tree)[0]
    return [jax.tree_util.keystr(path) for path, _ in with_paths], [leaf for _, leaf in with_paths]


def _names(n: int):
    return [f"leaf_{i:05d}" for i in range(n)]


def _nonempty(leaves) -> dict:
    """orbax refuses zero-size arrays (MJX keeps some, e.g. `act`); they are rebuilt on restore."""
    return {name: leaf for name, leaf in zip(_names(len(leaves)), leaves) if leaf.size > 0}


# A resumed run may extend the budget or change how it is driven, never what it computes.
RESUMABLE_CHANGES = ("iterations", "chunk", "trace_every", "devices")


def _fixed_part(run: RunConfig) -> RunConfig:
    return run.replace(**{name: getattr(RunConfig(), name) for name in RESUMABLE_CHANGES})


def _differences(a: dict, b: dict, prefix: str = "") -> list:
    out = []
    for key in sorted(set(a) | set(b)):
        va, vb = a.get(key), b.get(key)
        if isinstance(va, dict) and isinstance(vb, dict):
            out += _differences(va, vb, f"{prefix}{key}.")
        elif va != vb:
            out.append(f"{prefix}{key} ({va!r} saved, {vb!r} now)")
    return out
