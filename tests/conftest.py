"""Shared, session-scoped fixtures for the valve environment tests (CPU, small batches), on
both physics backends (MJX and native MuJoCo).

An MJX rollout takes ~25-45 s to compile on a 2-core CPU, so the tests share very few
compiled programs:

  * one `turn` program (reset + scan of the batched step) over a 12-env batch, compiled
    once; cases, shapes and deviations only change the *values* of the per-env models,
    which are passed to it as arguments, and behaviour is varied through the actions;
  * one `full` program (the `full` task has its own reset) over the same 12-env layout.

The 12-env batch is four blocks of three envs (square, triangle, circle), one block per
randomization case: default, A (d=0.75), B (d=0.75), C (d=0.95, friction 0.05).
Every rollout is 100 control steps (200 physics steps).
"""

from __future__ import annotations

import math
import os

from netaif_jax import runtime

runtime.configure()  # persistent compilation cache: later sessions load programs in ~1 s

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
import pytest  # noqa: E402

import envs  # noqa: E402
from envs.valve import randomization  # noqa: E402
from envs.valve.config import SHAPES  # noqa: E402

T_STEPS = 100                 # control steps per rollout
BLOCK_CASES = (("default", 0.0), ("A", 0.75), ("B", 0.75), ("C", 0.95))
N_SHAPES = len(SHAPES)
N_ENVS = N_SHAPES * len(BLOCK_CASES)  # 12
SHAPE_IDS = np.arange(N_ENVS) % N_SHAPES
WRIST = 5                      # action index of the joint6 (wrist) target delta
WRIST_TURN_DEG = 45.0
WRIST_TURN_STEPS = 40          # the wrist turns during the first 40 steps, then holds 60
NAN_ENV = 4                    # case A, triangle: gets a NaN action in the NaN run
NAN_STEP = 30


def block(case: str) -> np.ndarray:
    """Env indices [3] of the block of `case` in the 12-env batch, in SHAPES order."""
    i = [c for c, _ in BLOCK_CASES].index(case)
    return np.arange(i * N_SHAPES, (i + 1) * N_SHAPES)


class Program:
    """A jitted `run(models, keys, actions) -> (final State, trajectory)` over one env.

    Only the leaves of the batched model that carry a batch axis are traced arguments; the
    rest are closed over as constants, as brax and Playground do (tracing the whole
    model makes MJX ~3x slower on CPU). One compile serves any model values with the
    same in_axes, i.e. every case and shape of that env.
    """

    def __init__(self, env, in_axes, template_models):
        self.env = env
        leaves, self.treedef = jax.tree_util.tree_flatten(template_models)
        axes = self.treedef.flatten_up_to(in_axes)
        self.batched = [i for i, ax in enumerate(axes) if ax == 0]
        self.constants = [None if ax == 0 else leaf for leaf, ax in zip(leaves, axes)]
        self.in_axes = in_axes
        self.compiles = 0

        def run(batched_leaves, keys, actions):
            self.compiles += 1  # counts traces: a second trace would mean a second compile
            full = list(self.constants)
            for i, leaf in zip(self.batched, batched_leaves):
                full[i] = leaf
            models = jax.tree_util.tree_unflatten(self.treedef, full)
            reset = jax.vmap(env.reset_with, in_axes=(in_axes, 0))
            step = jax.vmap(env.step_with, in_axes=(in_axes, 0, 0))
            state0 = reset(models, keys)

            def body(state, action):
                state = step(models, state, action)
                return state, {"qpos": state.pipeline_state.qpos, "qvel": state.pipeline_state.qvel,
                               "failed": state.info["failed"], "done": state.done,
                               "reward": state.reward, "obs": state.obs}

            final, traj = jax.lax.scan(body, state0, actions)
            return state0, final, traj

        self._run = jax.jit(run, compiler_options=env.compiler_options)   # MJX on a CPU: legacy emitters

    def __call__(self, models, actions, seed: int = 1):
        leaves = self.treedef.flatten_up_to(models)
        batched_leaves = [leaves[i] for i in self.batched]
        n_envs = actions.shape[1]
        keys = jax.random.split(jax.random.PRNGKey(seed), n_envs)
        out = self._run(batched_leaves, keys, jnp.asarray(actions, jnp.float32))
        return jax.device_get(out)


def concat_models(parts):
    """Concatenates batched models (same in_axes) along the env axis."""
    models = [m for m, _ in parts]
    in_axes = parts[0][1]
    leaves0, treedef = jax.tree_util.tree_flatten(models[0])
    axes = treedef.flatten_up_to(in_axes)
    all_leaves = [treedef.flatten_up_to(m) for m in models]
    merged = [jnp.concatenate([ls[i] for ls in all_leaves], axis=0) if ax == 0 else leaves0[i]
              for i, ax in enumerate(axes)]
    return jax.tree_util.tree_unflatten(treedef, merged), in_axes


def case_models(env, case: str, deviation: float, shape_ids, seed: int = 0):
    """(batched models, in_axes) of `env` under `case` for explicit shape ids."""
    cfg = env.config.replace(case=case, deviation=deviation)
    keys = jax.random.split(jax.random.PRNGKey(seed), len(shape_ids))
    return randomization.randomize(env.sys, keys, cfg, jnp.asarray(shape_ids))


# ----- the turn task -------------------------------------------------------------------------
# The env's physics tests run on both backends: MJX (compiled, ~40 s) and native MuJoCo
# (~3 s); each test that depends on this fixture runs once per backend.
PHYSICS_BACKENDS = ("mjx", "mujoco")


@pytest.fixture(scope="session", params=PHYSICS_BACKENDS)
def turn_env(request):
    # A faster joint-target rate than the default, so a 45 deg wrist turn fits in 40 steps.
    return envs.make("valve", shape="mixed", case="A", deviation=0.75, action_scale_rad=0.02, backend=request.param)


@pytest.fixture(scope="session")
def turn_batch(turn_env):
    """The 12-env batch: 4 case blocks x 3 shapes. Returns (models, in_axes)."""
    parts = [case_models(turn_env, case, d, np.arange(N_SHAPES), seed=10 + i)
             for i, (case, d) in enumerate(BLOCK_CASES)]
    return concat_models(parts)


@pytest.fixture(scope="session")
def turn_program(turn_env, turn_batch):
    models, in_axes = turn_batch
    return Program(turn_env, in_axes, models)


def _wrist_actions(action_scale_rad: float) -> np.ndarray:
    a = np.zeros((T_STEPS, N_ENVS, 7), np.float32)
    a[:WRIST_TURN_STEPS, :, WRIST] = math.radians(WRIST_TURN_DEG) / WRIST_TURN_STEPS / action_scale_rad
    return a


def _mixed_actions() -> np.ndarray:
    """Zeros for the default block (position hold), uniform random in [-1, 1] for the others."""
    rng = np.random.default_rng(0)
    a = rng.uniform(-1.0, 1.0, (T_STEPS, N_ENVS, 7)).astype(np.float32)
    a[:, block("default")] = 0.0
    return a


@pytest.fixture(scope="session")
def wrist_run(turn_program, turn_batch, turn_env):
    """Every env commanded the same 45 deg clockwise wrist turn. Returns (actions, outputs)."""
    actions = _wrist_actions(turn_env.config.action_scale_rad)
    assert actions[0, 0, WRIST] <= 1.0  # within the clipped action range
    return actions, turn_program(turn_batch[0], actions)


@pytest.fixture(scope="session")
def hold_run(turn_program, turn_batch):
    """Default block holds position (zero actions); the other blocks get random actions."""
    actions = _mixed_actions()
    return actions, turn_program(turn_batch[0], actions)


@pytest.fixture(scope="session")
def nan_run(turn_program, turn_batch):
    """As hold_run, but env NAN_ENV gets a NaN action at step NAN_STEP."""
    actions = _mixed_actions()
    actions[NAN_STEP, NAN_ENV, 2] = np.nan
    return actions, turn_program(turn_batch[0], actions)


# ----- the full task (its own reset: arm at home, gripper open) --------------------------------
# The full task's MJX program (its own reset) costs ~90 s of a cold CI run for one finiteness
# test; the turn tests cover MJX's stepping, so CI runs the full task on native MuJoCo and
# the slow set adds MJX.
@pytest.fixture(scope="session", params=["mujoco", pytest.param("mjx", marks=pytest.mark.slow)])
def full_env(request):
    return envs.make("valve", task="full", shape="mixed", action_scale_rad=0.02, backend=request.param)


@pytest.fixture(scope="session")
def full_run(full_env):
    """The same 4 case blocks x 3 shapes as the turn batch, under random actions."""
    models, in_axes = concat_models([case_models(full_env, case, d, np.arange(N_SHAPES), seed=20 + i)
                                     for i, (case, d) in enumerate(BLOCK_CASES)])
    program = Program(full_env, in_axes, models)
    rng = np.random.default_rng(1)
    actions = rng.uniform(-1.0, 1.0, (T_STEPS, N_ENVS, 7)).astype(np.float32)
    return models, actions, program(models, actions)


# Longest files first: CI runs `pytest -n 2 --dist loadfile --no-loadscope-reorder`
# (pyproject.toml), which hands whole files to the two workers in collection order; starting
# the heaviest files first keeps a long one from running alone at the end (longest-processing-
# time-first scheduling). Without --no-loadscope-reorder xdist sorts files by their number of
# tests instead and this order has no effect (measured 2026-12-21, queue beside it: 659 s
# with xdist's order, 585 s with this one).
# Order from a profiled cold run (2026-12-21, `pytest --durations=0`, summed per file).
HEAVY_FILES_FIRST = ("test_reproduce.py", "test_baselines_sac.py", "test_env.py", "test_backends.py",
                     "test_baselines.py", "test_distributed.py", "test_trained.py", "test_deploy.py",
                     "test_sweep_runner.py", "test_network.py", "test_examples.py")


def pytest_collection_modifyitems(session, config, items):
    rank = {name: i for i, name in enumerate(HEAVY_FILES_FIRST)}
    items.sort(key=lambda item: rank.get(item.path.name, len(rank)))  # stable: the rest keep their order


# Profiling the suite's compiles (issue 49): NETAIF_COMPILE_LOG=FILE appends one line per XLA
# compile (test, jitted function's name, seconds) from every worker, so a compile count and cost
# per test file and per program name can be read with scripts/benchmarks/suite_compiles.py. Off
# by default: it changes nothing the tests assert.
if os.environ.get("NETAIF_COMPILE_LOG"):
    from jax import monitoring as _monitoring

    def _log_compile(event: str, duration_s: float, fun_name: str = "?", **_) -> None:
        if event == "/jax/core/compile/backend_compile_duration":
            test = os.environ.get("PYTEST_CURRENT_TEST", "?").split(" ")[0]
            with open(os.environ["NETAIF_COMPILE_LOG"], "a") as f:
                f.write(f"{test}\t{fun_name}\t{duration_s:.3f}\n")

    _monitoring.register_event_duration_secs_listener(_log_compile)
