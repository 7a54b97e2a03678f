"""The sweep runner on the real MJX scene (tiny CPU batches): one compile for a mixed-topology
batch, per-configuration results equal to running each configuration alone, crash + resume
losing and rerunning nothing, halving, sharding over 4 forced host devices, and Optuna
against random on a toy objective."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import jax
import numpy as np
import pandas as pd
import pytest

from experiments.cli import main as cli
from netaif_jax import rollout
from sweeps import runner, space as space_lib, strategies

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
# 4 configurations of two topologies (1 x 7 and 1 x 14 hidden nodes, feedback off / on) x 2 seeds
# = 8 trials of 3 envs (one per handle shape). 4 trials per batch: 12 envs per program, small
# enough that XLA's CPU kernels are the ones a 3-env run uses (see BENCHMARKS.md, sweeps).
SPACE = {
    "base": {"env.shape": "mixed", "envs": 3, "iterations": 20, "chunk": 10, "network.strides": [7]},
    "seeds": 2,
    "network.hidden_widths": [[7], [14]],
    "network.feedback": [False, True],
}
METRICS = ["final_error_median_deg", "converged_fraction", "resets_total_mean", "iterations_charged_mean"]


def write_space(path, data=SPACE):
    path.write_text(json.dumps(data))
    return str(path)


def key_columns(table):
    return table.sort_values(["trial_id", "shape"]).reset_index(drop=True)


class Crash(RuntimeError):
    pass


@pytest.fixture(scope="module")
def crashed_and_resumed(tmp_path_factory):
    """A grid sweep killed right after its first batch was stored, then resumed."""
    tmp = tmp_path_factory.mktemp("sweep")
    path = write_space(tmp / "space.json")
    space = space_lib.load(path)
    settings = runner.SweepSettings(space_path=path, batch_trials=4)
    out = str(tmp / "out")

    def crash(batches):
        raise Crash(f"killed after batch {batches}")

    sweep = runner.Sweep(space, settings, out, progress=False, on_batch=crash)
    with pytest.raises(Crash):
        sweep.run()
    after_crash = pd.read_parquet(os.path.join(out, "results.parquet"))
    resumed = runner.Sweep(space, settings, out, resume=True, progress=False)
    summary = resumed.run()
    return {"space": space, "settings": settings, "out": out, "after_crash": after_crash,
            "first_summary": sweep, "summary": summary, "trials": resumed.trials,
            "table": pd.read_parquet(os.path.join(out, "results.parquet"))}


def test_grid_expands_to_configs_x_seeds_and_one_program_pair_per_group(crashed_and_resumed):
    trials = crashed_and_resumed["trials"]
    assert len(trials) == 4 * 2 and len({t.trial_id for t in trials}) == 8
    assert len({t.config_id for t in trials}) == 4
    assert {t.config.network.padded_hidden for t in trials} == {14}  # one padding for the sweep
    assert len(runner.group_trials(trials)) == 1
    first = crashed_and_resumed["first_summary"]
    # The first process compiled init + chunk once for the mixed-topology batch.
    assert first.evaluator.compiles == 2 and len(first.evaluator.programs) == 1


def test_resume_after_crash_reruns_nothing_and_loses_nothing(crashed_and_resumed):
    after_crash, table, summary = (crashed_and_resumed[k] for k in ("after_crash", "table", "summary"))
    assert after_crash["trial_id"].nunique() == 4 and len(after_crash) == 4 * 3
    assert summary["trials_skipped_as_stored"] == 4 and summary["trials_evaluated"] == 4
    assert len(table) == 8 * 3 and not table.duplicated(["trial_id", "shape"]).any()
    assert set(table["trial_id"]) == {t.trial_id for t in crashed_and_resumed["trials"]}
    # Rows stored before the crash are untouched by the resumed process.
    kept = table[table["trial_id"].isin(after_crash["trial_id"])]
    pd.testing.assert_frame_equal(key_columns(kept), key_columns(after_crash))
    assert np.isfinite(table["final_error_median_deg"]).all()
    best = json.loads(open(os.path.join(crashed_and_resumed["out"], "best_config.json")).read())
    assert best["network"]["padded_hidden"] == 14


def test_each_configuration_equals_its_run_alone(crashed_and_resumed):
    """Same keys, same program shapes: a trial in a mixed batch == its resolved config run alone
    (`Experiment.rollout`, which test_rollout shows equals `netaif run`'s chunked driver)."""
    table = crashed_and_resumed["table"]
    trial = next(t for t in crashed_and_resumed["trials"]
                 if t.config.network.hidden_widths == (14,) and t.config.network.feedback and t.seed == 1)
    carry, _ = jax.jit(rollout.Experiment(trial.config).rollout)(jax.random.PRNGKey(trial.config.seed))
    alone_error = np.abs(np.asarray(carry.env_state.info["angle_error_deg"]))
    alone_resets = np.asarray(carry.net_state.resets_total)
    rows = table[table["trial_id"] == trial.trial_id].set_index("shape")
    for env, shape in enumerate(("square", "triangle", "circle")):  # one env per shape
        assert rows.loc[shape, "final_error_median_deg"] == float(alone_error[env])
        assert rows.loc[shape, "resets_total_mean"] == float(alone_resets[env])


@pytest.mark.slow  # CI: strategies.halving_budgets/survivors below; the end-to-end run here (~35 s of new programs)
def test_halving_stops_the_worst_at_the_first_rung(crashed_and_resumed, tmp_path):
    space, settings = crashed_and_resumed["space"], crashed_and_resumed["settings"]
    halving = runner.SweepSettings(space_path=settings.space_path, strategy="halving", batch_trials=4,
                                   eta=2, rungs=2)
    sweep = runner.Sweep(space.__class__(space.path, space.parameters, space.base, 1, space.objective),
                         halving, str(tmp_path / "halving"), progress=False)
    summary = sweep.run()
    table = sweep.store.load()
    per_config = table.groupby("config_id")["iterations_run"].max()
    assert sorted(per_config) == [10, 10, 20, 20]    # 4 configs, the better half runs on
    assert summary["trials_evaluated"] == 4
    # Survivors were continued from their carries, not rerun: their full-budget rows equal
    # the grid sweep's rows for the same (config, seed 0) trial.
    grid = crashed_and_resumed["table"]
    for trial_id in table.loc[table["iterations_run"] == 20, "trial_id"].unique():
        ours = table[table["trial_id"] == trial_id].set_index("shape")[METRICS]
        theirs = grid[grid["trial_id"] == trial_id].set_index("shape")[METRICS]
        pd.testing.assert_frame_equal(ours.sort_index(), theirs.sort_index())
    # The stopped ones rank below every survivor.
    ranking = runner.rank_configs(table, sweep.objective)
    assert list(ranking["iterations_run"]) == [20, 20, 10, 10]


def _sweep_subprocess(space_path: str, out, devices: int) -> dict:
    """`netaif sweep` in its own process on `devices` forced host devices, exact CPU mode."""
    env = {**os.environ, "XLA_FLAGS": f"--xla_force_host_platform_device_count={devices}",
           "JAX_PLATFORMS": "cpu", "NETAIF_JAX_EXACT": "1"}
    code = "import sys; from experiments.cli.main import main; sys.exit(main(sys.argv[1:]))"
    done = subprocess.run([sys.executable, "-c", code, "sweep", space_path, "--batch-trials", "4",
                           "--devices", str(devices), "--quiet", "--json", "--out", str(out)],
                          cwd=ROOT, env=env, capture_output=True, text=True, timeout=900)
    assert done.returncode == 0, done.stderr[-3000:]
    return json.loads(done.stdout)


@pytest.mark.slow  # two sweep processes; CI checks sharded == single bit for bit in test_distributed.py
def test_sweep_on_4_forced_host_devices_equals_one_device_bit_for_bit(crashed_and_resumed, tmp_path):
    """Exact CPU mode (no FMA contraction) and one single-device program per device block:
    the 4-device sweep's stored rows equal the 1-device sweep's, every metric, bit for bit."""
    space_path = crashed_and_resumed["settings"].space_path
    four_summary = _sweep_subprocess(space_path, tmp_path / "four", 4)
    _sweep_subprocess(space_path, tmp_path / "one", 1)
    assert four_summary["devices"] == 4 and four_summary["programs_compiled"] == 2
    four, one = (key_columns(pd.read_parquet(tmp_path / name / "results.parquet")) for name in ("four", "one"))
    assert list(four["trial_id"]) == list(one["trial_id"]) and list(four["shape"]) == list(one["shape"])
    for column in ("final_error_median_deg", "resets_total_mean"):
        np.testing.assert_array_equal(four[column], one[column])
    assert set(four["trial_id"]) == {t.trial_id for t in crashed_and_resumed["trials"]}


def test_bad_space_fails_before_compiling_naming_file_key_and_problem(tmp_path, capsys):
    bad = write_space(tmp_path / "bad.json", {**SPACE, "network.thresold": [0.5]})
    assert cli.main(["sweep", bad, "--out", str(tmp_path / "never")]) == 2
    err = capsys.readouterr().err
    assert "bad.json" in err and "network.thresold" in err and "unknown parameter" in err
    # Valid types, invalid configuration: 2 hidden layers need 3 strides (or one).
    wrong = write_space(tmp_path / "wrong.json", {**SPACE, "base": {**SPACE["base"], "network.strides": [7, 7]},
                                                  "network.hidden_widths": [[7, 7]]})
    assert cli.main(["sweep", wrong, "--out", str(tmp_path / "never2")]) == 2
    err = capsys.readouterr().err
    assert "wrong.json" in err and "network.strides" in err
    assert not (tmp_path / "never2" / "results.parquet").exists()


def _toy(config):
    """A smooth toy objective (no simulation), optimum 0 at threshold 0.3, gain 2, presynaptic."""
    return ((config["network.threshold"] - 0.3) ** 2
            + (np.log(config["network.output_gain"]) - np.log(2.0)) ** 2
            + (0.0 if config["network.signal_rule"] == "presynaptic" else 0.5))


TOY = space_lib.parse({"network.threshold": {"uniform": [0.01, 4.0]},
                       "network.output_gain": {"loguniform": [0.01, 100.0]},
                       "network.signal_rule": {"choice": ["carried", "presynaptic", "postsynaptic"]}}, "toy")


def test_optuna_batches_beat_random_on_a_toy_objective():
    budget, batch = 48, 8
    optuna_best, random_best = [], []
    for seed in range(4):
        search = strategies.OptunaSearch(TOY, seed=seed, n_startup_trials=8)
        best = np.inf
        for _ in range(budget // batch):
            configs, handles = search.ask(batch)
            values = [_toy(c) for c in configs]
            search.tell(handles, values)
            best = min(best, *values)
        optuna_best.append(best)
        random_best.append(min(_toy(c) for c in space_lib.random_trials(TOY, budget, seed)))
    assert np.mean(optuna_best) < 0.5 * np.mean(random_best), (optuna_best, random_best)


def test_halving_budgets_and_survivors():
    assert strategies.halving_budgets(2000, 100, 3, 3) == [200, 600, 2000]
    assert strategies.halving_budgets(20, 10, 2, 2) == [10, 20]
    assert strategies.survivors({"a": 3.0, "b": 1.0, "c": float("nan"), "d": 2.0}, 2) == ["b", "d"]
