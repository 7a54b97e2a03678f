"""Baselines on the real valve env: the brax shim, the PD floor, and a tiny real PPO run.

CPU-sized: PPO trains 2,000 env steps on 4 envs (the own loop from brax's parts) through `netaif baseline`, and is evaluated by the same harness as every other
method. The SAC family is in test_baselines_sac.py.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from baselines import compat, evaluate, methods, pd
from envs.valve.config import SHAPES, ValveConfig
from netaif_jax.config import ControlLawConfig


def test_compat_shim_provides_device_put_replicated():
    compat.install()
    replicated = jax.device_put_replicated(jnp.arange(3.0), jax.local_devices()[:1])
    np.testing.assert_array_equal(np.asarray(replicated), [[0.0, 1.0, 2.0]])
    assert compat.install() is False  # idempotent: already there now


TINY_PPO = ["baseline", "ppo", "--shape", "mixed", "--case", "A", "--deviation", "0.75",
            "--timesteps", "2000", "--segment-steps", "1000", "--envs", "4", "--episode-length", "50",
            "--reward", "shaped", "--set", "unroll_length=5", "--set", "batch_size=4", "--set", "num_minibatches=2",
            "--set", "num_updates_per_batch=1", "--set", "num_evals=1", "--set", "num_eval_envs=4",
            "--set", 'network={"value_hidden_layer_sizes": [16, 16], "init_noise_std": 0.5}',
            "--train-env-set", "target_spread_deg=20", "--train-env-set", "target_random_direction=true",
            "--eval-envs", "3", "--eval-iterations", "20", "--eval-cases", "B", "C"]


def test_ppo_trains_checkpoints_reloads_and_evaluates_through_the_shared_harness(tmp_path, capsys):
    """`netaif baseline ppo` on a tiny batch, in two epochs: the own PPO loop from brax's parts,
    the policy checkpoint, the shared harness under the training case and two others, and the
    FLOP estimate; then the checkpoint reloads into a policy that reproduces the summary's errors
    exactly. Last, a run stopped after its first epoch and resumed in a new loop equals the
    uninterrupted one in every leaf of its state (parameters, Adam moments, normalizer, envs,
    keys), bit for bit."""
    import json
    import shutil
    from baselines import models
    from netaif_jax import checkpoint
    from experiments.cli import main as cli
    out = tmp_path / "ppo"
    # reward "shaped" here, "dense" in the SAC test, "sparse" with HER (slow set): each option trains.
    code = cli.main(TINY_PPO + ["--out", str(out)])
    assert code == 0
    err = capsys.readouterr().err
    steps = [int(line.split("steps")[1].split()[0].replace(",", ""))
             for line in err.splitlines() if line.startswith("[ppo] steps")]
    assert steps == [1000, 2000]                       # one evaluation per epoch
    assert "epoch 2/2 done" in err
    summary = json.loads((out / "summary.json").read_text())
    # training_iterations is the loop's own count of what it trained (its last progress step).
    assert summary["training_iterations"] == steps[-1] == summary["training_plan"]["env_steps"] == 2000
    assert summary["training_plan"]["segments"] == 2 and summary["processes"] == 1
    # 2 epochs x 25 iterations of 40 env steps x 1 pass x 2 minibatches
    assert summary["gradient_updates"] == 100
    # Goal randomization reached the training env only; the judged env keeps the fixed goal.
    assert summary["config"]["train_env"]["target_random_direction"] is True
    assert summary["config"]["env"]["target_spread_deg"] == 0.0 and not summary["config"]["env"]["target_random_direction"]
    assert summary["config"]["hyperparameters"]["network"]["value_hidden_layer_sizes"] == [16, 16]
    assert summary["model_bytes"] > 10_000
    assert 0 < summary["training_tflops"] < 0.1        # 2,000 steps, ~100 small updates: GFLOPs, not TFLOPs
    assert set(summary["per_case"]) == {"B", "C"} and set(summary["per_shape"]) == set(SHAPES)
    assert all(np.isfinite(block["accuracy_pct"]) for block in summary["per_case"].values())
    assert summary["per_case"]["B"]["final_error_deg"]["median"] != summary["final_error_deg"]["median"]

    assert summary["config"]["env"]["reward"] == "shaped"          # recorded with the run
    config = ValveConfig(shape="mixed", case="A", deviation=0.75, reward="shaped")
    env = envs.make("valve", config)
    policy, init_state, loaded = models.load_policy(str(out), env)
    assert loaded["method"] == "ppo"
    result = evaluate.evaluate(config, policy, init_state, n_envs=3, iterations=20,
                               key=jax.random.PRNGKey(1), tolerance_deg=0.5, env=env)  # the CLI's key: seed + 1
    assert sorted(result["shape_id"].tolist()) == [0, 1, 2]
    reloaded = evaluate.summary(result, config.target_deg)
    assert reloaded["final_error_deg"] == summary["final_error_deg"]

    # A process stopped after epoch 1 (stop_after_s), then the same call in a new loop: every
    # leaf of the run state equals the straight run's.
    from baselines import resumable
    from netaif_jax import checkpoint
    stopped = tmp_path / "stopped"
    overrides = {**summary["config"]["hyperparameters"], "num_timesteps": 2000}
    train_env = envs.make("valve", ValveConfig.from_dict(summary["config"]["train_env"]))
    with pytest.raises(resumable.Stopped, match="after epoch 1 of 2"):
        resumable.train(methods.get("ppo"), train_env, 0, overrides, str(stopped), log=lambda _: None,
                        stop_after_s=0.0)
    logs = []
    _, resumed, _, _, curve, plan = resumable.train(methods.get("ppo"), train_env, 0, overrides, str(stopped),
                                                    log=logs.append)
    assert logs[0] == "[ppo] resuming after epoch 1 of 2 (1,000 env steps)" and "epoch 2/2 done" in logs[-1]
    assert [p["env_steps"] for p in curve] == [1000, 2000] and plan["processes"] == 2
    template = methods.get("ppo").agent.make_loop(methods.get("ppo"), train_env, overrides, 0).init()
    straight, record = checkpoint.restore_run_state(str(out / "run_state"), template)
    again, _ = checkpoint.restore_run_state(str(stopped / "run_state"), template)
    assert record["epochs_done"] == 2 and record["gradient_updates"] == 100
    paths = [jax.tree_util.keystr(p) for p, _ in jax.tree_util.tree_flatten_with_path(straight)[0]]
    assert any("optimizer_state" in p for p in paths) and any("env_state" in p for p in paths)
    for path, a, b in zip(paths, jax.tree_util.tree_leaves(straight), jax.tree_util.tree_leaves(again)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b), err_msg=path)
    for a, b in zip(jax.tree_util.tree_leaves(checkpoint.restore_policy(str(out / "policy_checkpoint"), resumed)[0]),
                    jax.tree_util.tree_leaves(resumed)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    # Resuming under another config is refused before training, naming what differs.
    with pytest.raises(Exception, match="learning_rate"):
        resumable.train(methods.get("ppo"), train_env, 0, {**overrides, "learning_rate": 0.01}, str(stopped))


def test_training_plan_follows_brax_rounding_up_to_whole_iterations():
    from baselines import rl
    ppo, sac = methods.get("ppo"), methods.get("sac")
    # Playground's Panda PPO setting: 8M asked, 5 evaluations -> 4 epochs of 13 iterations of 163,840.
    plan = rl.training_plan(ppo, rl.hyperparameters(ppo, {"num_timesteps": 8_000_000}))
    assert plan == {"env_steps_per_iteration": 163_840, "iterations": 52, "env_steps": 8_519_680,
                    "prefill_env_steps": 0}
    sac = rl.training_plan(sac, rl.hyperparameters(sac, {"num_timesteps": 10_000, "num_envs": 128,
                                                             "min_replay_size": 1000, "num_evals": 3}))
    # prefill ceil(1000 / 128) = 8 actor steps of 128; then 2 epochs of ceil(8976 / 256) = 36.
    assert sac == {"env_steps_per_iteration": 128, "iterations": 72, "env_steps": 1024 + 72 * 128,
                   "prefill_env_steps": 1024}


@pytest.mark.parametrize("argv, needle", [
    (["ppo", "--timesteps", "20000", "--envs", "16"], "163,840 env steps"),
    (["sac", "--timesteps", "5000", "--envs", "16"], "8,192 prefill env steps"),
    (["ppo", "--timesteps", "200000", "--envs", "300"], "must divide batch_size x num_minibatches"),
    (["ppo", "--timesteps", "2000000", "--segment-steps", "1000", "--envs", "16"], "'segment_steps' = 1000"),
    (["ppo", "--timesteps", "2000000", "--segment-steps", "-5", "--envs", "16"], "'segment_steps' = -5"),
    (["ppo", "--timesteps", "2000000", "--envs", "16", "--set", 'network={"value_layers": [8]}'], "'network.value_layers'"),
    (["ppo", "--timesteps", "2000000", "--envs", "16", "--train-env-set", "target_spread_deg=-3"], "'target_spread_deg'"),
])
def test_a_request_brax_would_round_far_up_is_refused_before_compiling(tmp_path, capsys, argv, needle):
    from experiments.cli import main as cli
    code = cli.main(["baseline", *argv, "--out", str(tmp_path / "run")])
    err = capsys.readouterr().err
    assert code == 2 and needle in err, err
    assert not (tmp_path / "run").exists()    # nothing was built or written


def test_policy_checkpoint_round_trip_is_bit_exact(tmp_path):
    """Baseline policies use the runs' CheckpointManager layout; restore refuses another layout."""
    from netaif_jax import checkpoint
    params = {"policy": {"w": np.arange(12, dtype=np.float32).reshape(3, 4), "b": np.zeros(4, np.float32)},
              "normalizer": (np.ones(7, np.float32), np.array(3, np.int32))}
    checkpoint.save_policy(str(tmp_path / "policy"), 2000, params, {"method": "ppo"})
    restored, record = checkpoint.restore_policy(str(tmp_path / "policy"), params)
    assert record["method"] == "ppo" and record["step"] == 2000
    for a, b in zip(jax.tree_util.tree_leaves(params), jax.tree_util.tree_leaves(restored)):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    with pytest.raises(Exception, match="parameter layout"):
        checkpoint.restore_policy(str(tmp_path / "policy"), {"other": np.zeros(3, np.float32)})


@pytest.mark.slow  # the full task's own program and 1,500 steps: ~2 CPU minutes
def test_pd_on_the_full_task_reaches_grasps_and_turns_every_shape():
    """The full-task control law (reach -> descend -> grasp -> turn) is sound: PD finishes it."""
    config = ValveConfig(task="full", shape="mixed")
    env = envs.make("valve", config)
    policy = pd.make_policy(env, pd.PDConfig(), ControlLawConfig())
    result = evaluate.evaluate(config, policy, pd.init_state, n_envs=3,
                               iterations=1500, key=jax.random.PRNGKey(0), tolerance_deg=0.5, env=env)
    assert result["converged"].all(), result["final_error_deg"]
    assert result["final_error_deg"].max() < 0.5
    # It had to reach and grasp first: nothing converges before the gripper got there.
    assert (result["iterations_to_convergence"] > 250).all(), result["iterations_to_convergence"]
