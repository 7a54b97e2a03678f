"""orbax checkpoints of a NetAIF run: bit-exact round trip, and a resumed run equals an uninterrupted one.

One tiny real run (2 grasped square valves, 100 iterations in chunks of 50) through
`netaif run --checkpoint-every 50`; the compiled programs come from the persistent cache
after the first run.
"""

from __future__ import annotations

import json
import shutil

import jax
import numpy as np
import pandas as pd
import pytest

from envs.config_util import ConfigError
from netaif_jax import checkpoint, cli, rollout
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
    out = tmp_path_factory.mktemp("uninterrupted")
    assert cli.main(ARGS + ["--out", str(out)]) == 0
    return out


@pytest.fixture(scope="module")
def experiment(uninterrupted):
    run = RunConfig.from_json((uninterrupted / "config.json").read_text())
    return rollout.Experiment(run)


@pytest.fixture(scope="module")
def reference(experiment):
    """The same run in process, without the CLI: the arrays a checkpoint must reproduce."""
    return rollout.run_chunks(experiment, jax.random.PRNGKey(experiment.run.seed))


def test_checkpoint_round_trip_is_bit_exact(uninterrupted, experiment, reference):
    directory = str(uninterrupted / "checkpoints")
    assert checkpoint.latest_step(directory) == 100
    params, carry, done, record = checkpoint.restore(directory, experiment)
    assert done == 100 and record["iterations_done"] == 100
    assert record["topology"] == {"nodes": 21, "connections": 14, "bytes": 196}
    assert RunConfig.from_dict(record["config"]) == experiment.run
    _leaves_equal(params, reference["params"])
    _leaves_equal(carry, reference["carry"])  # env state, network state (incl. keys), law state, ...
    assert int(np.asarray(carry.net_state.iteration)[0]) == 100
    # And save -> restore of those arrays again, into a fresh manager.
    again = uninterrupted / "again"
    checkpoint.save(checkpoint.manager(str(again)), 100, params, carry, experiment.run,
                    experiment.topology.counts())
    params2, carry2, _, _ = checkpoint.restore(str(again), experiment)
    _leaves_equal(params2, params)
    _leaves_equal(carry2, carry)


def test_resumed_run_equals_uninterrupted_run_bit_for_bit(uninterrupted, experiment, tmp_path):
    # A run that "stopped" after its first checkpoint: only step 50 is on disk.
    shutil.copytree(uninterrupted / "checkpoints" / "50", tmp_path / "checkpoints" / "50")
    assert cli.main(ARGS + ["--resume", "--out", str(tmp_path)]) == 0
    summary = json.loads((tmp_path / "summary.json").read_text())
    assert summary["resumed_from_iteration"] == 50
    a = pd.read_parquet(uninterrupted / "per_env.parquet")
    b = pd.read_parquet(tmp_path / "per_env.parquet")
    pd.testing.assert_frame_equal(a, b, check_exact=True)
    _, carry_a, _, _ = checkpoint.restore(str(uninterrupted / "checkpoints"), experiment, step=100)
    _, carry_b, done, _ = checkpoint.restore(str(tmp_path / "checkpoints"), experiment)
    assert done == 100
    _leaves_equal(carry_b, carry_a)
    assert float(np.abs(np.asarray(carry_a.env_state.info["angle_error_deg"])).max()) > 0  # a real state


def test_resume_refuses_a_checkpoint_of_another_config(uninterrupted):
    other = rollout.Experiment(RunConfig.from_json((uninterrupted / "config.json").read_text()).replace(
        **{"network.threshold": 0.3}))
    with pytest.raises(ConfigError, match="network.threshold"):
        checkpoint.restore(str(uninterrupted / "checkpoints"), other)
    with pytest.raises(ConfigError, match="no checkpoint"):
        checkpoint.restore(str(uninterrupted / "nowhere"), other)


def test_checkpoint_every_must_be_a_multiple_of_the_chunk(capsys):
    assert cli.main(ARGS[:-1] + ["30", "--out", "/tmp/never"]) == 2
    assert "--checkpoint-every" in capsys.readouterr().err
