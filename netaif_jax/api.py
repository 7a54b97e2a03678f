"""The Python API for scripts: one call per thing a user does, over what the CLI runs.

    import netaif_jax as nx
    result = nx.run(envs=12, iterations=2000, **{"env.shape": "mixed"})
    result.per_env                      # pandas DataFrame, one row per env
    print(result.table())               # the table `netaif run` prints

`netaif run` calls run() below and `netaif export` export_controller(); sweeps and baselines
have their own entry points (`sweeps.sweep`, `baselines.train`). Nothing here compiles
before the config is validated, and nothing here knows of a command line: the CLI
(experiments/cli/) formats what these functions return.
"""

from __future__ import annotations

import dataclasses
import json
import os
import sys
from typing import Any, Dict, Optional, Union


@dataclasses.dataclass
class RunResult:
    """What a NetAIF run returns: its resolved config, summary, per-env table and arrays.

    arrays: numpy per-env arrays [B] (final_error_deg, converged, iterations_to_convergence,
    failure_class, grasp_lost_at, ...) and the error trace [T/trace_every, B].
    """

    config: Any
    summary: Dict[str, Any]
    per_env: Any
    arrays: Dict[str, Any]
    out: Optional[str] = None

    def table(self) -> str:
        """The per-shape result table (error, accuracy, converged share, failure classes)."""
        from netaif_jax.metrics import format_table
        return format_table(self.summary)


def resolve_config(config=None, **overrides):
    """A validated RunConfig from a RunConfig, a dict, a JSON file path or None (the defaults),
    with dotted overrides (`**{"network.threshold": 0.3}`)."""
    from netaif_jax.config import RunConfig
    if config is None:
        base = RunConfig()
    elif isinstance(config, RunConfig):
        base = config
    elif isinstance(config, dict):
        base = RunConfig.from_dict(config)
    else:
        with open(config) as f:
            base = RunConfig.from_dict(json.load(f))
    config = base.replace(**overrides) if overrides else base
    from netaif_jax.config import resolve_backend, resolve_init
    # "auto" -> the physics that runs here; a trained start's mode -> its redraws; before config.json
    return resolve_init(resolve_backend(config))


def run(config: Union[None, str, dict, Any] = None, *, out: Optional[str] = None, progress: bool = True,
        checkpoint_every: int = 0, resume: bool = False, writes: bool = True, init_from: Optional[str] = None,
        **overrides) -> RunResult:
    """Runs NetAIF on a batch of valve envs: config in, results out.

    config: RunConfig, dict, JSON path or None (defaults); overrides: dotted RunConfig fields.
    init_from: start from the trained networks of a run folder or controller file (the same as
    the override init.path; init.assignment and init.mode say which network each env gets and
    what Algorithm 1 does then: netaif_jax.trained).
    out: folder for config.json (written first), summary.json, per_env.parquet and, with
    checkpoint_every (iterations, a multiple of the chunk), orbax checkpoints; resume: continue
    from the latest checkpoint in out. writes: False on the non-zero processes of a
    jax.distributed job (every process computes, one writes).
    """
    if init_from is not None:
        overrides["init.path"] = init_from
    run_config = resolve_config(config, **overrides)
    if (checkpoint_every or resume) and not out:
        from envs.config_util import fail
        fail("out", out, "checkpoints need an output folder")
    chunk = min(run_config.chunk, run_config.iterations)
    if checkpoint_every and checkpoint_every % chunk:
        from envs.config_util import fail
        fail("checkpoint_every", checkpoint_every, f"must be a positive multiple of the chunk ({chunk} iterations)")
    from netaif_jax import runtime
    runtime.configure()
    import jax
    import numpy as np
    import pandas as pd
    from tqdm import tqdm
    from envs.valve.config import SHAPES
    from netaif_jax import metrics, rollout

    experiment = rollout.Experiment(run_config)  # validates topology and devices before compiling
    prepare = None
    if run_config.init.path:
        from netaif_jax import trained
        run_config = trained.resolve_networks(run_config)   # a folder's validated networks (deployment.json)
        networks, prepare_for = trained.loader(run_config)
        # Init gives env i the shape default_shape_ids(n)[i]; the record names the networks it gets.
        chosen = trained.assign(networks, np.asarray(experiment.env.default_shape_ids(run_config.envs)),
                                run_config.init.assignment, run_config.init.networks, seed=run_config.seed,
                                tolerance_deg=run_config.tolerance_deg)
        # What the start came from goes into config.json (and the checkpoints) before anything runs.
        run_config = run_config.replace(**{"init.source": trained.chosen_record(networks, chosen)})
        experiment = rollout.Experiment(run_config, env=experiment.env)
        prepare = prepare_for(experiment.params_in_axes)
    if out and writes:
        os.makedirs(out, exist_ok=True)
        with open(os.path.join(out, "config.json"), "w") as f:
            f.write(run_config.to_json())
    bar = tqdm(total=run_config.iterations, desc="iterations", unit="it", file=sys.stderr,
               disable=not progress or not writes)
    start, on_chunk = None, None
    if resume or checkpoint_every:
        from netaif_jax import checkpoint
        checkpoint_dir = os.path.join(out, "checkpoints")
    if resume:
        if checkpoint.latest_step(checkpoint_dir) is None:
            print(f"netaif run: resume: no checkpoint in {checkpoint_dir}, starting fresh", file=sys.stderr)
        else:
            params, carry, done, _ = checkpoint.restore(checkpoint_dir, experiment)
            from envs.config_util import fail
            if done > run_config.iterations:
                fail("iterations", run_config.iterations, f"must be >= the {done} iterations the checkpoint has done")
            if (run_config.iterations - done) % chunk:
                fail("chunk", run_config.chunk, f"must divide the {run_config.iterations - done} iterations left "
                     "after the checkpoint")
            print(f"netaif run: resuming at iteration {done} from {checkpoint_dir}", file=sys.stderr)
            start = (params, carry, done)
            bar.update(done)
    if checkpoint_every:
        mgr = checkpoint.manager(checkpoint_dir)
        counts = experiment.topology.counts()

        def on_chunk(params, carry, done):
            if done % checkpoint_every == 0 or done == run_config.iterations:
                checkpoint.save(mgr, done, params, carry, run_config, counts)

    result = rollout.run_chunks(experiment, jax.random.PRNGKey(run_config.seed), progress=bar,
                                start=start, on_chunk=on_chunk, prepare=prepare)
    bar.close()

    from netaif_jax.config import protocol_name
    summary = {"config": run_config.to_dict(), "method": "netaif", "backend": experiment.env.backend,
               "protocol": protocol_name(run_config)}
    summary.update(metrics.summarize_by_shape(result, run_config.env.target_deg))
    summary["network"] = experiment.topology.counts()
    summary["flops"] = {
        "estimate": "XLA cost analysis, pre-fusion, one scan body times iterations"
                    + ("" if experiment.env.backend == "mjx" else "; native MuJoCo's C physics is outside XLA and "
                       "not counted in the *_with_physics figures"),
        "physics_counted": experiment.env.backend == "mjx",
        "network_per_iteration": result["flops_network_per_iteration"],
        "network_and_physics_per_iteration": result["flops_total_per_iteration"],
        "per_iteration": result["flops_network_per_iteration"],
        "total": result["flops_network_per_iteration"] * run_config.iterations,
        "total_with_physics": result["flops_total_per_iteration"] * run_config.iterations,
    }
    summary["wall_s"] = result["wall_s"]
    summary["compile_s"] = result["compile_s"]
    resumed_from = start[2] if start is not None else 0
    summary["resumed_from_iteration"] = resumed_from
    summary["env_steps_per_s"] = run_config.envs * (run_config.iterations - resumed_from) / max(result["wall_s"], 1e-9)
    summary["physics_steps_per_s"] = summary["env_steps_per_s"] * run_config.env.scene.n_substeps
    summary["device"] = jax.devices()[0].device_kind
    summary["devices"] = experiment.n_devices
    summary["processes"] = jax.process_count()
    summary["exact_cpu_mode"] = runtime.is_exact()
    summary["jax_version"] = jax.__version__
    per_env = pd.DataFrame({
        "env": np.arange(run_config.envs),
        "backend": experiment.env.backend,
        "shape": [SHAPES[i] for i in result["shape_id"]],
        "final_error_deg": result["final_error_deg"],
        "converged": result["converged"],
        "iterations_to_convergence": result["iterations_to_convergence"],
        "resets_total": result["resets_total"],
        "failed": result["failed"],
        "failure_class": [metrics.FAILURE_CLASSES[i] for i in result["failure_class"]],
        "grasp_lost_at": result["grasp_lost_at"],
        "max_error_deg": result["max_error_deg"],
    })
    if "released_at" in result:   # a frozen start that may let go (init.release_distance_m)
        per_env["released_at"] = result["released_at"]
        summary["released_envs"] = int((result["released_at"] >= 0).sum())
    if out and writes:
        with open(os.path.join(out, "summary.json"), "w") as f:
            json.dump(summary, f, indent=2, sort_keys=True)
        per_env.to_parquet(os.path.join(out, "per_env.parquet"), index=False)
    arrays = {k: v for k, v in result.items() if isinstance(v, np.ndarray)}
    return RunResult(run_config, summary, per_env, arrays, out)


def _checkpoint_dir(path: str) -> str:
    """A run's --out folder or its checkpoints/ folder: the folder orbax wrote steps into."""
    inner = os.path.join(path, "checkpoints")
    return inner if os.path.isdir(inner) else path


def export_controller(checkpoint_path: str, out: str, step=None, env_index=None, mode: Optional[str] = None,
                      control_law: Optional[dict] = None, env: Optional[dict] = None,
                      init: Optional[dict] = None) -> dict:
    """Exports one network of a checkpointed run as a deployment file (and its StableHLO step).

    checkpoint_path: a run's out folder (or its checkpoints/ folder); step: the checkpoint step
    (default latest); env_index: which env's network (default: the best final error); mode: the
    trained protocol's mode the file runs in (RunConfig.init.mode: "frozen", "adaptive",
    "online"; its network.redraws and essential test go into the file), default: the run's own
    redraw rule (a file that keeps learning as the run did); control_law: ControlLawConfig fields
    the file's law runs with instead of the run's (e.g. {"grasp_position_trust": 1.0}: one law
    setting per filter case); env: ValveConfig fields the file deploys under (e.g.
    {"arm_speed_limit_rad_s": 3.1}), resolved with `mode` as a trained start under them is
    (init.speed_limit_command_cap, init.speed_limit_lead_time_s) and recorded in the file's
    source config, so `netaif deploy-check` runs its native valve under them; init: InitConfig
    fields of the trained start the file deploys as (with mode, e.g. {"release_distance_m": 0.05},
    recorded in the file's "release"). Returns
    what was written: {'artifact', 'bytes', 'env_index', 'final_error_deg', ...}. Load the file
    with load_controller(path) (deploy.Controller.load: NumPy only).
    """
    from netaif_jax import runtime
    runtime.configure()
    import numpy as np
    from envs.config_util import ConfigError
    from netaif_jax import checkpoint, deploy, export, rollout
    from netaif_jax.config import RunConfig

    directory = _checkpoint_dir(checkpoint_path)
    record = checkpoint.read_record(directory, step)
    experiment = rollout.Experiment(RunConfig.from_dict(record["config"]))
    params, carry, done, record = checkpoint.restore(directory, experiment, step)
    if init and mode is None:
        raise ConfigError(f"init fields {sorted(init)} describe a trained start: give its mode (--mode frozen)")
    if mode is not None or control_law or env:   # the file's options (the weights are the run's)
        from netaif_jax.config import resolve_init
        deployed = experiment.run.replace(**{f"control_law.{k}": v for k, v in (control_law or {}).items()},
                                          **{f"env.{k}": v for k, v in (env or {}).items()},
                                          **{f"init.{k}": v for k, v in (init or {}).items()})
        if mode is not None:
            deployed = resolve_init(deployed.replace(**{"init.path": os.path.abspath(directory), "init.mode": mode}))
        # Another env config builds its env (the same scene: an env field changes no weight's shape).
        experiment = rollout.Experiment(deployed, env=None if env else experiment.env)
    final_error = np.abs(np.asarray(carry.env_state.info["angle_error_deg"]))
    index = int(np.argmin(final_error)) if env_index is None else env_index
    if not 0 <= index < final_error.size:
        raise ConfigError(f"--env-index {index} is out of range: the checkpoint has {final_error.size} envs")
    source = {"checkpoint": os.path.abspath(directory), "iterations_done": done,
              "final_error_deg": float(final_error[index]),
              "chosen": "best final error" if env_index is None else "--env-index"}
    manifest, tensors = export.controller_artifact(experiment, params, carry, index, source)
    size = deploy.write_artifact(out, manifest, tensors)
    deploy.Controller.load(out)  # read back: version, checksum and keys verified
    try:
        blob, signature = export.stablehlo_step(experiment, params, carry, index)
    except ImportError as error:  # jax.export serialization needs the flatbuffers package
        blob, signature = b"", {"not_written": str(error)}
    if blob:
        with open(out + ".stablehlo", "wb") as f:
            f.write(blob)
    with open(out + ".stablehlo.json", "w") as f:
        json.dump(signature, f, indent=2)
    try:
        import jax2onnx  # noqa: F401
        onnx = "jax2onnx is installed but not wired in yet"
    except ImportError:
        onnx = "not written: jax2onnx is not installed"
    return {"artifact": out, "bytes": size, "env_index": index, "final_error_deg": float(final_error[index]),
              "iterations_done": done, "network": manifest["topology"], "paper_bytes": 16304,
              "weight_and_signal_bytes": int(tensors["weights"].nbytes + tensors["edge_src"].nbytes
                                             + tensors["edge_dst"].nbytes + 4 * manifest["topology"]["nodes"]),
              "stablehlo": out + ".stablehlo", "stablehlo_bytes": len(blob), "onnx": onnx,
              "config_sha256": manifest["source"]["config_sha256"]}


def load_controller(path: str, seed: int = 0):
    """The deployed controller of a file export_controller wrote (checked; NumPy only)."""
    from netaif_jax import deploy
    return deploy.Controller.load(path, seed)
