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
from netaif_jax import metrics


def evaluate(env_config, policy: Callable, init_policy_state: Callable[[jax.Array], Any], n_envs: int,
             iterations: int, key: jax.Array, tolerance_deg: float, env=None) -> dict:
    """Rolls `policy` out for `iterations` control steps on `n_envs` envs of `env_config`.

    init_policy_state(key) -> per-env policy state (vmapped over [B] keys).
    Returns numpy per-env arrays: final_error_deg, converged, iterations_to_convergence,
    failed, shape_id, final_grip_distance_m (grip site to handle), plus wall_s (after
    compile) and compile_s.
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

    def run(policy_argument, batched_leaves, reset_keys, policy_keys):
        act = policy if policy_argument is None else policy_argument
        full = list(leaves)
        for i, leaf in zip(batched_ids, batched_leaves):
            full[i] = leaf
        models = jax.tree_util.tree_unflatten(treedef, full)
        state = jax.vmap(env.reset_with, in_axes=(in_axes, 0))(models, reset_keys)
        policy_state = jax.vmap(init_policy_state)(policy_keys)

        def body(carry, iteration):
            state, policy_state, last_outside = carry
            action, policy_state = jax.vmap(act, in_axes=(in_axes, 0, 0))(models, state, policy_state)
            state = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))(models, state, action)
            error_deg = jnp.abs(state.info["angle_error_deg"])
            last_outside = metrics.update_last_outside(last_outside, error_deg, iteration + 1, tolerance_deg)
            return (state, policy_state, last_outside), None

        carry = (state, policy_state, jnp.zeros(n_envs, jnp.int32))
        (state, _, last_outside), _ = jax.lax.scan(body, carry, jnp.arange(iterations))
        return state.info, last_outside

    args = (policy_argument, [leaves[i] for i in batched_ids], jax.random.split(reset_key, n_envs),
            jax.random.split(policy_key, n_envs))
    start = time.perf_counter()
    compiled = jax.jit(run).lower(*args).compile()
    compile_s = time.perf_counter() - start
    start = time.perf_counter()
    info, last_outside = jax.block_until_ready(compiled(*args))
    wall_s = time.perf_counter() - start
    final = np.abs(np.asarray(info["angle_error_deg"]))
    converged = final <= tolerance_deg
    return {
        "final_error_deg": final, "converged": converged,
        "iterations_to_convergence": np.where(converged, np.asarray(last_outside) + 1, -1),
        "failed": np.asarray(info["failed"]) > 0, "shape_id": np.asarray(info["shape_id"]),
        "final_grip_distance_m": np.linalg.norm(np.asarray(info["grip_pos_m"]) - np.asarray(info["handle_pos_m"]), axis=-1),
        "wall_s": wall_s, "compile_s": compile_s,
    }


def summary(result: dict, target_deg: float) -> dict:
    """The shared summary block (same keys as `netaif run`), overall and per shape."""
    return metrics.summarize_by_shape(result, target_deg)
