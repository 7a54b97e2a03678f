"""`netaif run` end to end on the real MJX scene (tiny CPU batch), and chunked == one scan."""

from __future__ import annotations

import json

import jax
import numpy as np
import pandas as pd
import pytest

from experiments.cli import main as cli
from netaif_jax import metrics, rollout
from netaif_jax.config import RunConfig

ARGS = ["run", "--shape", "all", "--envs", "3", "--iterations", "40", "--chunk", "20", "--seed", "3",
        "--quiet", "--json"]


@pytest.fixture(scope="module")
def cli_run(tmp_path_factory):
    out = tmp_path_factory.mktemp("run")
    assert cli.main(ARGS + ["--out", str(out)]) == 0
    return out


def test_run_writes_resolved_config_summary_and_per_env_rows(cli_run):
    summary = json.loads((cli_run / "summary.json").read_text())
    for key in ("final_error_deg", "accuracy_pct", "converged_fraction", "iterations_to_convergence",
                "network", "flops", "wall_s", "compile_s", "env_steps_per_s", "per_shape", "config"):
        assert key in summary, key
    assert set(summary["final_error_deg"]) == {"mean", "median", "p95", "max"}
    assert set(summary["per_shape"]) == {"square", "triangle", "circle"}
    assert summary["network"] == {"nodes": 28, "connections": 28, "bytes": 336}
    assert summary["flops"]["per_iteration"] > 0 and summary["flops"]["total"] == pytest.approx(
        40 * summary["flops"]["per_iteration"])
    config = RunConfig.from_dict(summary["config"])
    assert config == RunConfig.from_json((cli_run / "config.json").read_text())
    assert config.envs == 3 and config.env.shape == "mixed" and config.seed == 3
    per_env = pd.read_parquet(cli_run / "per_env.parquet")
    assert len(per_env) == 3 and sorted(per_env["shape"]) == ["circle", "square", "triangle"]
    # 40 iterations at 0.5 rad/s cannot finish a 45 deg turn: honest numbers, not a pass mark.
    assert np.isfinite(per_env["final_error_deg"]).all() and (per_env["final_error_deg"] > 0).all()
    assert summary["accuracy_pct"] == pytest.approx(100 * (1 - per_env["final_error_deg"].mean() / 45.0))
    # Every env that did not converge is classed; 40 iterations leave every valve short of 45 deg
    # with the grasp held, so each is stalled or still converging, never lost, spun or nan.
    assert set(per_env["failure_class"]) <= {"stalled", "still_converging"}, per_env["failure_class"]
    assert (per_env["grasp_lost_at"] == -1).all()
    assert (per_env["max_error_deg"] >= per_env["final_error_deg"] - 1e-4).all()
    shares = summary["failure_classes"]
    assert shares["converged"] == 0 and shares["stalled"] + shares["still_converging"] == pytest.approx(1.0)
    assert set(summary["per_shape"]["square"]["failure_classes"]) == set(metrics.FAILURE_CLASSES)


def test_chunked_run_equals_one_scan_bit_for_bit(cli_run):
    summary = json.loads((cli_run / "summary.json").read_text())
    run = RunConfig.from_dict(summary["config"])
    experiment = rollout.Experiment(run)
    carry, outputs = jax.jit(experiment.rollout)(jax.random.PRNGKey(run.seed))
    per_env = pd.read_parquet(cli_run / "per_env.parquet")
    one_scan = np.abs(np.asarray(carry.env_state.info["angle_error_deg"]))
    np.testing.assert_array_equal(one_scan.astype(np.float64), per_env["final_error_deg"].to_numpy())
    np.testing.assert_array_equal(np.asarray(carry.net_state.resets_total), per_env["resets_total"].to_numpy())


def test_bad_run_options_fail_before_compiling(capsys):
    assert cli.main(["run", "--set", "network.signal_rule=magic", "--out", "/tmp/never"]) == 2
    assert "network.signal_rule" in capsys.readouterr().err
    assert cli.main(["run", "--set", "network.strides=[9, 1]", "--out", "/tmp/never"]) == 2
    assert "network.strides[0]" in capsys.readouterr().err


def test_netaif_defaults_turn_every_shape_inside_tolerance():
    """End to end on the real scene with the library defaults: one grasped valve of each
    shape (square, triangle, circle), 2,000 iterations, all inside 0.5 deg, none failing."""
    # chunk 20: the chunk program of ARGS above (the budget is data), one compile for both.
    run = RunConfig(envs=3, iterations=2000, chunk=20, seed=0).replace(**{"env.shape": "mixed"})
    assert run.env.task == "turn"
    result = rollout.run_chunks(rollout.Experiment(run), jax.random.PRNGKey(run.seed))
    assert sorted(result["shape_id"]) == [0, 1, 2]
    assert result["converged"].all(), (result["final_error_deg"], result["failure_class"])
    assert result["final_error_deg"].max() < run.tolerance_deg
    assert (result["iterations_to_convergence"] > 0).all()
    assert (result["iterations_to_convergence"] <= run.iterations).all()
    assert not result["failed"].any() and (result["failure_class"] == 0).all()
