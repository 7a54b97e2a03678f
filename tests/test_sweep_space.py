"""Search spaces: exact expansion, deterministic sampling, and errors that name file and key."""

from __future__ import annotations

import json
import os

import pytest

from sweeps import space as sp

SPACES = os.path.join(os.path.dirname(__file__), "..", "sweeps", "spaces")


def test_quick_grid_expands_exactly_as_declared():
    space = sp.load(os.path.join(SPACES, "quick.yaml"))
    trials = sp.grid_trials(space)
    assert len(trials) == 2 * 2 * 2
    combos = {(t["network.output_gain"], t["network.essential_interval"], t["network.signal_rule"]) for t in trials}
    assert combos == {(g, i, r) for g in (5.0, 10.0) for i in (20, 40) for r in ("carried", "presynaptic")}
    assert all(t["envs"] == 3 and t["env.shape"] == "mixed" for t in trials)
    configs = [sp.run_config(t) for t in trials]           # every trial validates before compiling
    assert len({sp.trial_id(c, 0) for c in configs}) == 8   # distinct ids
    assert sp.trial_id(configs[0], 0) == sp.trial_id(sp.run_config(trials[0]), 0)
    assert sp.trial_id(configs[0], 0) != sp.trial_id(configs[0], 1)


def test_random_space_samples_inside_its_ranges_and_repeats_by_seed():
    space = sp.load(os.path.join(SPACES, "topology.yaml"))
    trials = sp.random_trials(space, 50, seed=7)
    assert trials == sp.random_trials(space, 50, seed=7)
    assert trials != sp.random_trials(space, 50, seed=8)
    for t in trials:
        assert 0.1 <= t["network.threshold"] <= 4.0
        assert 10 <= t["network.essential_interval"] <= 100 and isinstance(t["network.essential_interval"], int)
        assert t["network.weight_distribution"] in ("uniform", "gaussian", "uniselector")
        sp.run_config(t)
    assert len({t["network.threshold"] for t in trials}) == 50
    assert space.seeds == 8


@pytest.mark.parametrize("content, key, problem", [
    ({"network.thresold": [0.1]}, "network.thresold", "unknown parameter"),
    ({"network.threshold": {"uniform": [0.5, 0.5]}}, "network.threshold", "empty range"),
    ({"network.threshold": []}, "network.threshold", "empty"),
    ({"network.threshold": ["high"]}, "network.threshold", "wrong type"),
    ({"network.feedback": [1]}, "network.feedback", "wrong type"),
    ({"network.threshold": {"normal": [0, 1]}}, "network.threshold", "unknown kind"),
    ({"base": {"envz": 3}}, "base.envz", "unknown parameter"),
])
def test_malformed_space_names_file_key_and_problem(tmp_path, content, key, problem):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(content))
    with pytest.raises(sp.SpaceError) as error:
        sp.load(str(path))
    message = str(error.value)
    assert str(path) in message and f"'{key}'" in message and problem in message


def test_out_of_range_value_fails_when_its_trial_is_built():
    space = sp.parse({"network.threshold": [-1.0]}, "inline")
    with pytest.raises(sp.ConfigError, match="network.threshold"):
        sp.run_config(sp.grid_trials(space)[0])


def test_cells_run_every_configuration_on_every_cell_under_one_config_id(tmp_path):
    """A space's cells cross every configuration, and a configuration's trials in all cells share
    one config_id (so the objective pools them); the overrides never hold the cell."""
    from sweeps import runner
    path = tmp_path / "cells.yaml"
    path.write_text("base: {envs: 3, iterations: 10, chunk: 10}\nseeds: 2\nfirst_seed: 100000\n"
                    "cells:\n  - {env.case: default}\n  - {env.case: C, env.deviation: 0.75}\n"
                    "network.output_gain: [1.0, 2.0]\n")
    space = sp.load(str(path))
    trials = runner.make_trials(sp.grid_trials(space), space.seed_values, 14, space.path, space.cells)
    assert len(trials) == 2 * 2 * 2                                   # configs x cells x seeds
    assert len({t.trial_id for t in trials}) == 8 and len({t.config_id for t in trials}) == 2
    for config_trials in (trials[:4], trials[4:]):
        assert {(t.config.env.case, t.config.env.deviation) for t in config_trials} == {("default", 0.0), ("C", 0.75)}
        assert len({t.config_id for t in config_trials}) == 1
        assert all("env.case" not in t.overrides for t in config_trials)
    assert [t.seed for t in trials[:4]] == [100000, 100001, 100000, 100001]


@pytest.mark.parametrize("cells, key, problem", [
    ("cells: {env.case: A}\n", "cells", "non-empty list"),
    ("cells:\n  - {env.cas: A}\n", "cells[0].env.cas", "unknown parameter"),
    ("cells:\n  - {network.output_gain: 2.0}\n", "cells[0].network.output_gain", "also set by base or swept"),
])
def test_malformed_cells_name_the_key(tmp_path, cells, key, problem):
    path = tmp_path / "bad.yaml"
    path.write_text("seeds: 1\nnetwork.output_gain: [1.0, 2.0]\n" + cells)
    with pytest.raises(sp.SpaceError) as error:
        sp.load(str(path))
    assert key in str(error.value) and problem in str(error.value)
