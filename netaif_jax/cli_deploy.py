"""`netaif export` (checkpoint -> controller file + StableHLO) and `netaif deploy-check` (native MuJoCo)."""

from __future__ import annotations

import json
import os
import sys


def _checkpoint_dir(path: str) -> str:
    """A run's --out folder or its checkpoints/ folder: the folder orbax wrote steps into."""
    inner = os.path.join(path, "checkpoints")
    return inner if os.path.isdir(inner) else path


def export_controller(checkpoint_path: str, out: str, step=None, env_index=None) -> dict:
    """Exports one network of a checkpointed run as a deployment file (and its StableHLO step).

    checkpoint_path: a run's out folder (or its checkpoints/ folder); step: the checkpoint step
    (default latest); env_index: which env's network (default: the best final error). Returns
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


def cmd_export(args) -> int:
    r = export_controller(args.checkpoint, args.out, args.step, args.env_index)
    print(json.dumps(r, indent=2, sort_keys=True) if args.json else
          f"wrote {r['artifact']} ({r['bytes']} bytes; network {r['network']['nodes']} nodes, "
          f"{r['network']['connections']} connections) from env {r['env_index']} "
          f"(final error {r['final_error_deg']:.3f} deg) and {r['stablehlo']} ({r['stablehlo_bytes']} bytes); "
          f"ONNX {r['onnx']}")
    return 0


def cmd_deploy_check(args) -> int:
    from envs.config_util import check_positive_int
    check_positive_int("episodes", args.episodes)
    check_positive_int("iterations", args.iterations)
    from netaif_jax import sim_to_sim
    summary = sim_to_sim.deploy_check(args.artifact, shape=args.shape, case=args.case, deviation=args.deviation,
                                      episodes=args.episodes, iterations=args.iterations, seed=args.seed,
                                      tolerance_deg=args.tolerance_deg)
    if args.json:
        print(json.dumps(summary, indent=2, sort_keys=True))
        return 0
    lat, phys = summary["controller_latency_us"], summary["physics_step_us"]
    print(f"native MuJoCo, {summary['episodes']} episodes x {summary['iterations']} steps, shape={summary['shape']}, "
          f"case={summary['case']}\n"
          f"  final error: median {summary['final_error_deg']['median']:.3f} deg, max "
          f"{summary['final_error_deg']['max']:.3f} deg; accuracy {summary['accuracy_pct']:.2f}%; converged "
          f"{100 * summary['converged_fraction']:.0f}% (tolerance {summary['tolerance_deg']} deg)\n"
          f"  controller step: mean {lat['mean']:.1f} us, sd {lat['sd']:.1f}, median {lat['median']:.1f}, "
          f"p25 {lat['p25']:.1f}, p75 {lat['p75']:.1f} (paper Table 8: mean 4,530 us)\n"
          f"  physics step (mj_step): mean {phys['mean']:.1f} us, median {phys['median']:.1f} us")
    return 0


def add_commands(sub) -> None:
    export = sub.add_parser("export", help="write a portable controller file (+ StableHLO) from a checkpoint")
    export.add_argument("checkpoint", help="a run's --out folder (with checkpoints/) or a checkpoint folder")
    export.add_argument("--env-index", dest="env_index", type=int, default=None,
                        help="which network of the batch (default: the one with the smallest final error)")
    export.add_argument("--step", type=int, default=None, help="checkpoint step (default: the newest)")
    export.add_argument("--out", default="controller.netaif")
    export.add_argument("--json", action="store_true")
    export.set_defaults(func=cmd_export)

    check = sub.add_parser("deploy-check", help="run a controller file on native MuJoCo (sim-to-sim)")
    check.add_argument("artifact")
    check.add_argument("--shape", default=None, help="square, triangle or circle (default: the artifact's)")
    check.add_argument("--case", default=None, help="default, A, B or C (default: the artifact's)")
    check.add_argument("--deviation", type=float, default=None)
    check.add_argument("--episodes", type=int, default=3)
    check.add_argument("--iterations", type=int, default=2000)
    check.add_argument("--seed", type=int, default=0)
    check.add_argument("--tolerance-deg", dest="tolerance_deg", type=float, default=None)
    check.add_argument("--json", action="store_true")
    check.set_defaults(func=cmd_deploy_check)
