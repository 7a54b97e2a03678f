"""NetAIF driving MJX valve envs: one pure `(config, key) -> results`, scanned and vmapped.

`Experiment(run_config)` builds the static parts once (env, topology, choices). Its pure
functions are `init(key) -> Carry` and `advance(carry, n) -> (Carry, ChunkOutputs)`; the CLI
calls the compiled `advance` chunk by chunk for a progress bar, and `rollout(key)` runs the
whole budget in one program. Both give bit-identical results: same ops, same keys.
Python here only batches, compiles and reads results back.

On several devices (`RunConfig.devices`, or every device of a `jax.distributed` job) the env
axis is split into one block per device, and every block runs the single-device program
(`DeviceBlocks`): on the CPU in exact mode (runtime.configure) that is bit for bit a
single-device run of the whole batch.
"""

from __future__ import annotations

import time
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Callable, List, NamedTuple, Optional, Sequence

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

import envs
from netaif_jax import control_laws, metrics, network, topology
from netaif_jax.config import (RunConfig, deployed_command_limit, n_channels, release_steps, resolve_backend,
                               resolve_init, validate_devices, validate_topology)


@struct.dataclass
class ReleaseState:
    """A frozen trained start's letting go (init.release_distance_m); [B] on every field."""

    far_steps: jax.Array          # [B] int32, control steps in a row the observed grip was too far (control_laws.release_count)
    released_at: jax.Array        # [B] int32, the iteration whose command was the first held at zero (-1: never)
    # Data, not constants, so one program serves every distance and delay (a sweep may vary them).
    distance_m: jax.Array         # [B] float32, init.release_distance_m
    after_steps: jax.Array        # [B] int32, config.release_steps


@struct.dataclass
class Carry:
    """Everything a run carries between iterations; leading axis B (envs) on every field."""

    env_state: Any
    net_state: network.NetworkState
    law_state: control_laws.LawState   # [B] leaves: sub-goal and held-grasp estimates
    last_outside: jax.Array       # [B] int32, last iteration with |error| > tolerance
    outcome: metrics.Outcome      # [B] per field: failure bookkeeping (grasp lost, max error)
    model_keys: jax.Array         # [B, 2] keys the per-env models are rebuilt from
    shape_ids: jax.Array          # [B] int32 handle shape of each env (so batches can be concatenated)
    law_gains: control_laws.LawGains  # [B] per field: each env's control-law gains (sweeps vary them)
    # None unless the run may let go (config.release_steps > 0): without it the program is as it was.
    release: Optional[ReleaseState] = None


@struct.dataclass
class Template:
    """One configuration's numbers, unbatched: what a sweep stacks to vmap over configs.

    network: NetworkParams (masks, threshold, gains; the uniselector table in it is a
    placeholder, init draws one per env from the run key); law: the control-law gains;
    window_start: [] int32, the budget's progress window (metrics.progress_window_start), data
    so that one compiled init and chunk program serve every iteration budget.
    Configurations with the same static key (Experiment.static_key) differ only here.
    """

    network: network.NetworkParams
    law: control_laws.LawGains
    window_start: jax.Array
    # A frozen start's release (init.release_distance_m, config.release_steps): [] float32 m and
    # [] int32 steps, numbers of the template so one compiled program serves every value; None
    # where the run never lets go.
    release_distance_m: Optional[jax.Array] = None
    release_after_steps: Optional[jax.Array] = None


class ChunkOutputs(NamedTuple):
    error_deg: jax.Array          # [n, B] |angle error| after each iteration
    resets: jax.Array             # [n, B] weights redrawn at each iteration


def static_key(run: RunConfig) -> str:
    """What configurations must share to share compiled programs (and one sweep batch):
    everything but the numbers a Template holds (topology masks, thresholds, gains, control-law
    gains), the seed and the device count (sharding belongs to the batch program). The padded
    hidden size is part of it."""
    import json
    net = run.network
    static = run.replace(seed=0, devices=0, control_law=type(run.control_law)()).to_dict()
    static["network"] = {"choices": list(network.Choices.of(net)),
                         "padded_hidden": max(net.padded_hidden, sum(net.hidden_widths))}
    return json.dumps(static, sort_keys=True)


class Experiment:
    """The static half of a run: env, topology and compiled-program choices for a RunConfig."""

    def __init__(self, run: RunConfig, env=None, per_env_params: bool = False,
                 devices: Optional[Sequence[Any]] = None):
        """per_env_params: every params field has a leading env axis (a sweep's batch of
        configurations, see concat_trials); otherwise masks and numbers are shared.
        devices: the devices to split the envs over (default: the first run.devices of the
        job's devices, all of them for 0; a sweep passes its process's local ones)."""
        run = resolve_backend(run)  # env.backend "auto" -> what runs: checkpoints and summaries say so
        run = resolve_init(run)     # a trained start's mode -> network.redraws (config.json says so)
        self.run = run
        # Letting go (init.release_distance_m): a static choice, checked before anything compiles.
        self.release_steps = release_steps(run)
        self.env = env if env is not None else envs.make("valve", run.env)
        channels = n_channels()
        validate_topology(run.network, channels, channels)
        # Every device of the job: local ones, or all processes' under jax.distributed.
        if run.devices > jax.device_count():
            from envs.config_util import fail
            fail("devices", run.devices, f"must be <= the {jax.device_count()} device(s) there are")
        self.devices = list(devices) if devices is not None else jax.devices()[: run.devices or jax.device_count()]
        n_devices = len(self.devices)
        validate_devices(run, n_devices)
        self.n_devices = n_devices
        self.topology = topology.build(run.network, channels, channels)
        self.choices = network.Choices.of(run.network)
        self._template = None
        template_params = network.make_params(run.network, self.topology, jax.random.PRNGKey(0))
        # Masks and numeric hyperparameters are shared by the batch; each network has its own
        # uniselector table. (A sweep batches every field instead.)
        self.params_in_axes = jax.tree_util.tree_map(lambda _: 0 if per_env_params else None,
                                                     template_params).replace(uniselector_table=0)

    def static_key(self, run: Optional[RunConfig] = None) -> str:
        """static_key() of `run` (default: this experiment's run)."""
        return static_key(run or self.run)

    def template(self, run: Optional[RunConfig] = None) -> Template:
        """The Template of `run` (default: this experiment's); it must share static_key()."""
        if run is None or run is self.run:
            if self._template is None:
                self._template = self._make_template(self.run, self.topology)
            return self._template
        if self.static_key(run) != self.static_key():
            raise ValueError("configuration does not share this experiment's static key "
                             "(categorical options, padded hidden size, env, batch and budget must match)")
        channels = n_channels()
        return self._make_template(run, topology.build(run.network.replace(
            padded_hidden=self.topology.n_hidden_padded), channels, channels))

    @staticmethod
    def _make_template(run: RunConfig, topo) -> Template:
        params = network.make_params(run.network, topo, jax.random.PRNGKey(0))
        # A number of the template, not of the program: the speed limit's wider clip compiles nothing new.
        params = params.replace(command_limit=jnp.asarray(deployed_command_limit(run), jnp.float32))
        steps = release_steps(run)
        return Template(network=params,
                        law=control_laws.LawGains.of(run.control_law),
                        window_start=jnp.asarray(metrics.progress_window_start(run.iterations), jnp.int32),
                        release_distance_m=jnp.asarray(run.init.release_distance_m, jnp.float32) if steps else None,
                        release_after_steps=jnp.asarray(steps, jnp.int32) if steps else None)

    # ----- pure pieces --------------------------------------------------------------------
    def models(self, model_keys, shape_ids):
        """(batched mjx.Model, in_axes) for per-env keys [B, 2] and handle shapes [B]."""
        return self.env.randomize(model_keys, shape_ids)

    def models_of(self, carry: "Carry"):
        """(batched model, in_axes) of a carry's envs (what the chunk program steps)."""
        return self.models(carry.model_keys, carry.shape_ids)

    def underpowered(self, carry: "Carry", n: Optional[int] = None) -> np.ndarray:
        """[n] bool: envs whose arm cannot hold itself up (randomization.underpowered)."""
        from envs.valve import randomization
        if not self.strength_varies(carry):
            # Every env has the config's strength: one comparison, no models to rebuild (which
            # costs ~2.5 s of eager compiles on the CPU, paid by every run otherwise).
            weak = randomization.config_underpowered(self.env.config)
            return np.full(np.shape(carry.shape_ids)[0], weak)[:n]
        # On the host: a carry split over several devices would mix devices in randomize's
        # scatters outside the compiled program (a one-off copy at the end of a run).
        host = jax.device_get(carry)
        return randomization.underpowered(self.env, self.models_of(host)[0])[:n]

    def strength_varies(self, carry: "Carry") -> bool:
        """Whether the envs' motor strengths are drawn per env (the config's case randomizes it)."""
        from envs.valve import randomization
        return "motor_strength" in randomization.CASE_PROPERTIES[self.env.config.case]

    def params(self, key: jax.Array, template: network.NetworkParams) -> network.NetworkParams:
        """Batched params: the template's masks and numbers, one uniselector table per env [B, U]."""
        keys = jax.random.split(key, self.run.envs)
        scale = template.weight_scale
        tables = jax.vmap(lambda k: jax.random.uniform(
            k, (self.run.network.uniselector_positions,), minval=-scale, maxval=scale))(keys)
        return template.replace(uniselector_table=tables)

    def init(self, key: jax.Array, template: Optional[Template] = None):
        """(params, Carry) for run key `key` and the numbers of `template` (default: the run's).

        Each env's network gets its own key. The template is an argument, not a constant, so
        one compiled init serves every configuration with the same static key.
        """
        template = self.template() if template is None else template
        env_key, net_key, param_key = jax.random.split(key, 3)
        n = self.run.envs
        model_keys, reset_keys = jnp.split(jax.random.split(env_key, 2 * n), 2)
        shape_ids = jnp.asarray(self.env.default_shape_ids(n), jnp.int32)
        models, in_axes = self.models(model_keys, shape_ids)
        env_state = jax.vmap(self.env.reset_with, in_axes=(in_axes, 0))(models, reset_keys)
        params = self.params(param_key, template.network)
        net_state = jax.vmap(network.init_state, in_axes=(self.params_in_axes, 0, None))(
            params, jax.random.split(net_key, n), self.choices)
        carry = Carry(env_state=env_state, net_state=net_state,
                      law_state=control_laws.init_law_state(n), last_outside=jnp.zeros(n, jnp.int32),
                      outcome=metrics.init_outcome(n, template.window_start), model_keys=model_keys, shape_ids=shape_ids,
                      law_gains=jax.tree_util.tree_map(lambda g: jnp.broadcast_to(g, (n,)), template.law),
                      release=self.init_release(n, template))
        return params, carry

    def init_release(self, n: int, template: Template) -> Optional[ReleaseState]:
        """The release state of n fresh envs from the template's numbers (None where the run
        never lets go)."""
        if not self.release_steps:
            return None
        return ReleaseState(far_steps=jnp.zeros(n, jnp.int32), released_at=jnp.full(n, -1, jnp.int32),
                            distance_m=jnp.broadcast_to(template.release_distance_m, (n,)),
                            after_steps=jnp.broadcast_to(template.release_after_steps, (n,)))

    def concat_trials(self, params, carry: Carry):
        """vmap(init) over T configurations -> one batch of T * envs, trial-major.

        Returns params for Experiment(run with envs=T*envs, per_env_params=True) and the
        flat Carry: trial t's envs are rows t*envs ... (t+1)*envs - 1.
        """
        n = self.run.envs

        def flat(x):  # [T, n, ...] -> [T*n, ...]
            return x.reshape((x.shape[0] * n,) + x.shape[2:])

        def per_env(x, axis):  # shared per trial [T, ...] -> [T*n, ...]
            return flat(x) if axis == 0 else jnp.repeat(x, n, axis=0)

        params = jax.tree_util.tree_map(per_env, params, self.params_in_axes)
        return params, jax.tree_util.tree_map(flat, carry)

    def iterate(self, params, carry: Carry, models, in_axes):
        """One NetAIF iteration for the whole batch: error -> network -> env."""
        error, law_state = jax.vmap(
            lambda m, s, p, g: control_laws.error(self.env, m, s, p, g), in_axes=(in_axes, 0, 0, 0))(
            models, carry.env_state, carry.law_state, carry.law_gains)
        net_state, command = jax.vmap(network.step, in_axes=(self.params_in_axes, 0, 0, None))(
            params, carry.net_state, error, self.choices)
        release = carry.release
        if release is not None:   # static: a run that may let go (config.release_steps)
            # The distance the law saw this step (its observation, before the env moves on).
            holding = law_state.phase == len(control_laws.PHASES) - 1
            far_steps = control_laws.release_count(
                release.far_steps, control_laws.release_distance_m(
                    carry.env_state.info, carry.law_gains.grasp_position_trust, self.run.init.release_reads), holding,
                release.distance_m, release.after_steps)
            released = far_steps >= release.after_steps
            # Zero target deltas: the position actuators hold the arm and the fingers where they are.
            command = jnp.where(released[:, None], 0.0, command)
            release = release.replace(far_steps=far_steps, released_at=jnp.where(
                released & (release.released_at < 0), net_state.iteration, release.released_at).astype(jnp.int32))
        env_state = jax.vmap(self.env.step_with, in_axes=(in_axes, 0, 0))(models, carry.env_state, command)
        error_deg = jnp.abs(env_state.info["angle_error_deg"])
        last_outside = metrics.update_last_outside(carry.last_outside, error_deg, net_state.iteration,
                                                   self.run.tolerance_deg)
        info = env_state.info
        grip_distance_m = jnp.linalg.norm(info["grip_pos_m"] - info["handle_pos_m"], axis=-1)
        # The grasp counts once the law is in its last sub-goal (turn: from the start).
        holds_grasp = law_state.phase == len(control_laws.PHASES) - 1
        outcome = metrics.update_outcome(carry.outcome, error_deg, grip_distance_m, holds_grasp,
                                         net_state.iteration, self.run.grasp_lost_m)
        carry = carry.replace(env_state=env_state, net_state=net_state, law_state=law_state,
                              last_outside=last_outside, outcome=outcome, release=release)
        return carry, ChunkOutputs(error_deg, net_state.resets_last)

    def advance(self, params, carry: Carry, n_iterations: int):
        """`n_iterations` iterations under one lax.scan. Returns (Carry, ChunkOutputs [n, B])."""
        models, in_axes = self.models(carry.model_keys, carry.shape_ids)
        return jax.lax.scan(lambda c, _: self.iterate(params, c, models, in_axes), carry, None,
                            length=n_iterations)

    def rollout(self, key: jax.Array):
        """The whole budget in one program: (final Carry, ChunkOutputs [iterations, B])."""
        params, carry = self.init(key)
        return self.advance(params, carry, self.run.iterations)

    # ----- compiled drivers ---------------------------------------------------------------
    def blocks(self) -> Optional["DeviceBlocks"]:
        """The env axis split over the run's devices (None on one device)."""
        if self.n_devices <= 1:
            return None
        return DeviceBlocks(self.run.envs, self.devices)

    def sharding(self):
        """NamedSharding of the env axis over the run's devices (None on one device)."""
        blocks = self.blocks()
        return None if blocks is None else blocks.sharding(0)

    def compile(self, key: jax.Array):
        """Compiles init and the chunk program once. Returns (init_fn, advance_fn, compile_s).

        init_fn(key) -> (params, carry) on this process's first device; advance_fn(params,
        carry) -> (carry, ChunkOutputs). On several devices, advance_fn takes and returns
        env-sharded arrays (DeviceBlocks.place) and runs one single-device program per block.
        """
        start = time.perf_counter()
        template = self.template()
        options = getattr(self.env, "compiler_options", None)   # MJX on a CPU: legacy emitters (envs.mjx_import)
        init_lowered = jax.jit(self.init).lower(key, template)
        init_compiled = init_lowered.compile(compiler_options=options)
        init_fn = lambda k: init_compiled(k, template)  # noqa: E731
        # Shapes only, from the lowering: the chunk program compiles without running or
        # tracing init again (a second trace was ~2 s of a warm CPU start's ~15 s).
        params, carry = init_lowered.out_info
        chunk = min(self.run.chunk, self.run.iterations)
        blocks = self.blocks()
        if blocks is None:
            advance_fn = jax.jit(lambda p, c: self.advance(p, c, chunk)).lower(params, carry).compile(
                compiler_options=options)
        else:
            advance_fn = blocks.compile(lambda p, c: self.advance(p, c, chunk), (params, carry),
                                        in_axes=(self.params_in_axes, 0), out_axes=(0, 1),
                                        compiler_options=options)
        return init_fn, advance_fn, time.perf_counter() - start

    def network_flops_per_iteration(self, params, carry: Carry) -> float:
        """XLA's estimate of the network step's FLOPs per env and iteration."""
        errors = jnp.zeros((self.run.envs, n_channels()))
        step = jax.vmap(network.step, in_axes=(self.params_in_axes, 0, 0, None))
        compiled = jax.jit(lambda p, s, e: step(p, s, e, self.choices)).lower(params, carry.net_state, errors).compile()
        return metrics.compiled_flops(compiled) / self.run.envs


def outcome_arrays(carry: Carry, final_error_deg: np.ndarray, converged: np.ndarray,
                   failed: np.ndarray, to_host=np.asarray, n: Optional[int] = None,
                   underpowered: Optional[np.ndarray] = None) -> dict:
    """Per-env failure class (metrics.FAILURE_CLASSES index), grasp-lost iteration and max error
    from a final carry, as numpy arrays of the first n envs (default all). underpowered [n]
    (Experiment.underpowered), where given, names the envs whose arm cannot hold itself. A run
    that may let go (init.release_distance_m) adds released_at [n] (the iteration it let go, -1:
    never)."""
    outcome = jax.tree_util.tree_map(lambda x: to_host(x)[:n], carry.outcome)
    target_deg = np.degrees(to_host(carry.env_state.info["target_angle_rad"])[:n])
    arrays = {"failure_class": metrics.classify_failures(final_error_deg, converged, failed, outcome.grasp_lost_at,
                                                         outcome.max_error_deg, outcome.window_error_deg,
                                                         target_deg, underpowered),
              "grasp_lost_at": outcome.grasp_lost_at, "max_error_deg": outcome.max_error_deg}
    if carry.release is not None:
        arrays["released_at"] = np.asarray(to_host(carry.release.released_at)[:n], np.int32)
    return arrays


def run_chunks(experiment: Experiment, key: jax.Array, progress: Optional[Any] = None,
               start: Optional[tuple] = None, on_chunk=None, prepare: Optional[Callable] = None):
    """Drives a run chunk by chunk on compiled programs. Returns a dict of numpy results.

    progress: a tqdm-like object (update(n), set_postfix) or None. start: (params, carry,
    done_iterations) to continue from (checkpoint resume). on_chunk(params, carry, done) is
    called after every chunk (checkpointing). prepare(params, carry) -> (params, carry) edits
    a fresh start before the first chunk (trained.apply: a trained start's weights).
    """
    run = experiment.run
    init_fn, advance_fn, compile_s = experiment.compile(key)
    chunk = min(run.chunk, run.iterations)  # RunConfig checked that it divides iterations
    if start is None:
        params, carry = init_fn(key)
        if prepare is not None:
            params, carry = prepare(params, carry)
        done = 0
    else:
        params, carry, done = start
    blocks = experiment.blocks()
    if blocks is not None:
        params, carry = blocks.place((params, carry), (experiment.params_in_axes, 0))
    to_host = np.asarray if blocks is None else blocks.to_host
    # A scan body is counted once; on several devices each block's program counts its own envs.
    flops_total_per_iteration = metrics.compiled_flops(advance_fn) / (run.envs if blocks is None else blocks.block)
    traces, resets = [], []

    def consume(outputs, carry_then, done_then):
        error_deg = to_host(outputs.error_deg)
        if run.trace_every:
            traces.append(error_deg[run.trace_every - 1::run.trace_every])
        resets.append(to_host(outputs.resets).sum(axis=0))
        if progress is not None:
            progress.update(chunk)
            progress.set_postfix(median_error_deg=f"{float(np.median(error_deg[-1])):.3f}")
        if on_chunk is not None:
            on_chunk(params, carry_then, done_then)

    wall_start = time.perf_counter()
    # One chunk in flight while the host copies and checkpoints the one before: JAX dispatches
    # asynchronously, so the device never waits for the host between chunks.
    pending = None
    while done < run.iterations:
        carry, outputs = advance_fn(params, carry)
        done += chunk
        if pending is not None:
            consume(*pending)
        pending = (outputs, carry, done)
    if pending is not None:
        consume(*pending)
    jax.block_until_ready(carry)
    wall_s = time.perf_counter() - wall_start
    info = carry.env_state.info
    final_error = np.abs(to_host(info["angle_error_deg"]))
    converged = final_error <= run.tolerance_deg
    last_outside = to_host(carry.last_outside)
    network_flops = experiment.network_flops_per_iteration(*jax.tree.map(
        lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (params, carry)))
    failed = to_host(info["failed"]) > 0
    return {
        "final_error_deg": final_error,
        "converged": converged,
        "iterations_to_convergence": np.where(converged, last_outside + 1, -1),
        "resets_total": to_host(carry.net_state.resets_total),
        "resets_per_chunk": np.stack(resets, axis=0) if resets else np.zeros((0, run.envs)),
        "failed": failed,
        **outcome_arrays(carry, final_error, converged, failed, to_host,
                         underpowered=experiment.underpowered(carry)),
        "shape_id": to_host(info["shape_id"]),
        "error_trace_deg": np.concatenate(traces, axis=0) if traces else np.zeros((0, run.envs)),
        "wall_s": wall_s,
        "compile_s": compile_s,
        "iterations_run": done,
        "flops_network_per_iteration": network_flops,
        "flops_total_per_iteration": flops_total_per_iteration,
        "params": params,
        "carry": carry,
    }


class DeviceBlocks:
    """The env axis in one contiguous block per device; each block runs the single-device program.

    Why not `jax.jit` over a NamedSharding (XLA's SPMD partitioner) or `jax.shard_map`: both
    compile one partitioned module, and its per-device code is not the code of a single-device
    program of the same block size. Measured on 4 forced CPU devices (jax 0.10.2, 8 envs): one
    NetAIF iteration differs from one device in the first iteration under either (the
    partitioned module is simplified and fused differently: e.g. 8,153 multiplies and no rsqrt
    against 10,690 and 4 for two mjx.steps of the same 2-env block), while separate
    single-device programs of 2 envs reproduce the 8-env program bit for bit over 20
    iterations in exact mode. Envs never talk to each other, so no collective is lost.

    devices: the global devices in mesh order (under jax.distributed, every process's);
    this process runs the blocks of its own devices. Arrays between calls are global
    jax.Arrays with NamedSharding over the env axis (replicated where an axis is None).
    """

    def __init__(self, n_envs: int, devices: Sequence[Any]):
        from jax.sharding import Mesh
        self.devices = list(devices)
        self.mesh = Mesh(np.array(self.devices), ("envs",))
        self.block = n_envs // len(self.devices)
        self.local = [d for d in self.devices if d.process_index == jax.process_index()]
        if not self.local:
            from envs.config_util import fail
            fail("devices", len(self.devices), f"must include this process's devices (process "
                 f"{jax.process_index()} of {jax.process_count()}); use 0 (all) under jax.distributed")

    def sharding(self, axis: Optional[int]):
        """NamedSharding splitting `axis` over the devices (replicated for None)."""
        from jax.sharding import NamedSharding, PartitionSpec
        spec = () if axis is None else (None,) * axis + ("envs",)
        return NamedSharding(self.mesh, PartitionSpec(*spec))

    @staticmethod
    def leaf_axes(axes, tree) -> list:
        """`axes` (a prefix of `tree`: an int or None per subtree), one per leaf of `tree`."""
        # None in `axes` is an axis (replicated); None in `tree` is an empty subtree (an optional
        # Carry field such as `release`), which has no leaves: map each axis over its subtree's leaves.
        per_subtree = jax.tree_util.tree_map(lambda axis, sub: [axis] * len(jax.tree_util.tree_leaves(sub)),
                                             axes, tree, is_leaf=lambda x: x is None)
        return [axis for axes_of in jax.tree_util.tree_leaves(per_subtree, is_leaf=lambda x: isinstance(x, list))
                for axis in axes_of]

    def place(self, tree, axes):
        """tree (host, single-device or already sharded arrays; the whole batch, the same on
        every process) as global arrays split along `axes`."""
        def put(x, axis):
            sharding = self.sharding(axis)
            if isinstance(x, jax.Array) and x.sharding == sharding:
                return x
            if jax.process_count() == 1:
                return jax.device_put(x, sharding)
            host = np.asarray(x)
            return jax.make_array_from_callback(host.shape, sharding, lambda index: host[index])
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        return treedef.unflatten([put(x, axis) for x, axis in zip(leaves, self.leaf_axes(axes, tree))])

    def split(self, tree) -> List[Any]:
        """Global arrays -> one tree per local device of that device's data (no copies)."""
        leaves, treedef = jax.tree_util.tree_flatten(tree)
        by_device = [{s.device: s.data for s in x.addressable_shards} for x in leaves]
        return [treedef.unflatten([shards[d] for shards in by_device]) for d in self.local]

    def join(self, trees: Sequence[Any], axes):
        """One tree per local device (block outputs) -> global arrays split along `axes`."""
        leaf_axes = self.leaf_axes(axes, trees[0])
        per_device = [jax.tree_util.tree_leaves(t) for t in trees]
        treedef = jax.tree_util.tree_structure(trees[0])
        out = []
        for i, axis in enumerate(leaf_axes):
            pieces = [leaves[i] for leaves in per_device]
            shape = list(pieces[0].shape)
            if axis is not None:
                shape[axis] *= len(self.devices)
            out.append(jax.make_array_from_single_device_arrays(tuple(shape), self.sharding(axis), pieces))
        return treedef.unflatten(out)

    def compile(self, fn: Callable, args: tuple, in_axes: tuple, out_axes,
                compiler_options: Optional[dict] = None) -> Callable:
        """fn (a single-device program over one block) compiled for every local device.

        args: shapes (or arrays) of the whole batch; in_axes / out_axes: env axis per argument
        / output subtree (None: replicated); compiler_options: XLA's, for every block's program
        (the env's `compiler_options`). Returns run(*global_args) -> global outputs, with
        `.cost_analysis()` of one block's program. The first device compiles alone, so on a
        GPU the others load it from the persistent cache (its key ignores the device there);
        on the CPU the key names the device, so the rest compile in parallel threads.
        """
        def block_shape(x, axis):
            shape = list(x.shape)
            if axis is not None:
                shape[axis] //= len(self.devices)
            return shape

        def lower(device):
            from jax.sharding import SingleDeviceSharding
            leaves, treedef = jax.tree_util.tree_flatten(args)
            local = treedef.unflatten([
                jax.ShapeDtypeStruct(block_shape(x, axis), x.dtype, sharding=SingleDeviceSharding(device))
                for x, axis in zip(leaves, self.leaf_axes(in_axes, args))])
            return jax.jit(fn).lower(*local).compile(compiler_options=compiler_options)

        first = lower(self.local[0])
        with ThreadPoolExecutor(max_workers=max(1, len(self.local) - 1)) as pool:
            compiled = [first] + list(pool.map(lower, self.local[1:]))
        _wait_for_all_processes("block programs compiled")

        def run(*global_args):
            per_device = self.split(global_args)
            # Dispatch is asynchronous: the blocks run concurrently on their devices.
            outputs = [program(*local) for program, local in zip(compiled, per_device)]
            return self.join(outputs, out_axes)

        run.cost_analysis = first.cost_analysis
        return run

    def to_host(self, x) -> np.ndarray:
        """A global array as one numpy array of the whole batch (gathered across processes)."""
        if x.is_fully_addressable:
            return np.asarray(x)
        from jax.experimental import multihost_utils
        return np.asarray(multihost_utils.process_allgather(x, tiled=True))


_barriers = 0


def _wait_for_all_processes(what: str, timeout_s: float = 1800.0) -> None:
    """Under jax.distributed, blocks until every process got here (no-op in one process).

    Gathers (process_allgather) use CPU collectives whose setup waits only 30 s for peers,
    and one process may compile for minutes longer than another (persistent-cache hits
    differ per device), so processes meet at the coordinator's barrier after compiling.
    """
    global _barriers
    if jax.process_count() == 1:
        return
    from jax._src import distributed
    _barriers += 1
    distributed.global_state.client.wait_at_barrier(f"netaif:{_barriers}:{what}", int(timeout_s * 1000))
