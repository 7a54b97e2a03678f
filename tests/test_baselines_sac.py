"""The SAC family on the real valve env, trained through its loop (baselines/agents/sac_loop.py)
by baselines/resumable.py: a tiny sac run and its evaluation through the shared harness; the
same run split over two processes, and killed mid-epoch, equal to it bit for bit (every leaf
of the run state); sac-her-noise (CI) and sac-her, sac-noise (`slow`) through the loop;
the loop equal to brax's own sac.train (`slow`); plus the training FLOP estimate.

Kept in its own file so pytest-xdist runs it beside the other baseline tests. Every run uses
one env object and one layout (4 envs, tiny networks), so the sac runs share their compiled
programs (prefill, epoch, evaluation) through the persistent cache; each variant's epoch is
one more compile.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

import envs
from baselines import evaluate, her, methods, models, resumable, rl
from baselines.agents import ppo, sac
from envs.valve.config import ValveConfig
from netaif_jax import checkpoint

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
CONFIG = ValveConfig(shape="mixed", case="A", deviation=0.75)
# A prefill of 16 actor steps of 4 envs, then 3 epochs of 8 training steps (2 updates of 16
# each): 40 steps per env, so every env crosses one episode end (auto-reset) on the way.
TINY_SAC = dict(num_timesteps=64 + 3 * 8 * 4, num_envs=4, episode_length=30, batch_size=16, grad_updates_per_step=2,
                min_replay_size=64, max_replay_size=4096, num_evals=4, num_eval_envs=4,
                network={"hidden_layer_sizes": [16, 16]})
TRANSITION_FLOATS = 2 * 36 + 7 + 3   # observation and next observation, action, reward, discount, truncation


def _quiet(_):
    pass


@pytest.fixture(scope="module")
def env():
    return envs.make("valve", CONFIG)


_LOOPS = {}


def _shared_loop(method, env, hyper, seed):
    """sac.make_loop, one loop per (method, arguments, seed) in this process. On the native
    backend the programs call back into MuJoCo, which JAX's persistent cache does not keep,
    so a fresh loop recompiles its epoch (~12 s of this CPU); the in-process "processes"
    share one loop's compiled programs (it keeps nothing of a run outside the state, and the
    killed-process test runs a real second process)."""
    key = (method.name, repr(sorted(hyper.items())), seed, id(env))
    if key not in _LOOPS:
        _LOOPS[key] = _make_loop(method, env, hyper, seed)
    return _LOOPS[key]


_make_loop = sac.make_loop


@pytest.fixture(scope="module", autouse=True)
def shared_loops():
    with pytest.MonkeyPatch.context() as patch:
        patch.setattr(sac, "make_loop", _shared_loop)
        yield


def run_state(env, method_name: str, directory, overrides=TINY_SAC):
    """(loop, the run state saved in directory/run_state, its record), restored into
    loop.init() as resumable does."""
    method = methods.get(method_name)
    loop = sac.make_loop(method, env, resumable.with_epochs(method, rl.hyperparameters(method, overrides), 0), 0)
    state, record = checkpoint.restore_run_state(str(directory / "run_state"), loop.init())
    return loop, state, record


def differs(a, b) -> bool:
    return any(not np.array_equal(x, y) for x, y in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)))


def assert_same_leaves(a, b):
    paths_a, leaves_a = zip(*jax.tree_util.tree_flatten_with_path(a)[0])
    paths_b, leaves_b = zip(*jax.tree_util.tree_flatten_with_path(b)[0])
    assert paths_a == paths_b
    for path, x, y in zip(paths_a, leaves_a, leaves_b):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y), err_msg=jax.tree_util.keystr(path))


@pytest.fixture(scope="module")
def straight(env, tmp_path_factory):
    """The tiny sac run trained in one process: (directory, make_policy, params, hyper, curve, plan)."""
    directory = tmp_path_factory.mktemp("sac_straight")
    out = resumable.train(methods.get("sac"), env, 0, TINY_SAC, str(directory), log=_quiet)
    return (directory,) + out[:3] + out[4:]


def test_sac_trains_through_its_loop_and_the_shared_harness(env, straight):
    directory, make_policy, params, hyper, curve, plan = straight
    expected = sac.training_plan({**sac.DEFAULTS, **TINY_SAC})
    assert [point["env_steps"] for point in curve] == [64 + 32, 64 + 64, 64 + 96] and \
        plan["env_steps"] == expected["env_steps"] == 160                      # the prefill counts
    assert curve[-1]["gradient_updates"] == plan["gradient_updates"] == 3 * 8 * 2
    assert all(np.isfinite(point["eval_reward"]) for point in curve)
    assert hyper["network"] == {"hidden_layer_sizes": [16, 16]} and "her_probability" not in hyper
    loop, state, record = run_state(env, "sac", directory)
    assert record["epochs_done"] == 3
    # The state is the run's: the buffer holds every transition, the critic and its target
    # have moved apart from their common start, the counters agree with the plan.
    assert int(state.buffer_state.insert_position) == 160 // 4 * 4
    assert int(state.training.env_steps.lo) == 160 and int(state.training.gradient_steps.lo) == 48
    fresh = loop.init()
    assert differs(state.training.q_params, fresh.training.q_params)
    assert differs(state.training.target_q_params, state.training.q_params)
    assert differs(state.training.policy_params, fresh.training.policy_params)
    # The policy checkpoint holds the run state's policy.
    assert_same_leaves(loop.params(state), params)
    # The buffer's unfilled rows cost nothing on disk (orbax compresses them away), so a run
    # state grows with the transitions stored, not with max_replay_size.
    on_disk = sum(os.path.getsize(os.path.join(d, f)) for d, _, fs in os.walk(directory / "run_state") for f in fs)
    assert on_disk < 4096 * TRANSITION_FLOATS * 4 / 4
    assert models.param_bytes(params) > 1_000
    result = evaluate.evaluate(CONFIG, models.policy_for_evaluation(make_policy, params), lambda key: key,
                               n_envs=3, iterations=20, key=jax.random.PRNGKey(1), tolerance_deg=0.5, env=env)
    assert result["final_error_deg"].shape == (3,) and np.isfinite(result["final_error_deg"]).all()
    assert sorted(result["shape_id"].tolist()) == [0, 1, 2]


def test_sac_run_trained_in_two_processes_equals_one(env, straight, tmp_path):
    """resumable.train stopped after its first epoch, then run again: the same run state as the
    straight run, leaf for leaf (parameters, the Adam states, the temperature, the normalizer,
    the replay buffer's rows, positions and key, the envs, every key chain, the counters)."""
    with pytest.raises(resumable.Stopped):
        resumable.train(methods.get("sac"), env, 0, TINY_SAC, str(tmp_path), log=_quiet, stop_after_s=0.1)
    assert checkpoint.read_run_state_record(str(tmp_path / "run_state"))["epochs_done"] == 1
    _, _, _, _, curve, plan = resumable.train(methods.get("sac"), env, 0, TINY_SAC, str(tmp_path), log=_quiet)
    assert plan["processes"] == 2
    _, split_state, _ = run_state(env, "sac", tmp_path)
    _, straight_state, _ = run_state(env, "sac", straight[0])
    assert_same_leaves(split_state, straight_state)
    # The evaluations too: the evaluator's key chain lives in the state.
    assert [(p["env_steps"], p["eval_reward"]) for p in curve] == \
        [(p["env_steps"], p["eval_reward"]) for p in straight[4]]


KILLED_CHILD = """
import os, sys, time
from netaif_jax import runtime
runtime.configure()
import envs
from baselines import methods, resumable
from baselines.agents import sac
from envs.valve.config import ValveConfig
directory, marker = sys.argv[1], sys.argv[2]
make_loop = sac.make_loop

def slow_loop(*args, **kwargs):
    loop = make_loop(*args, **kwargs)
    epoch = loop.epoch

    def second_epoch_never_returns(state):
        done = loop.epochs_done(state)
        state, metrics = epoch(state)
        if done == 1:              # epoch 2 has run but is not saved: the parent kills us here
            open(marker, "w").close()
            time.sleep(600)
        return state, metrics
    loop.epoch = second_epoch_never_returns
    return loop
sac.make_loop = slow_loop
resumable.train(methods.get("sac"), envs.make("valve", ValveConfig(**{config})), 0, {overrides}, directory,
                log=lambda text: None)
"""


def test_sac_process_killed_mid_epoch_resumes_from_its_last_checkpoint(env, straight, tmp_path):
    """A process SIGKILLed inside its second epoch leaves the first epoch's run state; the same
    command then finishes the run, equal to the straight run leaf for leaf."""
    marker = tmp_path / "in_epoch_2"
    script = KILLED_CHILD.format(config=repr(dict(shape="mixed", case="A", deviation=0.75)), overrides=repr(TINY_SAC))
    log = tmp_path / "child.log"
    with open(log, "w") as out:
        child = subprocess.Popen([sys.executable, "-c", script, str(tmp_path / "run"), str(marker)],
                                 cwd=ROOT, stdout=out, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + 600
        while not marker.exists():
            assert child.poll() is None, log.read_text()[-3000:]
            assert time.monotonic() < deadline, "the child never reached its second epoch"
            time.sleep(0.2)
        os.kill(child.pid, signal.SIGKILL)
    finally:
        if child.poll() is None:
            child.kill()
        child.wait()
    assert child.returncode == -signal.SIGKILL
    assert checkpoint.read_run_state_record(str(tmp_path / "run" / "run_state"))["epochs_done"] == 1
    _, _, _, _, curve, plan = resumable.train(methods.get("sac"), env, 0, TINY_SAC, str(tmp_path / "run"), log=_quiet)
    assert plan["processes"] == 2 and [p["env_steps"] for p in curve] == [96, 128, 160]
    _, resumed, _ = run_state(env, "sac", tmp_path / "run")
    _, straight_state, _ = run_state(env, "sac", straight[0])
    assert_same_leaves(resumed, straight_state)


# sac-her-noise takes both options' paths through the loop in CI (the HER queue and the OU
# wrap); sac-her and sac-noise alone are the `slow` extended set, one more epoch compile each.
@pytest.mark.parametrize("method", ["sac-her-noise",
                                    pytest.param("sac-her", marks=pytest.mark.slow),
                                    pytest.param("sac-noise", marks=pytest.mark.slow)])
def test_sac_variants_train_through_the_loop_across_processes(env, method, tmp_path):
    """Each variant trains in two processes through resumable.train: the OU noise's env-step
    count continues across the seam (it is in the env state), and the replay buffer the loop
    samples relabels every batch (her_probability 1: each sampled goal is the achieved angle)."""
    overrides = {**TINY_SAC, "her_probability": 1.0} if "her" in method else TINY_SAC
    with pytest.raises(resumable.Stopped):
        resumable.train(methods.get(method), env, 0, overrides, str(tmp_path), log=_quiet, stop_after_s=0.1)
    _, _, hyper, _, curve, plan = resumable.train(methods.get(method), env, 0, overrides, str(tmp_path), log=_quiet)
    assert plan["processes"] == 2 and curve[-1]["env_steps"] == 160
    assert all(np.isfinite(point["eval_reward"]) for point in curve)
    assert ("ou_noise" in hyper) == method.endswith("noise") and ("her_probability" in hyper) == ("her" in method)
    loop, state, _ = run_state(env, method, tmp_path, overrides)
    info = state.env_state.info
    assert ("ou_env_steps" in info) == method.endswith("noise")
    if "ou_env_steps" in info:   # every env counts the run's env steps, prefill and both processes'
        np.testing.assert_array_equal(info["ou_env_steps"], np.full(4, 160))
        assert np.abs(info["ou_noise"]).max() > 0
    if "her" in method:
        assert isinstance(loop.replay_buffer, her.HindsightQueue)
        _, batch = loop.replay_buffer.sample(state.buffer_state)
        _, stored = super(her.HindsightQueue, loop.replay_buffer).sample_internal(state.buffer_state)
        np.testing.assert_array_equal(batch.observation[:, her.GOAL][:, 0],
                                      batch.next_observation[:, her.ACHIEVED][:, 0])
        assert not np.array_equal(batch.observation, stored.observation)   # the same rows, relabelled
        np.testing.assert_array_equal(batch.action, stored.action)
    else:
        assert type(loop.replay_buffer).__name__ == "UniformSamplingQueue"


@pytest.mark.slow  # brax's own trainer: one more training compile (~30 s of a 2-core CPU)
def test_sac_loop_is_brax_s_sac_train(env, straight):
    """The same seed and arguments through brax's sac.train (one CPU device): the same policy
    and normalizer and the same last evaluation, to float rounding: brax's key chain is kept
    (another key, order of updates or prefill would differ by ~1e-2), and XLA fuses brax's
    pmapped programs a little differently from the loop's jitted ones (measured: 1 ulp in
    one of the policy's weights after these 48 updates; bit for bit in other layouts)."""
    seen = []
    _, params, _, _ = rl.train(methods.get("sac"), env, 0, TINY_SAC, progress=lambda step, m: seen.append((step, m)))
    brax_leaves, loop_leaves = jax.tree_util.tree_leaves(tuple(params)), jax.tree_util.tree_leaves(tuple(straight[2]))
    assert len(brax_leaves) == len(loop_leaves)
    for a, b in zip(brax_leaves, loop_leaves):
        np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-5, atol=1e-7)
    assert seen[-1][0] == 160
    assert float(seen[-1][1]["eval/episode_reward"]) == pytest.approx(straight[4][-1]["eval_reward"], rel=1e-5)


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
