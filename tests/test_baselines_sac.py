"""The SAC family on the real valve env: sac (CI) and sac-noise, sac-her and sac-her-noise
(`slow`) each train a few thousand env steps on 4 envs with brax's real trainer, then go
through the shared evaluation harness; plus the training FLOP estimate.

Kept in its own file so pytest-xdist runs it beside the other baseline tests. The four
variants share most compiled programs through the persistent cache (same env, same
networks); each variant's own training step is one more compile.
"""

from __future__ import annotations

import jax
import numpy as np
import pytest

import envs
from baselines import evaluate, methods, models, rl
from baselines.agents import ppo, sac
from envs.valve.config import ValveConfig

CONFIG = ValveConfig(shape="mixed", case="A", deviation=0.75)
TINY_SAC = dict(num_timesteps=2048, num_envs=4, episode_length=50, batch_size=32, grad_updates_per_step=1,
                min_replay_size=256, max_replay_size=4096, num_evals=1, num_eval_envs=4)
# num_evals=1: one evaluation after training; 2 adds one before it and a second eval compile.


@pytest.fixture(scope="module")
def env():
    return envs.make("valve", CONFIG)


# CI trains sac through brax's real trainer. The variants are the `slow` extended set: they
# run the same trainer with one wrapper more each, and what the wrapper adds is unit-tested
# in test_her_noise.py (HER's relabelling and its sparse reward, the OU process). sac-her
# alone cost ~150 s of a cold 2-core CI run for one more compile of the training step.
@pytest.mark.parametrize("method", ["sac",
                                    pytest.param("sac-noise", marks=pytest.mark.slow),
                                    pytest.param("sac-her", marks=pytest.mark.slow),
                                    pytest.param("sac-her-noise", marks=pytest.mark.slow)])
def test_sac_family_trains_and_evaluates_through_the_shared_harness(env, method):
    seen = []
    method = methods.get(method)
    if method.hindsight_relabelling:   # HER as the paper ran it: the sparse reward
        env = envs.make("valve", CONFIG.replace(reward="sparse"))
    make_policy, params, hyper, wall_s = rl.train(
        method, env, seed=0, overrides=TINY_SAC, progress=lambda step, metrics: seen.append((step, dict(metrics))))
    assert seen[-1][0] >= 2000                                   # it really stepped the env that far
    assert seen[-1][0] == rl.training_plan(method, {**sac.DEFAULTS, **TINY_SAC})["env_steps"]
    assert np.isfinite(seen[-1][1]["eval/episode_reward"])
    assert ("ou_noise" in hyper) == method.name.endswith("noise")
    assert ("her_probability" in hyper) == ("her" in method.name)
    assert models.param_bytes(params) > 10_000 and wall_s > 0
    result = evaluate.evaluate(CONFIG, models.policy_for_evaluation(make_policy, params), lambda key: key,
                               n_envs=3, iterations=20, key=jax.random.PRNGKey(1), tolerance_deg=0.5, env=env)
    assert result["final_error_deg"].shape == (3,) and np.isfinite(result["final_error_deg"]).all()
    assert sorted(result["shape_id"].tolist()) == [0, 1, 2]


@pytest.mark.parametrize("method, defaults", [("ppo", ppo.DEFAULTS), ("sac", sac.DEFAULTS)])
def test_training_flop_estimate_counts_inference_and_updates(method, defaults):
    obs, act = 36, 7
    method = methods.get(method)
    one = models.training_flops(method, defaults, obs, act)
    double = models.training_flops(method, {**defaults, "num_timesteps": 2 * defaults["num_timesteps"]}, obs, act)
    assert one["updates"] > 0 and one["per_env_step_flops"] > 2 * 36 * 32  # at least the first layer
    # A gradient step costs more than the forward passes of its minibatch through the policy.
    samples = defaults["batch_size"] * (defaults.get("unroll_length", 1))
    assert one["per_update_flops"] > 2 * samples * one["per_env_step_flops"]
    assert double["total_flops"] == pytest.approx(2 * one["total_flops"], rel=0.01)
    assert one["tflops"] == pytest.approx(one["total_flops"] / 1e12)


@pytest.mark.slow  # two more SAC trainer calls (~1 CPU minute); the PPO resume is in the CI set
def test_sac_trains_in_segments_through_brax_s_checkpoint_restore(env, tmp_path):
    """baselines/resumable.py on SAC: segment 2 starts from segment 1's policy and normalizer
    (brax's restore_checkpoint_path), each segment refills its buffer, and the env-step
    counts add up to the plan."""
    from baselines import resumable
    from netaif_jax import checkpoint
    # num_evals 2: brax evaluates once before training, on segment 2 the restored policy
    # (the path that broke on numpy arrays from brax's loader, 2026-12-18).
    overrides = {**TINY_SAC, "num_timesteps": 4096, "num_evals": 2}
    _, params, hyper, _, curve, plan = resumable.train(methods.get("sac"), env, 0, overrides, str(tmp_path), segment_steps=2048,
                                                       log=lambda text: None)
    assert plan["segments"] == 2 and [p["prefill_env_steps"] for p in plan["per_segment"]] == [256, 256]
    assert curve[-1]["env_steps"] == plan["env_steps"] == checkpoint.latest_step(str(tmp_path / "policy_checkpoint"))
    assert hyper["network"] == {} and not (tmp_path / "brax_sac_restore").exists()
    # One evaluation before training (segment 1's only: segment 2's restored one is not
    # recorded), then one at the end of each segment.
    first = plan["per_segment"][0]["env_steps"]
    assert [point["env_steps"] for point in curve] == [0, first, plan["env_steps"]]
    restored, record = checkpoint.restore_policy(str(tmp_path / "policy_checkpoint"), params)
    assert record["segments_done"] == 2
    # What segment 3 would restore: this policy, as brax's own loader reads it back, with the
    # device axis brax's replicated training state needs.
    from brax.training.agents.sac import checkpoint as sac_checkpoint
    restore = sac.restore_arguments(params, str(tmp_path), env, rl.hyperparameters(methods.get("sac"), overrides), 2)
    loaded = sac_checkpoint.load(restore["restore_checkpoint_path"])
    for saved, trained in zip(jax.tree_util.tree_leaves(loaded[1]), jax.tree_util.tree_leaves(params[1])):
        assert saved.shape == (jax.local_device_count(),) + np.shape(trained)
        np.testing.assert_array_equal(saved[0], np.asarray(trained))
