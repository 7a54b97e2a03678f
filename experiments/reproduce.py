"""`netaif reproduce`: the paper's Tables 1-8 and Fig. 6, measured on our engine beside the paper's.

Each experiment is a declared grid. Every grid point is data in one batch, not config: the
randomization case and deviation go into the per-env models (randomization.randomize's
case_ids/deviations), valve motion, sensor noise and the filter case into each env's
info["experiment"] (ValveEnv.apply_experiment). So NetAIF runs every row of every
experiment through one compiled program pair (init + chunk) of one batch size, the PD and
RL baselines through one shared-harness program each (baselines/evaluate.py). Every batch
has one size (ReproduceConfig.batch_envs): Tables 5-6's sequential bisection (sweeps.bisection)
asks, look by look, for one more block of envs at each open point; each look's batches are
filled up with Fig. 6's rows, which are independent of every decision. Each batch is a stage
of its own (StageStore), written as it finishes. Python only lays out rows, drives chunks and
writes the report (experiments/report.py); it never changes numerics.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import sys
import time
from typing import Dict, List, Optional, Sequence, Tuple

import numpy as np

from envs.config_util import ConfigError
from envs.valve.config import CASES, SHAPES, ValveConfig
from netaif_jax.config import CASE_C_LAW, RunConfig, law_by_filter_applies, release_steps
from sweeps import bisection
from experiments.protocol import (  # noqa: F401 (the protocol's names, as reproduce.X for scripts)
    SIZES, FILTER_CASES, TESTS, TEST_GRID, DISTURBANCE_FIELD, ReproduceConfig, preset, Cell, fig6_cells,
    sequential_rule, test_cell)


def cpu_seconds() -> float:
    """CPU seconds of this process (time.process_time: every thread, XLA's and MuJoCo's) plus
    those of its finished children (the deployment timing runs in a subprocess)."""
    children = os.times()
    return time.process_time() + children.children_user + children.children_system


def layout(cells: Sequence[Cell], shapes_of, seeds: int) -> List[Tuple[Cell, int]]:
    """(cell, shape id) per env: for each cell, its shapes x seeds envs."""
    return [(cell, SHAPES.index(shape)) for cell in cells for shape in shapes_of(cell) for _ in range(seeds)]


def grid_arrays(cfg: ReproduceConfig, rows: Sequence[Tuple[Cell, int]], size: int,
                default_target_rad: float = ValveConfig().target_angle_rad) -> Dict[str, np.ndarray]:
    """Per-env arrays of a batch of `size` envs (rows padded by repeating the last one).
    target_angle_rad: the cell's signed target, or default_target_rad for cells without one."""
    rows = list(rows) + [rows[-1]] * (size - len(rows))
    targets = [ValveConfig(target_deg=c.target_deg, direction=c.direction).target_angle_rad if c.target_deg > 0
               else default_target_rad for c, _ in rows]
    gains = np.zeros((size, 6), np.float32)
    stages = np.zeros((size, 2), np.float32)
    for i, (cell, _) in enumerate(rows):
        if cell.experiment != "fig6":
            field, _, _, filter_case = TESTS[cell.test]
            grid = getattr(cfg, TEST_GRID[cell.test])
            gains[i, field] = cell.value / max(grid)
            stages[i] = FILTER_CASES[filter_case]
    return {"shape_ids": np.asarray([s for _, s in rows], np.int32),
            "case_ids": np.asarray([CASES.index(c.case) for c, _ in rows], np.int32),
            "deviations": np.asarray([c.deviation for c, _ in rows], np.float32),
            "disturbance_gain": gains, "filter_stages": stages,
            "target_angle_rad": np.asarray(targets, np.float32)}


# ----- NetAIF on a grid batch ----------------------------------------------------------------------
def netaif_run_config(cfg: ReproduceConfig, base: RunConfig, n_envs: int) -> RunConfig:
    """The batch's RunConfig: the base network and control law, mixed shapes, the grids'
    largest disturbances as the env's (each env scales them), the Kalman + low-pass filter
    built in (each env's stages pick case A, B or C)."""
    changes = {f"env.disturbance.{DISTURBANCE_FIELD[g]}": max(getattr(cfg, g)) for g in DISTURBANCE_FIELD}
    changes.update({"env.shape": "mixed", "env.case": "default", "env.deviation": 0.0,
                    "env.filter.kind": "kalman+lowpass"})
    if law_by_filter_applies(base):
        # The batch's Kalman + low-pass is a container for each env's own filter stages, not a
        # filter every env runs: resolving the law from it would give every env case C's law.
        # The grid gives it per env instead (GridExperiment.init, by each env's stages).
        changes["init.law_by_filter"] = False
    return base.replace(envs=n_envs, iterations=cfg.iterations, chunk=min(cfg.chunk, cfg.iterations),
                        trace_every=cfg.trace_every, tolerance_deg=cfg.tolerance_deg, devices=1,
                        seed=cfg.seed, **changes)


def grid_experiment_class():
    """rollout.Experiment whose per-env models and disturbances come from grid arrays (data)."""
    import jax
    import jax.numpy as jnp
    from envs.valve import randomization
    from netaif_jax import control_laws, metrics, network, rollout

    class GridExperiment(rollout.Experiment):
        # Set by NetaifGrid: whether the law follows each env's filter case (law_by_filter_applies
        # of the base config, before the batch config turned it off).
        law_by_filter = False

        def grid_models(self, model_keys, shape_ids, case_ids, deviations):
            return randomization.randomize(self.env.sys, model_keys, self.env.config, shape_ids, case_ids, deviations)

        def init(self, key, grid, template=None):
            """(params, Carry) as Experiment.init, with each env's shape, case, deviation,
            disturbance gains and filter stages from `grid` (arrays [B, ...])."""
            template = self.template() if template is None else template
            env_key, net_key, param_key = jax.random.split(key, 3)
            n = self.run.envs
            model_keys, reset_keys = jnp.split(jax.random.split(env_key, 2 * n), 2)
            models, in_axes = self.grid_models(model_keys, grid["shape_ids"], grid["case_ids"], grid["deviations"])
            env_state = jax.vmap(self.env.reset_with, in_axes=(in_axes, 0))(models, reset_keys)
            env_state = jax.vmap(self.env.apply_experiment)(env_state, grid["disturbance_gain"], grid["filter_stages"])
            # Targets are data too: the goal every method reads (control law, observation,
            # reward) is info's, so one program serves every target and direction.
            env_state.info["target_angle_rad"] = jnp.asarray(grid["target_angle_rad"], jnp.float32)
            # The chunk program rebuilds the models from these (as Experiment does from model_keys).
            env_state.info["experiment"].update(case_id=grid["case_ids"], deviation=grid["deviations"])
            params = self.params(param_key, template.network)
            net_state = jax.vmap(network.init_state, in_axes=(self.params_in_axes, 0, None))(
                params, jax.random.split(net_key, n), self.choices)
            law_gains = jax.tree_util.tree_map(lambda g: jnp.broadcast_to(g, (n,)), template.law)
            if self.law_by_filter:   # a trained start's law follows each env's filter case
                stages = jnp.asarray(grid["filter_stages"])
                case_c = (stages[:, 0] > 0) & (stages[:, 1] > 0)          # Kalman and low-pass on
                law_gains = law_gains.replace(**{name: jnp.where(case_c, value, getattr(law_gains, name))
                                                 for name, value in CASE_C_LAW.items()})
            carry = rollout.Carry(env_state=env_state, net_state=net_state,
                                  law_state=control_laws.init_law_state(n), last_outside=jnp.zeros(n, jnp.int32),
                                  outcome=metrics.init_outcome(n, template.window_start), model_keys=model_keys, shape_ids=jnp.asarray(grid["shape_ids"], jnp.int32),
                                  law_gains=law_gains, release=self.init_release(n, template))
            return params, carry

        def strength_varies(self, carry):
            from envs.valve.config import CASES
            varying = [CASES.index(c) for c in CASES if "motor_strength" in randomization.CASE_PROPERTIES[c]]
            return bool(np.isin(np.asarray(carry.env_state.info["experiment"]["case_id"]), varying).any())

        def models_of(self, carry):
            experiment = carry.env_state.info["experiment"]
            return self.grid_models(carry.model_keys, carry.shape_ids, experiment["case_id"], experiment["deviation"])

        def advance(self, params, carry, n_iterations: int):
            models, in_axes = self.models_of(carry)
            return jax.lax.scan(lambda c, _: self.iterate(params, c, models, in_axes), carry, None,
                                length=n_iterations)

    return GridExperiment


class NetaifGrid:
    """Compiles the grid programs once for a batch size and runs batches of rows through them."""

    def __init__(self, cfg: ReproduceConfig, base: RunConfig, batch_envs: int, log, counters: Optional[dict] = None):
        self.cfg = cfg
        from netaif_jax import trained   # a folder's validated networks, named in the run
        self.run = trained.resolve_networks(netaif_run_config(cfg, base, batch_envs))
        self.experiment = grid_experiment_class()(self.run)
        self.experiment.law_by_filter = law_by_filter_applies(base)
        self.batch_envs = batch_envs
        self.log = log
        self.chunk = min(self.run.chunk, self.run.iterations)
        self._advance = None
        # The trained-controller protocol (RunConfig.init): every batch starts from the stored
        # networks, each env the one its assignment picks for its shape.
        self.trained, self._prepare = None, None
        if self.run.init.path:
            self.trained, prepare_for = trained.loader(self.run)
            self._prepare = prepare_for(self.experiment.params_in_axes)
        # Totals over every process that worked on this reproduction (a resumed one included).
        counters = counters or {}
        self.compile_s = counters.get("compile_s", 0.0)
        self.compiles = counters.get("compiles", 0)
        self.flops_network_per_iteration = counters.get("flops_network_per_iteration")
        self.env_iterations = counters.get("env_iterations", 0)
        self.run_s = counters.get("run_s", 0.0)

    def counters(self) -> dict:
        return {"compile_s": self.compile_s, "compiles": self.compiles, "env_iterations": self.env_iterations,
                "flops_network_per_iteration": self.flops_network_per_iteration, "run_s": self.run_s}

    def _compile(self) -> None:
        """Compiles init and the chunk program, on first use (a fully resumed run needs neither)."""
        import jax
        start = time.perf_counter()
        key = jax.random.PRNGKey(0)
        grid = grid_arrays(self.cfg, [(Cell("fig6", "default"), 0)], self.batch_envs, self.run.env.target_angle_rad)
        template = self.experiment.template()
        options = getattr(self.experiment.env, "compiler_options", None)   # MJX on a CPU (envs.mjx_import)
        init_lowered = jax.jit(self.experiment.init).lower(key, grid, template)
        init = init_lowered.compile(compiler_options=options)
        self._init = lambda k, g: init(k, g, template)  # noqa: E731
        params, carry = init_lowered.out_info   # shapes without tracing init again
        self._advance = jax.jit(lambda p, c: self.experiment.advance(p, c, self.chunk)).lower(params, carry).compile(
            compiler_options=options)
        elapsed = time.perf_counter() - start
        self.compile_s += elapsed
        self.compiles += 2
        self.log(f"NetAIF grid programs compiled for {self.batch_envs} envs in {elapsed:.0f} s")

    def evaluate(self, rows: Sequence[Tuple[Cell, int]], batch_no: int, desc: str) -> dict:
        """Per-env numpy results of `rows` (at most batch_envs) after the full budget."""
        import jax
        from tqdm import tqdm
        from netaif_jax import rollout
        if self._advance is None:
            self._compile()
        n = len(rows)
        grid = grid_arrays(self.cfg, rows, self.batch_envs, self.run.env.target_angle_rad)
        key = jax.random.fold_in(jax.random.PRNGKey(self.run.seed), batch_no)
        start = time.perf_counter()
        params, carry = self._init(key, grid)
        if self._prepare is not None:   # each env its stored network, by its grid shape
            params, carry = self._prepare(params, carry)
        traces, resets = [], []
        bar = tqdm(total=self.run.iterations, desc=desc, unit="it", file=sys.stderr, leave=False)
        for _ in range(self.run.iterations // self.chunk):
            carry, out = self._advance(params, carry)
            if self.run.trace_every:
                traces.append(np.asarray(out.error_deg[self.run.trace_every - 1::self.run.trace_every, :n]))
            resets.append(np.asarray(out.resets[:, :n].sum(axis=0)))
            bar.update(self.chunk)
        bar.close()
        if self.flops_network_per_iteration is None:
            self.flops_network_per_iteration = self.experiment.network_flops_per_iteration(params, carry)
            self.compiles += 1
        info = carry.env_state.info
        final = np.abs(np.asarray(info["angle_error_deg"]))[:n]
        converged = final <= self.run.tolerance_deg
        last_outside = np.asarray(carry.last_outside)[:n]
        self.run_s += time.perf_counter() - start
        self.env_iterations += self.batch_envs * self.run.iterations
        failed = (np.asarray(info["failed"]) > 0)[:n]
        return {"final_error_deg": final, "converged": converged,
                "iterations_to_convergence": np.where(converged, last_outside + 1, -1),
                "failed": failed, "shape_id": np.asarray(carry.shape_ids)[:n],
                **rollout.outcome_arrays(carry, final, converged, failed, n=n,
                                         underpowered=self.experiment.underpowered(carry, n)),
                "resets_total": np.asarray(carry.net_state.resets_total)[:n],
                "error_trace_deg": np.concatenate(traces, 0) if traces else np.zeros((0, n)),
                "resets_per_chunk": np.stack(resets, 0)}


# ----- baselines (shared harness) on the Fig. 6 grid ------------------------------------------------
def grid_env(env_config, grid: Dict[str, np.ndarray]):
    """A ValveEnv whose randomize() builds the grid's per-env shapes, cases and deviations, so
    baselines/evaluate.py (which asks env.randomize for its batch) runs the whole grid at once."""
    import jax.numpy as jnp
    from envs.valve import randomization
    from envs.valve.env import ValveEnv

    class GridValveEnv(ValveEnv):
        def randomize(self, rng, shape_ids=None):
            return randomization.randomize(self.sys, rng, self.config, jnp.asarray(grid["shape_ids"]),
                                           jnp.asarray(grid["case_ids"]), jnp.asarray(grid["deviations"]))

        def default_shape_ids(self, n_envs):
            return grid["shape_ids"][:n_envs]

    return GridValveEnv(env_config)


def evaluate_baseline(run_dir: Optional[str], cfg: ReproduceConfig, base: RunConfig,
                      rows: Sequence[Tuple[Cell, int]], log, batch_no: int = 0,
                      size: Optional[int] = None) -> Tuple[dict, dict]:
    """(per-env results [len(rows)], info) of PD (run_dir None) or a trained RL run folder on
    `rows` (any cells: Fig. 6's cases and deviations, and Tables 5-6's disturbance rows).
    size: the batch's compiled size (rows padded by repeating the last; default len(rows)), so
    every batch of a reproduction is one program, a persistent-cache hit after the first."""
    import jax
    from baselines import evaluate
    size = size or len(rows)
    # The batch env NetAIF's grid runs (the grids' largest disturbances, each env scaling them,
    # and the filter stages per env), so a baseline meets exactly the rows NetAIF meets.
    env_config = netaif_run_config(cfg, base, size).env
    grid = grid_arrays(cfg, rows, size)
    env = grid_env(env_config, grid)
    if run_dir is None:
        from baselines import pd
        pd_config = pd.PDConfig()
        policy = pd.make_policy(env, pd_config, base.control_law)
        init_state = pd.init_state
        info = {"method": "pd", "summary": {"kp": pd_config.kp, "kd": pd_config.kd, "training_iterations": 0,
                                             "model_bytes": 8}}
    else:
        from baselines import models
        policy, init_state, summary = models.load_policy(run_dir, env)
        info = {"method": summary.get("method", os.path.basename(run_dir.rstrip("/"))), "summary": summary,
                "run_dir": run_dir}
    key = jax.random.PRNGKey(cfg.seed + 17)
    if batch_no:   # a later bisection round draws envs of its own
        key = jax.random.fold_in(key, batch_no)
    result = evaluate.evaluate(env_config, policy, init_state, size, cfg.iterations, key,
                               cfg.tolerance_deg, env=env, experiment=grid, grasp_lost_m=base.grasp_lost_m)
    log(f"{info['method']}: {len(rows)} envs x {cfg.iterations} iterations in {result['wall_s']:.0f} s "
        f"(+{result['compile_s']:.0f} s compile)")
    info.update(wall_s=result["wall_s"], compile_s=result["compile_s"])
    result = {k: (v[: len(rows)] if isinstance(v, np.ndarray) and v.ndim and v.shape[0] == size else v)
              for k, v in result.items()}
    return result, info

# ----- resume: every finished stage is stored as it finishes ---------------------------------------
class StageStore:
    """DIR/stages/: each method's batches, each method's bisection points, the deployment
    timing, the videos and the running totals, written atomically as each finishes. A rerun
    of the same reproduction (same config hash) loads them instead of recomputing, so an
    interrupted `netaif reproduce` resumes where it stopped, with the same numbers: every
    batch's key is fold_in(seed, batch) and its rows follow from the stored results of the
    batches before it (the sequential bisection is deterministic). A stage that did work
    records its cost ({"wall_s", "cpu_s"}); `ledger` holds the costs of the stages this
    process saved or loaded, in that order: what the report's CPU table lists."""

    def __init__(self, out_dir: str, digest: str, log):
        self.ledger: Dict[str, dict] = {}
        self.dir = os.path.join(out_dir, "stages")
        finished = self.check(out_dir, digest)
        if finished:
            log(f"resuming from {self.dir}: {len(finished)} finished stage(s)")
        os.makedirs(self.dir, exist_ok=True)
        hash_path = os.path.join(self.dir, "hash.txt")
        if not os.path.exists(hash_path):
            self._atomic(hash_path, lambda f: f.write(digest.encode()))

    @staticmethod
    def check(out_dir: str, digest: str) -> List[str]:
        """The finished stages in out_dir; raises if they belong to a different reproduction."""
        stages = os.path.join(out_dir, "stages")
        hash_path = os.path.join(stages, "hash.txt")
        if not os.path.exists(hash_path):
            return []
        with open(hash_path) as f:
            stored = f.read().strip()
        if stored != digest:
            raise ConfigError(f"config field 'out' = {out_dir!r} is not allowed: it holds the stages of a "
                              f"different reproduction (config hash {stored}, this one {digest}); "
                              "use another --out folder, or delete its stages/ to start over")
        return sorted(n for n in os.listdir(stages) if n.endswith(".json"))

    def _path(self, name: str) -> str:
        return os.path.join(self.dir, name)

    @staticmethod
    def _atomic(path: str, write) -> None:
        tmp = path + ".tmp"
        with open(tmp, "wb") as f:
            write(f)
        os.replace(tmp, path)

    def load(self, name: str):
        """(DataFrame or None, dict, {array name: array}) of a finished stage, or None."""
        import pandas as pd
        meta_path = self._path(name + ".json")
        if not os.path.exists(meta_path):   # written last: a stage without it never finished
            return None
        with open(meta_path) as f:
            meta = json.load(f)
        self._enter(name, meta)
        frame_path = self._path(name + ".parquet")
        frame = pd.read_parquet(frame_path) if os.path.exists(frame_path) else None
        arrays = {}
        if os.path.exists(self._path(name + ".npz")):
            with np.load(self._path(name + ".npz")) as data:
                arrays = {k: data[k] for k in data.files}
        return frame, meta, arrays

    def save(self, name: str, meta: dict, frame=None, arrays: Optional[dict] = None) -> None:
        """Stores a stage; its JSON is written last, so a stage counts only once complete."""
        if arrays:
            self._atomic(self._path(name + ".npz"), lambda f: np.savez(f, **arrays))
        if frame is not None:
            self._atomic(self._path(name + ".parquet"), lambda f: frame.to_parquet(f, index=False))
        self._atomic(self._path(name + ".json"), lambda f: f.write(json.dumps(meta, default=float).encode()))
        self._enter(name, meta)

    def _enter(self, name: str, meta: dict) -> None:
        if isinstance(meta, dict) and "cost" in meta:
            self.ledger[name] = {"stage": name, "method": meta.get("method", name), "envs": meta.get("envs", 0),
                                 **meta["cost"]}


def resume_hash(cfg: ReproduceConfig, base: RunConfig) -> str:
    """What NetAIF's stored batches depend on: the config without its time budget (which decides
    how many looks run, not their numbers). Baselines and trained methods are checked per stage
    (baseline_stage, trained_fingerprint: their stage names carry a hash of what they ran), so a
    resumed reproduction may add a newly trained baseline, and another --trained choice is
    recomputed under new names, never read from the old stages."""
    return config_hash(dataclasses.replace(cfg, time_budget_s=0.0), base, [])


def baseline_stage(index: int, run_dir: Optional[str]) -> Tuple[str, str]:
    """(stage name, fingerprint) of a baseline: the fingerprint is its summary.json's hash, so a
    retrained run in the same folder is evaluated again."""
    if run_dir is None:
        return "baseline_0_pd", "pd"
    with open(os.path.join(run_dir, "summary.json"), "rb") as f:
        fingerprint = hashlib.sha256(f.read()).hexdigest()[:16]
    return f"baseline_{index}_{os.path.basename(os.path.normpath(run_dir))}", fingerprint


# ----- the whole reproduction ----------------------------------------------------------------------
def _method_name(run_dir: str, all_dirs: Sequence[str] = ()) -> str:
    """The report's name of a trained baseline run: its method, upper case (PPO, SAC-HER), and
    its training seed where several runs of the method are reported ("PPO seed 1"), so each
    seed keeps its own column, curve and bisection."""
    def method_and_seed(path):
        with open(os.path.join(path, "summary.json")) as f:
            summary = json.load(f)
        return (str(summary.get("method", os.path.basename(os.path.normpath(path)))).upper(),
                (summary.get("config") or {}).get("seed"))
    method, seed = method_and_seed(run_dir)
    same = [d for d in all_dirs if method_and_seed(d)[0] == method]
    return f"{method} seed {seed}" if len(same) > 1 else method


def results_frame(method: str, rows: Sequence[Tuple[Cell, int]], result: dict, batch_no: int,
                  backend: str = "", look: int = 0, rounds: Optional[Sequence[int]] = None):
    """One row per env of a batch: its cell and shape, the method, the physics backend, where
    it ran (batch; look: the bisection look of the batch, 0 after the bisection; round: the
    bisection round of its point, 0 for Fig. 6's rows) and its outcome."""
    import pandas as pd
    frame = pd.DataFrame([dataclasses.asdict(c) for c, _ in rows])
    frame["shape"] = [SHAPES[s] for _, s in rows]
    frame["method"] = method
    frame["backend"] = backend
    frame["batch"] = batch_no
    frame["look"] = look
    frame["round"] = list(rounds) if rounds is not None else 0
    for name in ("final_error_deg", "converged", "iterations_to_convergence", "failed"):
        frame[name] = np.asarray(result[name])[: len(rows)]
    if "failure_class" in result:
        from netaif_jax import metrics
        frame["failure_class"] = [metrics.FAILURE_CLASSES[i] for i in np.asarray(result["failure_class"])[: len(rows)]]
        frame["grasp_lost_at"] = np.asarray(result["grasp_lost_at"])[: len(rows)]
    if "resets_total" in result:
        frame["resets_total"] = np.asarray(result["resets_total"])[: len(rows)]
    return frame


def _rows_match(frame, rows: Sequence[Tuple[Cell, int]]) -> bool:
    """Whether a stored batch holds exactly `rows` (cells and shapes, in order)."""
    if len(frame) != len(rows):
        return False
    cells = frame[["experiment", "test", "deviation", "grid_index", "shape"]].itertuples(index=False, name=None)
    return all((c.experiment, c.test, c.deviation, c.grid_index, SHAPES[s]) == tuple(stored)
               for (c, s), stored in zip(rows, cells))


def trained_method_name(mode: str) -> str:
    return f"NetAIF trained ({mode})"


def trained_base(base: RunConfig, trained: str, mode: str, networks: Sequence[int] = ()) -> RunConfig:
    """NetAIF's base config started from the trained networks at `trained` in `mode` (among
    `networks`, init.networks, where given: a validation's choice)."""
    from netaif_jax.config import resolve_init
    return resolve_init(base.replace(**{"init.path": os.path.abspath(trained), "init.mode": mode,
                                        "init.networks": tuple(networks)}))


def trained_fingerprint(grid: "NetaifGrid") -> str:
    """What a trained method's stages depend on beyond the reproduction's hash: its whole batch
    RunConfig (init.path, mode, networks and assignment, and the network fields the mode
    resolves), the stored networks' record, and their weights' bytes (a network retrained in
    place is evaluated again), and the case-C law its filter-C envs take. A different --trained,
    --trained-modes, --trained-networks or case-C law thus names other stages: recomputed, never
    read from the old ones. Where the checkout lies is no part of it: the paths (init.path, the
    source's path) are left out, since the weights' bytes and the source's record say which
    networks ran, so a queue running from another worktree reads the same stages."""
    from envs.config_util import non_default
    run = non_default(grid.run)
    run.get("init", {}).pop("path", None)
    record = {"run": run, "source": {k: v for k, v in grid.trained.source.items() if k != "path"},
              # its release, at defaults too (round 14 made it the default: stages before it ran without)
              "release": {"distance_m": grid.run.init.release_distance_m, "after_steps": release_steps(grid.run),
                          "reads": grid.run.init.release_reads}}
    if grid.experiment.law_by_filter:   # the law its case-C envs get (set per env, not in grid.run)
        record["case_c_law"] = CASE_C_LAW
    digest = hashlib.sha256(json.dumps(record, sort_keys=True, default=str).encode())
    for name in ("w_ih", "w_hh", "w_ho", "position_ih", "position_hh", "position_ho", "uniselector_table",
                 "shape_ids", "final_error_deg"):
        digest.update(np.ascontiguousarray(getattr(grid.trained, name)).tobytes())
    return digest.hexdigest()[:12]


@dataclasses.dataclass
class MethodRun:
    """One method's share of a reproduction: its bisection state (brackets and points), its
    frames (one per batch), its traces (NetAIF's default-case rows, where kept), the first
    batch's stored meta, and how many batches and looks it took."""

    state: bisection.Sequential
    frames: list
    traces: dict
    first_meta: dict
    batches: int
    looks: int
    stopped: bool


def bisect_method(name: str, prefix: str, evaluate_batch, store: StageStore, cfg: ReproduceConfig,
                  rule: bisection.SequentialRule, fig6: Sequence[Tuple[Cell, int]], log, over_budget,
                  backend: str = "", keep_traces: bool = False) -> MethodRun:
    """Tables 5-6 for one method by sequential bisection over every test's grid, and its Fig. 6
    rows. Look by look, each open point (bisection.next_look) draws one more block of
    cfg.bisection_block envs per robustness shape; the look's rows are cut into batches of
    cfg.batch_envs, the last filled up with Fig. 6's rows still to run (Fig. 6 depends on no
    decision), and once the bisection is done Fig. 6's rest runs in full batches.
    evaluate_batch(rows, batch_no) -> (per-env result of those rows, meta to store). Each batch
    is a stage of its own (PREFIX_batch_K, loaded on a rerun, refused if it holds other rows);
    after each look every point so far is stored (PREFIX_points: n, interval, decision, CPU
    seconds), so a killed reproduction loses at most one batch and a decided point is read
    from stages/ alone. over_budget() True: no batch past the first is computed (stored ones
    still load; open points become "stopped"), and a rerun with more budget goes on from there."""
    state = bisection.sequential_start({t: getattr(cfg, TEST_GRID[t]) for t in TESTS})
    filler = list(fig6)
    frames, traces, first_meta = [], [], None
    batch_no = look_no = 0
    stopped = False
    while True:
        state, wanted = bisection.next_look(state, cfg.points_per_round)
        if not wanted and not filler:
            break
        look_no += bool(wanted)
        demand = [((test_cell(cfg, p.search, p.index), SHAPES.index(shape)), p.round) for p in wanted
                  for shape in cfg.robustness_shapes for _ in range(cfg.bisection_block)]
        size = -(-len(demand) // cfg.batch_envs) * cfg.batch_envs if demand else cfg.batch_envs
        take = min(len(filler), size - len(demand))
        rows = [row for row, _ in demand] + filler[:take]
        rounds = [k for _, k in demand] + [0] * take
        filler = filler[take:]
        look = look_no if wanted else 0
        look_frames = []
        for first in range(0, len(rows), cfg.batch_envs):
            batch_no += 1
            batch, batch_rounds = rows[first:first + cfg.batch_envs], rounds[first:first + cfg.batch_envs]
            stage = f"{prefix}_batch_{batch_no}"
            stored = store.load(stage)
            # The budget stops computing, never loading; each method's first batch always runs,
            # so every method has a row in every table.
            if stored is None and batch_no > 1 and over_budget():
                stopped = True
                break
            if stored is None:
                tested = sum(k > 0 for k in batch_rounds)
                log(f"{name} batch {batch_no}" + (f" (look {look})" if look else "") + f": {len(batch)} envs, "
                    f"{tested} in {len(wanted)} bisection point(s), {len(batch) - tested} of Fig. 6's")
                wall_start, cpu_start = time.perf_counter(), cpu_seconds()
                result, meta = evaluate_batch(batch, batch_no)
                frame = results_frame(name, batch, result, batch_no, backend, look, batch_rounds)
                # Traces of the default-case rows only: the convergence and reset plots read those.
                arrays = {}
                columns = [i for i, (cell, _) in enumerate(batch)
                           if cell.experiment == "fig6" and cell.test == "default"]
                if keep_traces and columns and "error_trace_deg" in result:
                    arrays = {"error_trace_deg": result["error_trace_deg"][:, columns],
                              "resets_per_chunk": result["resets_per_chunk"][:, columns],
                              "shape_id": np.asarray([batch[i][1] for i in columns], np.int32)}
                meta = {"method": name, "envs": len(batch), "look": look, **meta,
                        "cost": {"wall_s": time.perf_counter() - wall_start, "cpu_s": cpu_seconds() - cpu_start}}
                store.save(stage, meta, frame, arrays)
            else:
                frame, meta, arrays = stored
                if not _rows_match(frame, batch):
                    raise ConfigError(f"config field 'out' = {os.path.dirname(store.dir)!r} is not allowed: its stage "
                                      f"{stage} holds other rows than this reproduction runs there (stages of "
                                      "another version?); use another --out folder, or delete its stages/")
                log(f"{name} batch {batch_no}: loaded (finished earlier)")
            first_meta = first_meta or meta
            frames.append(frame)
            look_frames.append((frame, meta["cost"]["cpu_s"]))
            if keep_traces and arrays:
                traces.append(arrays)
        if stopped:   # the look's points keep the envs of their finished looks
            state = bisection.stop(state)
            log(f"time budget reached: {name} stops before batch {batch_no} (open points are 'stopped', "
                "Fig. 6's cells keep the envs they have)")
            break
        if wanted:
            errors: Dict[Tuple[str, int], np.ndarray] = {}
            cpu: Dict[Tuple[str, int], float] = {}
            for frame, cpu_s in look_frames:   # a point's block may straddle two batches: draw order kept
                tested = frame[frame["experiment"] != "fig6"]
                for (test, index), group in tested.groupby(["test", "grid_index"], sort=False):
                    key = (test, int(index))
                    errors[key] = np.concatenate([errors.get(key, np.zeros(0)), group["final_error_deg"].to_numpy()])
                    cpu[key] = cpu.get(key, 0.0) + cpu_s * len(group) / len(frame)
            state = bisection.record(state, rule, errors, cpu)
            store.save(f"{prefix}_points", {"method": name, "looks": look_no,
                                            "brackets": {t: [b.passing, b.failing] for t, b in state.brackets.items()},
                                            "points": [p.record() for p in state.points]})
    trace = {"error_trace_deg": np.zeros((0, 0), np.float32), "resets_per_chunk": np.zeros((0, 0)), "cells": []}
    if traces:
        trace = {k: np.concatenate([t[k] for t in traces], axis=-1) for k in ("error_trace_deg", "resets_per_chunk")}
        trace["cells"] = [("default", 0.0, int(s)) for t in traces for s in t["shape_id"]]
    return MethodRun(state, frames, trace, first_meta or {}, batch_no, look_no, stopped)


def point_records(cfg: ReproduceConfig, name: str, state: bisection.Sequential) -> List[dict]:
    """Every point of one method's searches as a row the report and bisection_points.csv read:
    the method, the test, its value and unit, plus bisection.Point.record()'s n, interval,
    decision and CPU seconds."""
    records = []
    for point in state.points:
        record = point.record()
        test = record.pop("search")
        records.append({"method": name, "test": test, "value": getattr(cfg, TEST_GRID[test])[point.index],
                        "unit": TESTS[test][1], **record})
    return records


def run_all(cfg: ReproduceConfig, base: RunConfig, baseline_dirs: Sequence[str], out_dir: str,
            log=None, trained: Optional[str] = None, trained_modes: Sequence[str] = (),
            trained_networks: Sequence[int] = ()) -> dict:
    """Runs every experiment and returns what the report needs (also stored under out_dir).
    trained: a run folder of trained networks (RunConfig.init.path); each of trained_modes adds
    the trained-controller protocol in that mode as a method of its own (Experiment 3), its
    networks picked among trained_networks (init.networks) where given."""
    import jax
    import pandas as pd
    log = log or (lambda msg: print(f"[reproduce] {msg}", file=sys.stderr, flush=True))
    wall_start = time.perf_counter()
    os.makedirs(out_dir, exist_ok=True)
    fig6 = layout(fig6_cells(cfg), lambda cell: SHAPES, cfg.seeds)
    rule = sequential_rule(cfg, base.env.target_deg)
    store = StageStore(out_dir, resume_hash(cfg, base), log)
    earlier = store.load("walls")
    earlier_wall_s = sum(p["wall_s"] for p in earlier[1]["processes"]) if earlier else 0.0

    def over_budget() -> bool:
        # The budget covers the whole reproduction, earlier (interrupted) processes included.
        return bool(cfg.time_budget_s) and earlier_wall_s + time.perf_counter() - wall_start > cfg.time_budget_s

    def bisect(name, prefix, evaluate_batch, keep_traces=False) -> MethodRun:
        return bisect_method(name, prefix, evaluate_batch, store, cfg, rule, fig6, log, over_budget,
                             base.env.backend, keep_traces)

    # NetAIF: every batch of every method at one compiled size (init + chunk programs).
    totals = store.load("netaif_totals")
    netaif = NetaifGrid(cfg, base, cfg.batch_envs, log, counters=totals[1] if totals else None)

    def netaif_batch(rows, batch_no):
        result = netaif.evaluate(rows, batch_no, f"NetAIF batch {batch_no}")
        store.save("netaif_totals", {**netaif.counters(), "device": jax.devices()[0].device_kind})
        return result, {}

    runs = {"NetAIF": bisect("NetAIF", "netaif", netaif_batch, keep_traces=True)}
    methods = {"NetAIF": {"method": "NetAIF", "summary": {}, "wall_s": netaif.run_s, "compile_s": netaif.compile_s}}
    # The trained-controller protocol: the same rows, each env starting from its stored network.
    for mode in trained_modes if trained else ():
        name = trained_method_name(mode)
        grid = NetaifGrid(cfg, trained_base(base, trained, mode, trained_networks), cfg.batch_envs, log)

        def trained_batch(rows, batch_no, grid=grid, name=name):
            return grid.evaluate(rows, batch_no, f"{name} batch {batch_no}"), {"source": grid.trained.source["path"]}

        runs[name] = bisect(name, f"netaif_trained_{mode}_{trained_fingerprint(grid)}", trained_batch)
        methods[name] = {"method": name, "summary": {"init": grid.run.init.to_dict() | {"source": "see config.json"},
                                                     "redraws": grid.run.network.redraws},
                         "wall_s": grid.run_s, "compile_s": grid.compile_s}
    # Baselines (PD, then each RL run) through the shared harness on the same rows: Fig. 6 and
    # their own Tables 5-6 bisection.
    for index, run_dir in enumerate([None] + list(baseline_dirs)):
        stage, fingerprint = baseline_stage(index, run_dir)

        def baseline_batch(rows, batch_no, run_dir=run_dir):
            result, info = evaluate_baseline(run_dir, cfg, base, rows, log, batch_no=batch_no - 1, size=cfg.batch_envs)
            return result, {"name": "PD" if run_dir is None else _method_name(run_dir, baseline_dirs), "info": info}

        name = "PD" if run_dir is None else _method_name(run_dir, baseline_dirs)
        # A retrained run in the same folder is evaluated again (its fingerprint changes).
        runs[name] = bisect(name, f"{stage}_{fingerprint}", baseline_batch)
        methods[name] = runs[name].first_meta["info"]
    table = pd.concat([frame for run in runs.values() for frame in run.frames], ignore_index=True)
    table.to_parquet(os.path.join(out_dir, "results.parquet"), index=False)
    points = {name: point_records(cfg, name, run.state) for name, run in runs.items()}
    pd.DataFrame([r for rs in points.values() for r in rs]).to_csv(os.path.join(out_dir, "bisection_points.csv"),
                                                                   index=False)
    from netaif_jax import topology
    from netaif_jax.config import n_channels
    counts = topology.build(base.network, n_channels(), n_channels()).counts()
    deploy = run_deploy_bench(cfg, out_dir, log, store)
    videos = render_videos(cfg, base, out_dir, log, store)
    # Where NetAIF's batches ran: a resumed run (say, rendering the videos) may run elsewhere.
    device = store.load("netaif_totals")[1]["device"]
    # Wall time summed over every process that worked on this reproduction.
    processes = (earlier[1]["processes"] if earlier else []) + [
        {"wall_s": time.perf_counter() - wall_start, "device": jax.devices()[0].device_kind}]
    store.save("walls", {"processes": processes})
    netaif_run = runs["NetAIF"]
    return {
        "table": table, "traces": netaif_run.traces, "brackets": netaif_run.state.brackets,
        "stopped_early": any(run.stopped for run in runs.values()),
        "brackets_by_method": {name: run.state.brackets for name, run in runs.items()},
        "points_by_method": points, "rule": rule,
        "looks_by_method": {name: run.looks for name, run in runs.items()},
        "batches_by_method": {name: run.batches for name, run in runs.items()},
        "rounds": max([p.round for p in netaif_run.state.points], default=0),
        "methods": methods, "counts": counts, "deploy": deploy, "costs": list(store.ledger.values()),
        "flops_network_per_iteration": netaif.flops_network_per_iteration,
        "compiles": netaif.compiles + len(methods) - 1, "batch_envs": cfg.batch_envs,
        "netaif_env_iterations": netaif.env_iterations, "netaif_run_s": netaif.run_s,
        "netaif_compile_s": netaif.compile_s, "wall_s": sum(p["wall_s"] for p in processes),
        "processes": processes,
        "device": device, "backend": base.env.backend, "run_config": netaif.run, "videos": videos,
        "baselines": {name: m.get("summary", {}) for name, m in methods.items()},
    }


def run_deploy_bench(cfg: ReproduceConfig, out_dir: str, log, store: Optional[StageStore] = None) -> dict:
    """Table 8: scripts/benchmarks/bench_deploy.py in its own process (it pins itself to one core)."""
    import subprocess
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    script = os.path.join(root, "scripts", "benchmarks", "bench_deploy.py")
    path = os.path.join(out_dir, "bench_deploy.json")
    stored = store.load("deploy") if store is not None else None
    if stored is not None:
        log("deployment timing: loaded (finished earlier)")
        return stored[1]
    start, cpu_start = time.perf_counter(), cpu_seconds()
    # The NumPy runtime is what is timed; its artifact builder must not claim the GPU this
    # process already holds.
    env = {**os.environ, "JAX_PLATFORMS": "cpu"}
    done = subprocess.run([sys.executable, script, "--steps", str(cfg.deploy_steps), "--repeats",
                           str(cfg.deploy_repeats), "--out", path], capture_output=True, text=True, env=env)
    if done.returncode != 0:
        raise RuntimeError(f"scripts/benchmarks/bench_deploy.py failed:\n{done.stderr[-2000:]}")
    log(f"deployment timing ({cfg.deploy_steps} steps x {cfg.deploy_repeats}) in {time.perf_counter() - start:.0f} s")
    with open(path) as f:
        result = json.load(f)
    result["method"] = "Table 8 timing"
    result["cost"] = {"wall_s": time.perf_counter() - start, "cpu_s": cpu_seconds() - cpu_start}
    if store is not None:
        store.save("deploy", result)
    return result


def render_videos(cfg: ReproduceConfig, base: RunConfig, out_dir: str, log, store: StageStore) -> dict:
    """rollout_<shape>.gif of one NetAIF rollout per shape (default physics, cfg.iterations), or
    {"skipped": reason} where no GL context can be made; a later resume on a machine with GL
    renders them (a skip is not stored as finished)."""
    from envs.valve.render import RenderUnavailable
    from experiments import video
    stored = store.load("video")
    if stored is not None and all(os.path.exists(os.path.join(out_dir, os.path.basename(p)))
                                  for p in stored[1]["gifs"].values()):
        log("videos: loaded (finished earlier)")
        return stored[1]
    frames = max(f for f in range(1, cfg.video_frames + 1) if cfg.iterations % f == 0)
    run = base.replace(**{"iterations": cfg.iterations, "env.case": "default", "env.deviation": 0.0,
                          "seed": cfg.seed, "tolerance_deg": cfg.tolerance_deg})
    start, cpu_start = time.perf_counter(), cpu_seconds()
    try:
        gifs = video.write_gifs(run, out_dir, frames=frames, seed=cfg.seed)
    except RenderUnavailable as error:
        log(f"videos: skipped: {error}")
        return {"skipped": str(error)}
    result = {"gifs": {shape: os.path.basename(path) for shape, path in gifs.items()}, "frames": frames,
              "iterations": cfg.iterations, "method": "videos",
              "cost": {"wall_s": time.perf_counter() - start, "cpu_s": cpu_seconds() - cpu_start}}
    store.save("video", result)
    log(f"videos: {len(gifs)} GIFs of {frames} frames in {time.perf_counter() - start:.0f} s")
    return result


def config_hash(cfg: ReproduceConfig, base: RunConfig, baseline_dirs: Sequence[str]) -> str:
    # Non-default fields only: a config field added later, at its default, leaves the hash (and
    # so every stored stage) as it was.
    from envs.config_util import non_default
    text = json.dumps({"reproduce": non_default(cfg), "netaif": non_default(base), "baselines": list(baseline_dirs)},
                      sort_keys=True)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


# ----- CLI ----------------------------------------------------------------------------------------


def reproduce(cfg: ReproduceConfig, base: RunConfig, baseline_dirs: Sequence[str], out: str,
              netaif_config: Optional[str] = None, trained: Optional[str] = None,
              trained_modes: Sequence[str] = ("frozen", "adaptive"), trained_networks: Sequence[int] = ()) -> str:
    """Runs (or resumes) a whole reproduction into `out` and writes its report; returns the
    report's summary text. base: NetAIF's resolved RunConfig (backend resolved: the report
    names the physics that ran); baseline_dirs: `netaif baseline ... --out DIR` folders;
    netaif_config: where base came from, for the report. Everything is checked before
    anything compiles; a different config into an existing `out` is refused.
    """
    baseline_dirs = list(baseline_dirs or [])
    for run_dir in baseline_dirs:
        if not os.path.exists(os.path.join(run_dir, "summary.json")):
            raise ConfigError(f"config field 'baselines' = {run_dir!r} is not allowed: needs a folder written by "
                              "`netaif baseline METHOD --out DIR` (summary.json and policy_checkpoint/)")
    netaif_run_config(cfg, base, 1)   # validates the batch config before anything compiles
    if trained:
        from envs.config_util import check_choice
        for mode in trained_modes:
            check_choice("trained_modes", mode, ("frozen", "adaptive", "online"))
        trained_base(base, trained, trained_modes[0] if trained_modes else "frozen", trained_networks)  # fails early
        if not os.path.exists(trained):
            raise ConfigError(f"config field 'trained' = {trained!r} is not allowed: needs a run folder with "
                              "checkpoints (netaif run --checkpoint-every) or a controller file")
    StageStore.check(out, resume_hash(cfg, base))  # before config.json changes
    from netaif_jax import runtime
    runtime.configure()
    os.makedirs(out, exist_ok=True)
    resolved = {"reproduce": cfg.to_dict(), "netaif": base.to_dict(), "baselines": baseline_dirs,
                "trained": os.path.abspath(trained) if trained else None,
                "trained_modes": list(trained_modes) if trained else [],
                "trained_networks": list(trained_networks) if trained else [],
                "hash": config_hash(cfg, base, baseline_dirs)}
    with open(os.path.join(out, "config.json"), "w") as f:
        json.dump(resolved, f, indent=2, sort_keys=True)
    from experiments import report
    measured = run_all(cfg, base, baseline_dirs, out, trained=trained, trained_modes=trained_modes if trained else (),
                       trained_networks=trained_networks)
    measured["netaif_config"] = netaif_config  # the report names where NetAIF's options came from
    with open(os.path.join(out, "config.json"), "w") as f:
        resolved["netaif_batch_run"] = measured["run_config"].to_dict()
        json.dump(resolved, f, indent=2, sort_keys=True)
    return report.write(cfg, measured, out)
