"""The two physics backends behind one env (envs/valve/physics.py): names and errors, the
native step as a pure function, and the same seeds agreeing across MJX and native MuJoCo
under NetAIF and under PD."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import envs
from envs.config_util import ConfigError
from envs.valve.config import SHAPES, ValveConfig
from envs.valve.physics import resolve_backend

AGREEMENT_ITERATIONS = 300


def test_a_backend_that_does_not_exist_fails_before_compiling(capsys):
    with pytest.raises(ConfigError, match=r"'backend' = 'bullet'.*'mjx', 'mujoco'"):
        ValveConfig(backend="bullet")
    from netaif_jax import api
    with pytest.raises(ConfigError, match="'env.backend'|'backend'"):
        api.resolve_config(**{"env.backend": "physx"})
    from experiments.cli.main import main
    assert main(["run", "--backend", "bullet", "--envs", "1", "--iterations", "10", "--out", "/dev/null/x"]) == 2
    assert "'backend' = 'bullet'" in capsys.readouterr().err
    from baselines import train
    with pytest.raises(ConfigError, match="'backend'"):
        train("pd", backend="havok", out="/dev/null/x")
    from sweeps import sweep
    with pytest.raises(ConfigError, match="'backend'"):
        sweep({"base": {"envs": 1, "iterations": 10}, "network.threshold": {"grid": [0.3]}}, out="/dev/null/x",
              backend="ode")


def test_auto_resolves_to_the_physics_this_machine_runs_and_runs_record_it():
    expected = "mjx" if jax.default_backend() != "cpu" else "mujoco"
    assert resolve_backend("auto") == expected
    assert envs.make("valve").backend == expected
    assert envs.make("valve").config.backend == expected        # env.config says what runs
    from netaif_jax import api
    assert api.resolve_config().env.backend == expected  # and so does every config.json
    assert api.resolve_config(**{"env.backend": "mjx"}).env.backend == "mjx"


def test_native_model_refuses_fields_it_cannot_vary():
    env = envs.make("valve", backend="mujoco")
    with pytest.raises(ValueError, match="cannot vary per env.*geom_pos"):
        env.sys.tree_replace({"opt.timestep": 0.001})


@pytest.fixture(scope="module")
def native_rollout():
    """A compiled 30-step rollout of 6 randomized native envs (case A, mixed shapes)."""
    env = envs.make("valve", backend="mujoco", shape="mixed", case="A", deviation=0.75)
    n, steps = 6, 30
    models, in_axes = env.randomize(jax.random.split(jax.random.PRNGKey(3), n))
    actions = jax.random.uniform(jax.random.PRNGKey(4), (steps, n, 7), minval=-1.0, maxval=1.0)

    def program(models, keys, actions):
        reset = jax.vmap(env.reset_with, in_axes=(in_axes, 0))
        step = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))
        state, (qpos, obs) = jax.lax.scan(lambda s, a: (lambda t: (t, (t.pipeline_state.qpos, t.obs)))(step(models, s, a)),
                                          reset(models, keys), actions)
        return qpos, obs

    run = jax.jit(program)
    keys = jax.random.split(jax.random.PRNGKey(5), n)
    return env, run, models, keys, actions


def test_native_step_is_a_pure_function_of_its_inputs(native_rollout):
    """Same inputs, same outputs, whatever ran before on the thread pool, whatever the order of
    the batch and whoever else is in it: the state and warm start travel as data, and the
    host's model cache is keyed by the model values."""
    env, run, models, keys, actions = native_rollout
    qpos, obs = jax.device_get(run(models, keys, actions))
    again = jax.device_get(run(models, keys, actions))
    np.testing.assert_array_equal(qpos, again[0])
    np.testing.assert_array_equal(obs, again[1])
    assert np.all(np.isfinite(qpos)) and np.abs(np.diff(qpos[:, 0], axis=0)).max() > 1e-4  # it moved
    order = np.array([5, 2, 0, 4, 1, 3])
    permuted = jax.tree.map(lambda x: x[order], models)
    qpos_p, obs_p = jax.device_get(run(permuted, keys[order], actions[:, order]))
    np.testing.assert_array_equal(qpos_p, qpos[:, order])
    np.testing.assert_array_equal(obs_p, obs[:, order])


def test_native_blow_up_in_one_env_leaves_the_others_untouched():
    """A physics blow-up in one native env (an absurd valve mass makes its contact solver
    explode) freezes that env, marks it failed, and leaves every other env exactly as in a
    batch without it."""
    env = envs.make("valve", backend="mujoco", shape="square")
    models, in_axes = env.randomize(jax.random.split(jax.random.PRNGKey(0), 3))
    actions = jnp.tile(jnp.array([0.0, 1.0, -1.0, 0.0, 0.0, 1.0, 0.0]), (40, 3, 1))

    def program(models, keys):
        state = jax.vmap(env.reset_with, in_axes=(in_axes, 0))(models, keys)
        step = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))
        final, qpos = jax.lax.scan(lambda s, a: (lambda t: (t, t.pipeline_state.qpos))(step(models, s, a)), state,
                                   actions)
        return final.info["failed"], final.obs, qpos

    keys = jax.random.split(jax.random.PRNGKey(1), 3)
    run = jax.jit(program)
    failed, obs, qpos = jax.device_get(run(models, keys))
    broken = models.replace(dof_damping=models.dof_damping.at[1].set(-1e9))  # negative damping: it explodes
    failed_b, obs_b, qpos_b = jax.device_get(run(broken, keys))
    assert failed.tolist() == [0, 0, 0] and failed_b.tolist() == [0, 1, 0]
    assert np.all(np.isfinite(obs_b)) and np.all(np.isfinite(qpos_b))
    np.testing.assert_array_equal(qpos_b[:, [0, 2]], qpos[:, [0, 2]])


@pytest.fixture(scope="module")
def netaif_on_both():
    """NetAIF's defaults on the same 3 seeds (square, triangle, circle) on each backend."""
    from netaif_jax import rollout
    from netaif_jax.config import RunConfig
    out = {}
    for backend in ("mjx", "mujoco"):
        run = RunConfig().replace(envs=3, iterations=AGREEMENT_ITERATIONS, chunk=100, trace_every=10,
                                  **{"env.shape": "mixed", "env.backend": backend})
        result = rollout.run_chunks(rollout.Experiment(run), jax.random.PRNGKey(run.seed))
        info = result["carry"].env_state.info
        result["grip_distance_m"] = np.linalg.norm(np.asarray(info["grip_pos_m"]) - np.asarray(info["handle_pos_m"]),
                                                   axis=-1)
        out[backend] = result
    return out


def test_same_seeds_agree_across_backends_under_netaif(netaif_on_both):
    """Measured (300 iterations): the error traces stay within 2.2 / 0.7 / 0.75 deg for the
    square, the triangle and the circle (0.3 / 1.1 for the first two before issue 24's defaults:
    a 2% growth bound redraws on smaller differences, so a redraw may land an iteration apart
    on the two backends). Until 2026-12-18 the circle was a cylinder, whose traces differed by
    up to 17 deg: MJX's capsule-cylinder contact let the held circle slip where native MuJoCo's
    did not (docs/backends/README.md). The networks are the same: same keys, same weights."""
    mjx, native = netaif_on_both["mjx"], netaif_on_both["mujoco"]
    np.testing.assert_array_equal(mjx["shape_id"], native["shape_id"])
    np.testing.assert_array_equal(np.asarray(mjx["params"].uniselector_table), np.asarray(native["params"].uniselector_table))
    difference = np.abs(mjx["error_trace_deg"] - native["error_trace_deg"]).max(axis=0)   # [3] per env
    square, triangle, circle = (SHAPES.index(s) for s in SHAPES)
    assert difference[square] < 4.0 and difference[triangle] < 4.0, difference
    assert difference[circle] < 3.0, difference
    # Both turn every valve most of the way and keep hold of it.
    assert (mjx["error_trace_deg"][-1] < 35.0).all() and (native["error_trace_deg"][-1] < 35.0).all()
    np.testing.assert_allclose(mjx["grip_distance_m"], native["grip_distance_m"], atol=0.005)
    assert (native["grip_distance_m"] < 0.01).all()


@pytest.mark.slow  # its own MJX PD program (~100 s on 2 cores); CI keeps the NetAIF agreement above
def test_same_seeds_agree_across_backends_under_pd():
    """PD on the control-law error, the shared harness, 300 iterations: both backends turn the
    square and triangle inside the tolerance and end within 0.1 deg of each other."""
    from baselines import evaluate, pd
    from netaif_jax.config import ControlLawConfig
    results = {}
    for backend in ("mjx", "mujoco"):
        config = ValveConfig(shape="mixed", backend=backend)
        env = envs.make("valve", config)
        policy = pd.make_policy(env, pd.PDConfig(), ControlLawConfig())
        results[backend] = evaluate.evaluate(config, policy, pd.init_state, 3,
                                             AGREEMENT_ITERATIONS, jax.random.PRNGKey(0), 0.5, env=env)
    mjx, native = results["mjx"], results["mujoco"]
    square, triangle, circle = (SHAPES.index(s) for s in SHAPES)
    for r in (mjx, native):
        assert r["converged"][square] and r["converged"][triangle], r["final_error_deg"]
        assert r["final_error_deg"][circle] < 2.0, r["final_error_deg"]
        assert (r["final_grip_distance_m"] < 0.01).all()
    difference = np.abs(mjx["final_error_deg"] - native["final_error_deg"])
    assert difference[square] < 0.1 and difference[triangle] < 0.1, difference
    np.testing.assert_allclose(mjx["final_grip_distance_m"], native["final_grip_distance_m"], atol=0.003)
