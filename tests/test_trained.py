"""The trained-controller protocol (RunConfig.init): a run that starts from stored networks.

One tiny real training run (2 square valves, 100 iterations, checkpointed by `netaif run`) and
its exported controller file are the sources; the deployed runs are real runs of 3 fresh
valves on native MuJoCo through the same API and CLI a user calls.
"""

from __future__ import annotations

import json
import os

import numpy as np
import pytest

from envs.config_util import ConfigError
from experiments.cli import main as cli
from netaif_jax import api, trained
from netaif_jax.config import InitConfig, RunConfig, resolve_init

TRAIN_ARGS = ["run", "--shape", "square", "--envs", "2", "--iterations", "100", "--chunk", "50", "--seed", "100003",
              "--quiet", "--json", "--checkpoint-every", "100"]


@pytest.fixture(scope="module")
def source(tmp_path_factory):
    out = tmp_path_factory.mktemp("trained")
    run_dir = str(out / "train")
    assert cli.main(TRAIN_ARGS + ["--out", run_dir]) == 0
    artifact = str(out / "controller.netaif")
    assert cli.main(["export", run_dir, "--out", artifact, "--json"]) == 0
    return {"run_dir": run_dir, "artifact": artifact, "out": out, "networks": trained.load(run_dir)}


def _deploy(source, mode: str, path=None, **overrides):
    return api.run(None, init_from=path or source["run_dir"], progress=False, **{
        "env.shape": "square", "envs": 3, "iterations": 100, "chunk": 50, "seed": 7, "init.mode": mode, **overrides})


def test_frozen_start_runs_the_stored_weights_and_never_redraws(source):
    networks = source["networks"]
    result = _deploy(source, "frozen", **{"init.assignment": "own_index"})
    net = result.arrays  # numpy per-env arrays
    assert result.config.network.redraws == "off"
    assert result.summary["protocol"] == "trained (frozen)"
    assert np.all(net["resets_total"] == 0)
    # env i keeps network i mod 2, bit for bit (nothing redrew it)
    # (the final carry is not in arrays; rerun through the library to read it)
    from netaif_jax import rollout
    import jax
    experiment = rollout.Experiment(result.config)
    chosen = trained.assign(networks, np.zeros(3, np.int32), "own_index")
    assert list(chosen) == [0, 1, 0]
    out = rollout.run_chunks(experiment, jax.random.PRNGKey(7), prepare=lambda p, c: trained.apply(
        c, p, experiment.params_in_axes, networks, chosen))
    np.testing.assert_array_equal(np.asarray(out["carry"].net_state.w_ih), networks.w_ih[chosen])
    np.testing.assert_array_equal(np.asarray(out["carry"].net_state.w_ho), networks.w_ho[chosen])
    np.testing.assert_array_equal(out["final_error_deg"], result.arrays["final_error_deg"])


def test_the_start_is_recorded_in_config_json_and_resolves_to_itself(source, tmp_path):
    out = str(tmp_path / "deployed")
    assert cli.main(["run", "--shape", "square", "--envs", "3", "--iterations", "100", "--chunk", "50", "--seed", "7",
                     "--quiet", "--json", "--init-from", source["run_dir"], "--init-assignment", "best",
                     "--out", out]) == 0
    with open(os.path.join(out, "config.json")) as f:
        written = RunConfig.from_dict(json.load(f))
    assert written.init.mode == "frozen" and written.network.redraws == "off"
    record = written.init.source
    assert record["kind"] == "run" and record["seed"] == 100003 and record["envs"] == 2
    assert record["iterations_done"] == 100 and record["config"]["seed"] == 100003
    assert record["networks_used"] == 1
    assert resolve_init(written) == written


def test_a_controller_file_start_equals_the_network_it_was_exported_from(source):
    file_networks = trained.load(source["artifact"])
    run_networks = source["networks"]
    index = file_networks.source["env_index"]
    assert file_networks.count == 1 and file_networks.source["kind"] == "controller"
    np.testing.assert_array_equal(file_networks.w_ih[0], run_networks.w_ih[index])
    np.testing.assert_array_equal(file_networks.w_ho[0], run_networks.w_ho[index])
    from_file = _deploy(source, "frozen", path=source["artifact"])
    from_run = _deploy(source, "frozen", **{"init.assignment": "best"})
    assert index == int(np.argmin(run_networks.final_error_deg))
    np.testing.assert_array_equal(from_file.arrays["final_error_deg"], from_run.arrays["final_error_deg"])


def test_online_mode_redraws_as_the_rule_says_and_adaptive_sets_its_test(source):
    online = _deploy(source, "online")
    assert online.config.network == RunConfig().network   # the rule as configured
    adaptive = resolve_init(RunConfig().replace(**{"init.path": "x", "init.mode": "adaptive"}))
    net, init = adaptive.network, adaptive.init
    assert net.redraws == "essential" and net.essential_growth == 0.0
    assert (net.essential_interval, net.essential_patience, net.essential_smoothing) == (
        init.adaptive_interval, init.adaptive_patience, init.adaptive_smoothing)


def test_a_trained_start_takes_its_filter_s_law_unless_told_otherwise():
    """Under Kalman + low-pass (filter case C) a trained start gets case C's law, grasp trust
    (1, 1); cases A and B, the online learner, a hand-set trust and law_by_filter=false keep theirs."""
    def law(**fields):
        run = resolve_init(RunConfig().replace(**fields))
        return run.control_law.grasp_position_trust, run.control_law.grasp_axis_trust
    trained_c = {"init.path": "x", "env.filter.kind": "kalman+lowpass"}
    assert law(**trained_c) == (1.0, 1.0)
    # Round 11: case C's law also lowers the angle gain; elsewhere NetAIF's gain stays.
    assert resolve_init(RunConfig().replace(**trained_c)).control_law.angle_gain == 0.35
    assert resolve_init(RunConfig().replace(**{"init.path": "x"})).control_law.angle_gain == RunConfig().control_law.angle_gain
    assert resolve_init(RunConfig().replace(**{**trained_c, "control_law.grasp_axis_trust": 0.5})
                        ).control_law.angle_gain == RunConfig().control_law.angle_gain
    assert law(**{**trained_c, "init.mode": "adaptive"}) == (1.0, 1.0)
    assert law(**{"init.path": "x", "env.filter.kind": "kalman"}) == (0.0, 0.0)
    assert law(**{"env.filter.kind": "kalman+lowpass"}) == (0.0, 0.0)          # online learner: unchanged
    assert law(**{**trained_c, "control_law.grasp_axis_trust": 0.5}) == (0.0, 0.5)
    assert law(**{**trained_c, "init.law_by_filter": False}) == (0.0, 0.0)
    once = resolve_init(RunConfig().replace(**trained_c))
    assert resolve_init(once) == once


def test_the_tables_5_6_grid_gives_each_env_its_own_filter_s_law(source):
    """In the Tables 5-6 grid every env's filter case is data (its Kalman / low-pass stages), and
    the batch config's Kalman + low-pass only holds them: a trained start must take case C's law
    in the case-C envs alone, not in all (the bug before 2026-12-21 evening gave every env law C,
    so the lead and the held grasp's observed pose did nothing). The online learner's batch config
    is untouched (its stored stages stay valid)."""
    import jax
    from experiments import reproduce
    from experiments.protocol import Cell
    cfg = reproduce.preset("tiny", iterations=100)
    base = reproduce.trained_base(RunConfig().replace(**{"env.backend": "mujoco"}), source["run_dir"], "frozen")
    grid = reproduce.NetaifGrid(cfg, base, 3, log=lambda m: None)
    assert grid.run.init.law_by_filter is False and grid.experiment.law_by_filter
    assert grid.run.control_law.grasp_position_trust == 0.0      # not case C's law for the batch
    rows = [(reproduce.test_cell(cfg, "location_noise_C", 0), 0), (reproduce.test_cell(cfg, "orientation_noise_A", 0), 0),
            (Cell("fig6", "default"), 0)]
    arrays = reproduce.grid_arrays(cfg, rows, 3, base.env.target_angle_rad)
    _, carry = jax.jit(grid.experiment.init)(jax.random.PRNGKey(0), arrays)
    np.testing.assert_array_equal(np.asarray(carry.law_gains.grasp_position_trust), [1.0, 0.0, 0.0])
    np.testing.assert_array_equal(np.asarray(carry.law_gains.grasp_axis_trust), [1.0, 0.0, 0.0])
    gain = np.float32(base.control_law.angle_gain)
    np.testing.assert_array_equal(np.asarray(carry.law_gains.angle_gain), np.asarray([0.35, gain, gain], np.float32))
    online = RunConfig().replace(**{"env.backend": "mujoco"})
    assert reproduce.netaif_run_config(cfg, online, 3).init == online.init
    hand_set = base.replace(**{"control_law.grasp_axis_trust": 0.5})   # a trust set by hand is kept everywhere
    assert not reproduce.NetaifGrid(cfg, hand_set, 3, log=lambda m: None).experiment.law_by_filter


def test_assignments_pick_by_index_shape_and_error():
    networks = trained.TrainedNetworks(*(np.zeros((4, 1)) for _ in range(7)),
                                       final_error_deg=np.asarray([0.3, 0.1, 0.2, 0.05]),
                                       shape_ids=np.asarray([0, 1, 0, 1], np.int32), config=RunConfig(), source={})
    shapes = np.asarray([0, 1, 0, 1, 0, 1])
    assert list(trained.assign(networks, shapes, "own_index")) == [0, 1, 2, 3, 0, 1]
    assert list(trained.assign(networks, np.asarray([1, 1, 1, 0]), "own_index")) == [1, 3, 1, 0]
    assert list(trained.assign(networks, shapes, "best_per_shape")) == [2, 3, 2, 3, 2, 3]
    assert list(trained.assign(networks, shapes, "best")) == [3] * 6
    with pytest.raises(ConfigError, match="no circle handle"):
        trained.assign(networks, np.asarray([2]), "best_per_shape")
    # sample_per_shape: distinct networks of the env's shape, converged ones only (shape 0: 0.3 and
    # 0.2 deg are inside 0.5; with tolerance 0.25 only network 2), a permutation by the seed.
    sampled = trained.assign(networks, np.asarray([0, 0, 1, 1, 0]), "sample_per_shape", seed=4)
    assert set(sampled[[0, 1]]) == {0, 2} and set(sampled[[2, 3]]) == {1, 3} and sampled[4] == sampled[0]
    assert list(trained.assign(networks, np.asarray([0, 0]), "sample_per_shape", tolerance_deg=0.25)) == [2, 2]
    orders = {tuple(trained.assign(networks, np.asarray([0, 0]), "sample_per_shape", seed=k)) for k in range(8)}
    assert orders == {(0, 2), (2, 0)}                                   # the seed decides the order
    # init.networks: only the named networks are candidates, in the order named.
    assert list(trained.assign(networks, shapes, "best_per_shape", (0, 1))) == [0, 1, 0, 1, 0, 1]
    assert list(trained.assign(networks, shapes, "own_index", (2, 0, 3))) == [2, 3, 0, 3, 2, 3]
    assert list(trained.assign(networks, shapes, "best", (0, 2))) == [2] * 6
    with pytest.raises(ConfigError, match="init.networks"):
        trained.assign(networks, shapes, "best_per_shape", (0, 9))
    with pytest.raises(ConfigError, match="in init.networks hold no triangle"):
        trained.assign(networks, shapes, "best_per_shape", (0, 2))
    config = RunConfig().replace(**{"init.path": "x", "init.networks": [2, 3]})
    assert config.init.networks == (2, 3) and RunConfig.from_json(config.to_json()) == config
    with pytest.raises(ConfigError, match="init.networks"):
        RunConfig().replace(**{"init.path": "x", "init.networks": [-1]})
    with pytest.raises(ConfigError, match="needs init.path"):
        RunConfig().replace(**{"init.networks": [1]})


def test_bad_trained_starts_fail_before_compiling_and_name_the_field(source, tmp_path):
    with pytest.raises(ConfigError, match="init.mode"):
        InitConfig(mode="thawed")
    with pytest.raises(ConfigError, match="init.assignment"):
        InitConfig(assignment="random")
    with pytest.raises(ConfigError, match="init.path"):
        trained.load(str(tmp_path / "nothing-here"))
    with pytest.raises(ConfigError, match="network.hidden_widths"):
        trained.check_compatible(source["networks"], RunConfig().replace(**{"network.hidden_widths": (21,),
                                                                          "network.strides": (7,)}))


def test_a_frozen_start_lets_go_of_a_handle_that_stays_out_of_reach(source):
    """init.release_distance_m (issue 47, round 14): once the observed handle has stayed farther
    than the distance from the grip for init.release_after_s, a frozen start commands zero for
    the rest of the episode. A distance never reached changes nothing, bit for bit; one always
    exceeded lets go at the first step that completes the delay, and then the valve stays where
    it started, 45 degrees from its goal. The distance and delay are numbers of one program."""
    assert InitConfig().release_distance_m == 0.05 and InitConfig().release_after_s == 0.2   # rounds 14-15
    off = _deploy(source, "frozen", **{"init.release_distance_m": 0.0})
    never = _deploy(source, "frozen", **{"init.release_distance_m": 1.0})
    assert "released_at" not in off.arrays and "released_envs" not in off.summary
    np.testing.assert_array_equal(never.arrays["final_error_deg"], off.arrays["final_error_deg"])
    assert np.all(never.arrays["released_at"] == -1) and never.summary["released_envs"] == 0
    at_once = _deploy(source, "frozen", **{"init.release_distance_m": 1e-6, "init.release_after_s": 0.01})
    # At reset the grip sits on the handle (distance ~0): the first far step is the second.
    first = int(at_once.arrays["released_at"][0])
    assert first in (1, 2) and list(at_once.arrays["released_at"]) == [first] * 3
    assert list(at_once.per_env["released_at"]) == [first] * 3 and at_once.summary["released_envs"] == 3
    from netaif_jax import metrics
    assert "let go of the valve (out of reach): 3 of 3 envs" in metrics.format_table(at_once.summary)
    assert "let go" not in metrics.format_table(off.summary)
    np.testing.assert_allclose(at_once.arrays["final_error_deg"], 45.0, atol=0.5)
    assert np.abs(off.arrays["final_error_deg"] - 45.0).max() > 1.0   # without it, the valve turns
    after_three = _deploy(source, "frozen", **{"init.release_distance_m": 1e-6, "init.release_after_s": 0.03})
    assert list(after_three.arrays["released_at"]) == [first + 2] * 3
    # init.release_reads "law": the law's own handle estimate, which a law that trusts the grip
    # (case C's) puts on the grip, so it never lets go; under the default law it is the observed.
    law_at_once = {"init.release_distance_m": 1e-6, "init.release_after_s": 0.01, "init.release_reads": "law"}
    assert list(_deploy(source, "frozen", **law_at_once).arrays["released_at"]) == [first] * 3
    trusting = _deploy(source, "frozen", **law_at_once, **{"control_law.grasp_position_trust": 1.0})
    assert list(trusting.arrays["released_at"]) == [-1, -1, -1]
    with pytest.raises(ConfigError, match="init.release_reads"):
        InitConfig(release_reads="guess")
    # Only a frozen start lets go: the online learner and the redrawing starts carry no release.
    from netaif_jax.config import release_steps
    assert release_steps(resolve_init(RunConfig().replace(**{"init.path": "x"}))) == 20   # 0.2 s of 0.01 s steps
    for fields in ({}, {"init.path": "x", "init.mode": "online"}, {"init.path": "x", "init.mode": "adaptive"},
                   {"init.path": "x", "init.release_distance_m": 0.0}):
        assert release_steps(resolve_init(RunConfig().replace(**fields))) == 0
    assert "released_at" not in _deploy(source, "adaptive").arrays
    with pytest.raises(ConfigError, match="init.release_distance_m"):
        InitConfig(release_distance_m=-0.01)
    with pytest.raises(ConfigError, match="init.release_after_s"):
        InitConfig(release_after_s=-1.0)


def test_a_folder_s_validated_networks_are_its_default_and_the_run_names_them(source, tmp_path):
    """A trained folder's deployment.json (the networks a validation chose, issue 47) is what a
    start from it deploys when init.networks names none: resolved into init.networks before the
    run, so its config says which ran. init.networks given, or networks_from_deployment off,
    wins; a broken file is named."""
    import shutil
    folder = str(tmp_path / "validated")
    shutil.copytree(source["run_dir"], folder)
    worse = int(np.argmax(source["networks"].final_error_deg))   # not best_per_shape's own pick
    assert worse != int(np.argmin(source["networks"].final_error_deg))
    with open(os.path.join(folder, trained.DEPLOYMENT_FILE), "w") as f:
        json.dump({"init_networks": [worse], "rule": "a test's choice"}, f)
    run = RunConfig().replace(**{"init.path": folder})
    assert trained.resolve_networks(run).init.networks == (worse,)
    assert trained.resolve_networks(run.replace(**{"init.networks": [1 - worse]})).init.networks == (1 - worse,)
    assert trained.resolve_networks(run.replace(**{"init.networks_from_deployment": False})).init.networks == ()
    assert trained.resolve_networks(RunConfig().replace(**{"init.path": source["run_dir"]})).init.networks == ()
    result = _deploy(source, "frozen", path=folder)
    assert result.config.init.networks == (worse,)
    assert result.config.init.source["networks_used_indices"] == [worse]
    with open(os.path.join(folder, trained.DEPLOYMENT_FILE), "w") as f:
        json.dump({"init_networks": "all"}, f)
    with pytest.raises(ConfigError, match="init_networks"):
        trained.resolve_networks(run)
