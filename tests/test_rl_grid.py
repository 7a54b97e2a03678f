"""`netaif rl-grid` (baselines/grid.py): its spec is checked before anything compiles, a grid
folder refuses a changed config, and its tables and curves come from the runs' summaries.

No training here (the trainers run in test_baselines.py / test_baselines_sac.py): the tables
are built from summary.json files laid out as `baselines.api.train` writes them.
"""

from __future__ import annotations

import json

import pytest

from baselines import grid
from envs.config_util import ConfigError

SPEC = {"name": "tiny", "training_seeds": [0, 1], "eval_envs": 6, "eval_iterations": 50,
        "methods": {"ppo_a": {"method": "ppo", "timesteps": 4000, "envs": 4, "segment_steps": 2000,
                              "reward": "shaped", "train_env": {"target_spread_deg": 20.0},
                              "set": {"batch_size": 4, "num_minibatches": 2, "unroll_length": 5}},
                    "sac_a": {"method": "sac", "timesteps": 3000, "envs": 4,
                              "env": {"shaping.grip_cost_per_m": 50.0},
                              "set": {"min_replay_size": 256}}}}


def test_spec_round_trips_and_a_bad_field_is_named_before_compiling():
    spec = grid.GridSpec.from_dict(SPEC)
    assert grid.GridSpec.from_dict(spec.to_dict()) == spec
    assert spec.methods["ppo_a"].train_env == {"target_spread_deg": 20.0}
    bad = [({"methodz": {}}, "'methodz'"),
           ({"methods": {"x": {"method": "dqn", "timesteps": 10}}}, "'methods.x.method'"),
           ({"methods": {"x": {"method": "ppo", "timesteps": 10, "envs": 4}}}, "methods.x: "),     # < one iteration
           ({"methods": {"x": {"method": "sac", "timesteps": 9000, "env": {"shaping.grip": 1}}}},
            "methods.x.env: config field 'shaping.grip'"),
           ({"methods": {"x": {"method": "ppo", "timesteps": 4000, "envs": 4,
                               "set": {"batch_size": 4, "num_minibatches": 2, "unroll_length": 5,
                                       "network": {"value_layers": [8]}}}}}, "'network.value_layers'"),
           ({"case": "Z"}, "'case'")]
    for change, needle in bad:
        with pytest.raises(ConfigError) as error:
            grid.GridSpec.from_dict({**SPEC, **change})
        assert needle in str(error.value), (change, str(error.value))


def _fake_run(path, method, seed, mean_error):
    """A summary.json as baselines.api.train writes it (the keys the grid reads)."""
    path.mkdir(parents=True)
    block = {"final_error_deg": {"mean": mean_error, "median": mean_error / 2, "p95": 2 * mean_error}}
    summary = {"method": method, "evaluated": True, "training_iterations": 4000 + seed, "training_wall_s": 10.0,
               "device": "cpu", "backend": "mujoco", "training_tflops": 0.5, "training_plan": {"segments": 2},
               "accuracy_pct": 100 * (1 - mean_error / 45), "converged_fraction": 0.25,
               "final_error_deg": block["final_error_deg"], "per_shape": {"square": block},
               "config": {"hyperparameters": {"episode_length": 50}},
               "training_curve": [{"env_steps": 0, "eval_summed_error_deg": 2000.0},
                                  {"env_steps": 2000, "eval_summed_error_deg": 500.0 + seed}]}
    (path / "summary.json").write_text(json.dumps(summary))


def test_tables_average_training_seeds_and_a_changed_label_is_refused(tmp_path):
    spec = grid.GridSpec.from_dict(SPEC)
    _fake_run(tmp_path / "ppo_a" / "seed_0", "ppo", 0, 2.0)
    _fake_run(tmp_path / "ppo_a" / "seed_1", "ppo", 1, 4.0)
    (tmp_path / "sac_a" / "seed_0").mkdir(parents=True)   # started, never evaluated: not a row
    frame = grid.write_tables(spec, str(tmp_path))
    assert list(frame.label) == ["ppo_a", "ppo_a"] and list(frame.env_steps) == [4000, 4001]
    assert list(frame.square_mean_error_deg) == [2.0, 4.0]
    table = (tmp_path / "summary.md").read_text()
    assert "| ppo_a | ppo | shaped | 2 | 4,000 |" in table and "3.00 [2.00-4.00]" in table
    assert "sac_a" not in table
    assert (tmp_path / "curves.png").stat().st_size > 5_000
    (tmp_path / "spec.json").write_text(json.dumps(spec.to_dict()))
    changed = json.loads(json.dumps(SPEC))
    changed["methods"]["ppo_a"]["set"]["learning_rate"] = 0.01
    with pytest.raises(ConfigError, match="'ppo_a' ran with another config"):
        grid._check_same_spec(grid.GridSpec.from_dict(changed), str(tmp_path))
    added = json.loads(json.dumps(SPEC))
    added["methods"]["ppo_b"] = dict(SPEC["methods"]["ppo_a"])
    grid._check_same_spec(grid.GridSpec.from_dict(added), str(tmp_path))   # a new label may join
    grown = json.loads(json.dumps(SPEC))
    grown["methods"]["ppo_a"]["timesteps"] = 8000
    grid._check_same_spec(grid.GridSpec.from_dict(grown), str(tmp_path))   # a budget may grow (runs resume)
    grown["methods"]["ppo_a"]["timesteps"] = 2000
    with pytest.raises(ConfigError, match="another config"):
        grid._check_same_spec(grid.GridSpec.from_dict(grown), str(tmp_path))   # not shrink


def test_until_env_steps_judges_the_first_budgets_and_trains_nothing_past_them(tmp_path):
    """A screening call (`--until-env-steps`) stops every label at its judgement: with the judged
    run on disk it trains nothing (a call that would train meets stop_after_s ~0 and raises
    Stopped); without the limit the same call goes on to the final budget. A limit below a
    label's first budget is refused, naming the field."""
    from baselines.resumable import Stopped
    with_judge = json.loads(json.dumps(SPEC))
    with_judge["methods"]["ppo_a"]["judge_at"] = [2000]
    spec = grid.GridSpec.from_dict(with_judge)
    for seed in (0, 1):
        path = tmp_path / "ppo_a" / f"seed_{seed}"
        _fake_run(path, "ppo", seed, 3.0)
        summary = json.loads((path / "summary.json").read_text())
        (path / "summary.json").write_text(json.dumps({**summary, "requested_timesteps": 2000}))
    frame = grid.run(spec, str(tmp_path), only=["ppo_a"], stop_after_s=1e-9, until_env_steps=2000, log=lambda _: None)
    assert list(frame.label) == ["ppo_a", "ppo_a"]
    with pytest.raises(Stopped):
        grid.run(spec, str(tmp_path), only=["ppo_a"], stop_after_s=1e-9, log=lambda _: None)
    with pytest.raises(ConfigError, match=r"'until_env_steps' = 1999.*'ppo_a's first budget \(2,000"):
        grid.run(spec, str(tmp_path), only=["ppo_a"], until_env_steps=1999, log=lambda _: None)
