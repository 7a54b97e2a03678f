"""A NetAIF batch split over devices equals one device, bit for bit (CPU, exact mode): over 2
forced host devices in one process, and (`slow`) over 2 processes of 1 device each joined by
jax.distributed on loopback. Every run is the real `netaif run` command in its own process
(the device count is fixed when jax starts); timeouts turn a hang into a failure."""

from __future__ import annotations

import json
import os
import socket
import subprocess
import sys

import numpy as np
import pandas as pd
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# 8 envs (all three handle shapes), 40 iterations in chunks of 10: 4 envs per device block (the
# first essential-variable test, at iteration 20, makes sure weights are redrawn).
# Two devices, not four: on the CPU each device compiles its own copy of the block program
# (the cache key names the device), and 4 cost ~100 s more of a cold 2-core run; 2 blocks
# already catch a block joined out of order or a device computing another's envs.
RUN = ["run", "--shape", "all", "--envs", "8", "--iterations", "40", "--chunk", "10", "--seed", "5",
       "--exact", "--quiet", "--json"]
COLUMNS = ["env", "shape", "final_error_deg", "converged", "iterations_to_convergence", "resets_total", "failed"]
CLI = "import sys; from experiments.cli.main import main; sys.exit(main(sys.argv[1:]))"
TIMEOUT_S = 600


def _env(devices: int = 1, **extra) -> dict:
    env = {k: v for k, v in os.environ.items() if k not in ("XLA_FLAGS", "NETAIF_JAX_EXACT")}
    env.update(JAX_PLATFORMS="cpu", **extra)
    if devices > 1:
        env["XLA_FLAGS"] = f"--xla_force_host_platform_device_count={devices}"
    return env


def _netaif(args, env) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-c", CLI, *args], cwd=ROOT, env=env, text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)


def _finish(procs):
    """Waits for every process (killing all on a timeout); returns their (rc, stdout, stderr)."""
    results = []
    try:
        for proc in procs:
            out, err = proc.communicate(timeout=TIMEOUT_S)
            results.append((proc.returncode, out, err))
    finally:
        for proc in procs:
            if proc.poll() is None:
                proc.kill()
                proc.communicate()
    return results


def _json(stdout: str) -> dict:
    """The summary JSON of `netaif run --json` (gloo's C++ connection notes share stdout)."""
    return json.loads(stdout[stdout.index("{"):])


def _per_env(out_dir) -> pd.DataFrame:
    return pd.read_parquet(os.path.join(out_dir, "per_env.parquet"))[COLUMNS]


@pytest.fixture(scope="module")
def single_and_split(tmp_path_factory):
    """The same batch on one device (a 1-device process) and split over 2 forced devices."""
    tmp = tmp_path_factory.mktemp("devices")
    one, split = tmp / "one", tmp / "split"
    procs = [_netaif(RUN + ["--out", str(one)], _env()),
             _netaif(RUN + ["--devices", "2", "--out", str(split)], _env(devices=2))]
    (rc1, out1, err1), (rc2, out2, err2) = _finish(procs)
    assert rc1 == 0, err1[-3000:]
    assert rc2 == 0, err2[-3000:]
    return {"one": one, "split": split, "summary_one": _json(out1), "summary_split": _json(out2)}


def test_batch_on_2_forced_cpu_devices_equals_one_device_bit_for_bit(single_and_split):
    one, split = single_and_split["summary_one"], single_and_split["summary_split"]
    assert one["devices"] == 1 and split["devices"] == 2
    assert one["exact_cpu_mode"] and split["exact_cpu_mode"]
    pd.testing.assert_frame_equal(_per_env(single_and_split["split"]), _per_env(single_and_split["one"]),
                                  check_exact=True)
    # Not a trivial pass: 40 iterations moved every valve and redrew weights.
    errors = _per_env(single_and_split["one"])
    assert errors["resets_total"].sum() > 0 and errors["final_error_deg"].nunique() == len(errors)


def _free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# The same DeviceBlocks programs as the 2-device run above, plus jax.distributed's start-up:
# a variant of the sharded run CI already checks, ~100 s of a cold 2-core run, so `slow`.
@pytest.mark.slow
def test_two_processes_over_loopback_equal_one_process(single_and_split, tmp_path):
    """jax.distributed on 127.0.0.1: 2 processes x 1 CPU device = a 2-device global mesh."""
    out = tmp_path / "distributed"
    coordinator = f"127.0.0.1:{_free_port()}"
    procs = [_netaif(RUN + ["--distributed", "--out", str(out)],
                     _env(devices=1, JAX_COORDINATOR_ADDRESS=coordinator, JAX_NUM_PROCESSES="2",
                          JAX_PROCESS_ID=str(i), NETAIF_JAX_DISTRIBUTED_TIMEOUT_S="120"))
             for i in range(2)]
    results = _finish(procs)
    for i, (rc, _, err) in enumerate(results):
        assert rc == 0, f"process {i}: {err[-3000:]}"
    summary = _json(results[0][1])
    assert summary["processes"] == 2 and summary["devices"] == 2 and summary["exact_cpu_mode"]
    assert "{" not in results[1][1]  # process 1 computes its blocks, process 0 reports
    pd.testing.assert_frame_equal(_per_env(out), _per_env(single_and_split["one"]), check_exact=True)
