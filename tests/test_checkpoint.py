"""orbax checkpoints of a NetAIF run: bit-exact round trip, and a resumed run equals an uninterrupted one.

One tiny real run (2 grasped square valves, 100 iterations in chunks of 50), checkpointed
after each chunk; then `netaif run --resume --checkpoint-every 50` continues it from the
first checkpoint. (Each run costs an MJX trace of ~15 s on CPU; the persistent cache saves
the XLA compile.)
"""

from __future__ import annotations

import json
import shutil

import jax
import numpy as np
import pandas as pd
import pytest

from envs.config_util import ConfigError
from experiments.cli import main as cli
from netaif_jax import checkpoint, rollout
from netaif_jax.config import RunConfig

ARGS = ["run", "--shape", "square", "--envs", "2", "--iterations", "100", "--chunk", "50", "--seed", "5",
        "--quiet", "--json", "--checkpoint-every", "50"]


def _leaves_equal(a, b) -> None:
    la, lb = jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)
    assert len(la) == len(lb)
    for x, y in zip(la, lb):
        x, y = np.asarray(x), np.asarray(y)
        assert x.dtype == y.dtype and x.shape == y.shape
        assert x.tobytes() == y.tobytes()  # bit for bit (NaN-safe, -0.0-safe)


@pytest.fixture(scope="module")
def uninterrupted(tmp_path_factory):
    """The run in process, checkpointed after each 50-iteration chunk: (experiment, result, dir)."""
    directory = tmp_path_factory.mktemp("uninterrupted") / "checkpoints"
    run = RunConfig(envs=2, iterations=100, chunk=50, seed=5)
    experiment = rollout.Experiment(run)
    mgr = checkpoint.manager(str(directory))
    saved = {}

    def on_chunk(params, carry, done):
        checkpoint.save(mgr, done, params, carry, run, experiment.topology.counts())
        saved[done] = jax.device_get((params, carry))

    result = rollout.run_chunks(experiment, jax.random.PRNGKey(run.seed), on_chunk=on_chunk)
    return experiment, result, saved, directory


def test_checkpoint_round_trip_is_bit_exact(uninterrupted):
    experiment, result, saved, directory = uninterrupted
    assert checkpoint.latest_step(str(directory)) == 100
    for step in (50, 100):
        params, carry, done, record = checkpoint.restore(str(directory), experiment, step=step,
                                                         template=saved[step])
        assert done == step and record["iterations_done"] == step
        assert record["topology"] == {"nodes": 28, "connections": 28, "bytes": 336}
        assert RunConfig.from_dict(record["config"]) == experiment.run
        _leaves_equal(params, saved[step][0])
        _leaves_equal(carry, saved[step][1])  # env state, network state (incl. keys), law state, ...
        assert int(np.asarray(carry.net_state.iteration)[0]) == step
    _leaves_equal(carry, result["carry"])


def test_resumed_run_equals_uninterrupted_run_bit_for_bit(uninterrupted, tmp_path):
    experiment, result, saved, directory = uninterrupted
    # A run that "stopped" after its first checkpoint: only step 50 is on disk.
    shutil.copytree(directory / "50", tmp_path / "checkpoints" / "50")
    assert cli.main(ARGS + ["--resume", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["resumed_from_iteration"] == 50
    per_env = pd.read_parquet(tmp_path / "per_env.parquet")
    np.testing.assert_array_equal(per_env["final_error_deg"].to_numpy(),
                                  result["final_error_deg"].astype(np.float64))
    np.testing.assert_array_equal(per_env["resets_total"].to_numpy(), result["resets_total"])
    _, carry, done, _ = checkpoint.restore(str(tmp_path / "checkpoints"), experiment, template=saved[100])
    assert done == 100  # the resumed CLI run checkpointed its end
    _leaves_equal(carry, saved[100][1])
    assert float(np.abs(np.asarray(carry.env_state.info["angle_error_deg"])).max()) > 0  # a real state


def test_resume_refuses_a_checkpoint_of_another_config(uninterrupted):
    experiment, _, saved, directory = uninterrupted
    other = rollout.Experiment(experiment.run.replace(**{"network.threshold": 0.3}))
    with pytest.raises(ConfigError, match="network.threshold"):
        checkpoint.restore(str(directory), other, template=saved[100])
    with pytest.raises(ConfigError, match="no checkpoint"):
        checkpoint.restore(str(directory.parent / "nowhere"), other)


def test_checkpoint_every_must_be_a_multiple_of_the_chunk(capsys):
    assert cli.main(ARGS[:-1] + ["30", "--out", "/tmp/never"]) == 2
    assert "--checkpoint-every" in capsys.readouterr().err
