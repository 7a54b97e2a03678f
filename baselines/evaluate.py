"""One evaluation harness for every method: the same envs, goal, budget and metrics.

A method is a pure per-env `policy(model, env_state, policy_state) -> (action, policy_state)`.
`evaluate` rolls it out on a batch built from an env config (shapes, case, deviation) with
the same convergence bookkeeping and metrics NetAIF's rollout uses (netaif_jax.metrics).
"""

from __future__ import annotations

import time
from typing import Any, Callable

import jax
import jax.numpy as jnp
import numpy as np

import envs
from envs.valve import randomization
from netaif_jax import metrics


def evaluate(env_config, policy: Callable, init_policy_state: Callable[[jax.Array], Any], n_envs: int,
             iterations: int, key: jax.Array, tolerance_deg: float, env=None, experiment=None,
             grasp_lost_m: float = 0.02) -> dict:
    """Rolls `policy` out for `iterations` control steps on `n_envs` envs of `env_config`.

    init_policy_state(key) -> per-env policy state (vmapped over [B] keys).
    experiment: optional per-env disturbance rows of Tables 5-6, {"disturbance_gain": [B, 6],
    "filter_stages": [B, 2]} (ValveEnv.apply_experiment), applied right after the reset; the
    env config holds the largest values, each env scales them. Values are data: one program
    serves every row.
    Returns numpy per-env arrays: final_error_deg, converged, iterations_to_convergence,
    failed, shape_id, final_grip_distance_m (grip site to handle), failure_class,
    grasp_lost_at and max_error_deg (netaif_jax.metrics' bookkeeping, as NetAIF's rollout
    keeps it; the turn task holds its grasp from the start, the full task's grasp is not
    tracked), plus wall_s (after compile) and compile_s.
    """
    env = env if env is not None else envs.make("valve", env_config)
    model_key, reset_key, policy_key = jax.random.split(key, 3)
    models, in_axes = env.randomize(jax.random.split(model_key, n_envs))
    # The randomized (batched) model fields are arguments, the rest constants: every case and
    # deviation then shares one program (a persistent-cache hit), and MJX keeps its constant
    # folding of the static fields (tracing the whole model is ~3x slower on the CPU).
    leaves, treedef = jax.tree_util.tree_flatten(models)
    batched_ids = [i for i, axis in enumerate(treedef.flatten_up_to(in_axes)) if axis == 0]

    # A policy given as a jax.tree_util.Partial (as rl.policy_for_evaluation makes it) is an
    # argument too, so its parameters are inputs, not constants: policies of the same network
    # shape (the SAC variants, say) share one compiled program.
    policy_argument = policy if isinstance(policy, jax.tree_util.Partial) else None

    holds_grasp = env.config.task == "turn"

    def run(policy_argument, batched_leaves, reset_keys, policy_keys, experiment):
        act = policy if policy_argument is None else policy_argument
        full = list(leaves)
        for i, leaf in zip(batched_ids, batched_leaves):
            full[i] = leaf
        models = jax.tree_util.tree_unflatten(treedef, full)
        state = jax.vmap(env.reset_with, in_axes=(in_axes, 0))(models, reset_keys)
        if experiment is not None:
            state = jax.vmap(env.apply_experiment)(state, experiment["disturbance_gain"], experiment["filter_stages"])
        policy_state = jax.vmap(init_policy_state)(policy_keys)

        def body(carry, iteration):
            state, policy_state, last_outside, outcome = carry
            action, policy_state = jax.vmap(act, in_axes=(in_axes, 0, 0))(models, state, policy_state)
            state = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))(models, state, action)
            error_deg = jnp.abs(state.info["angle_error_deg"])
            last_outside = metrics.update_last_outside(last_outside, error_deg, iteration + 1, tolerance_deg)
            grip_distance_m = jnp.linalg.norm(state.info["grip_pos_m"] - state.info["handle_pos_m"], axis=-1)
            outcome = metrics.update_outcome(outcome, error_deg, grip_distance_m, holds_grasp, iteration + 1,
                                             grasp_lost_m)
            return (state, policy_state, last_outside, outcome), None

        outcome = metrics.init_outcome(n_envs, metrics.progress_window_start(iterations))
        carry = (state, policy_state, jnp.zeros(n_envs, jnp.int32), outcome)
        (state, _, last_outside, outcome), _ = jax.lax.scan(body, carry, jnp.arange(iterations))
        return state.info, last_outside, outcome

    if experiment is not None:
        experiment = {k: jnp.asarray(experiment[k], jnp.float32)[:n_envs] for k in ("disturbance_gain", "filter_stages")}
    args = (policy_argument, [leaves[i] for i in batched_ids], jax.random.split(reset_key, n_envs),
            jax.random.split(policy_key, n_envs), experiment)
    start = time.perf_counter()
    compiled = jax.jit(run).lower(*args).compile(compiler_options=getattr(env, "compiler_options", None))
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    info, last_outside, outcome = jax.block_until_ready(compiled(*args))
    wall_s = time.perf_counter() - start
    final = np.abs(np.asarray(info["angle_error_deg"]))
    converged = final <= tolerance_deg
    failed = np.asarray(info["failed"]) > 0
    outcome = jax.tree_util.tree_map(np.asarray, outcome)
    target_deg = np.degrees(np.abs(np.asarray(info["target_angle_rad"])))
    return {
        "final_error_deg": final, "converged": converged,
        "iterations_to_convergence": np.where(converged, np.asarray(last_outside) + 1, -1),
        "failed": failed, "shape_id": np.asarray(info["shape_id"]),
        "final_grip_distance_m": np.linalg.norm(np.asarray(info["grip_pos_m"]) - np.asarray(info["handle_pos_m"]), axis=-1),
        "failure_class": metrics.classify_failures(final, converged, failed, outcome.grasp_lost_at,
                                                   outcome.max_error_deg, outcome.window_error_deg, target_deg,
                                                   randomization.underpowered(env, models)),
        "grasp_lost_at": outcome.grasp_lost_at, "max_error_deg": outcome.max_error_deg,
        "wall_s": wall_s, "compile_s": compile_s,
    }


def summary(result: dict, target_deg: float) -> dict:
    """The shared summary block (same keys as `netaif run`), overall and per shape."""
    return metrics.summarize_by_shape(result, target_deg)
