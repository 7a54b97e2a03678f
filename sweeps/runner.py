"""The vectorized sweep runner: hundreds of NetAIF configurations x seeds in a few programs.

Configurations that share a static key (categorical options, padded hidden size, env,
batch and budget; rollout.static_key) form a group. Within a group, every numeric choice
(topology masks, thresholds, gains, control-law gains) is data: a batch of T trials
(configuration x seed) is one vmapped init over T templates and one scanned chunk over
T x envs environments, compiled once per group and batch size. Each trial keeps its own run
key, so a trial's numbers equal `netaif run` of its resolved config (same padding) alone.

Results: one row per (trial, handle shape) in OUT/results.parquet, appended atomically per
batch; `resume` skips stored trials. The fully resolved sweep settings go to OUT/sweep.json,
the best configuration to OUT/best_config.json (a RunConfig for `netaif run --config`).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
import os
import time
from typing import Any, Callable, Dict, List, Optional, Sequence

import numpy as np

from envs.config_util import ConfigError, check_choice, check_positive_int
from envs.valve.config import SHAPES
from netaif_jax.config import resolve_backend
from netaif_jax.config import RunConfig
from sweeps import space as space_lib
from sweeps import strategies
from sweeps.objective import Objective, objective_of
from sweeps.store import ResultStore


# ----- trials ---------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Trial:
    overrides: Dict[str, Any]   # the configuration as drawn (dotted keys)
    seed: int
    config: RunConfig           # resolved: seed and padded hidden size set
    trial_id: str               # hash of the resolved config and seed
    config_id: str              # hash of the resolved config without the seed
    cell: Dict[str, Any] = dataclasses.field(default_factory=dict)   # the space's cell it runs in


def space_padding(space: space_lib.Space) -> int:
    """One padded hidden size for the whole sweep (the largest the space can draw), so a
    trial's program and numbers never depend on which other trials share its batch."""
    base = space_lib.run_config(space.base)
    sizes = [max(base.network.padded_hidden, sum(base.network.hidden_widths))]
    for p in space.parameters:
        if p.key == "network.hidden_widths":
            sizes += [sum(v) for v in p.values]
        if p.key == "network.padded_hidden":
            sizes += [int(v) for v in (p.values if p.kind != "int" else p.values[1:])]
    return max(sizes)


def resolved_config(overrides: Dict[str, Any], padded_hidden: int, source: str = "<space>") -> RunConfig:
    """The RunConfig a sweep runs for `overrides`: validated (errors name the space file, the
    configuration and the field), padded to the sweep's hidden size, backend resolved."""
    from netaif_jax.config import n_channels, validate_topology
    try:
        base = space_lib.run_config(overrides)
        validate_topology(base.network, n_channels(), n_channels())
    except ConfigError as error:
        raise space_lib.SpaceError(f"{source}: configuration {overrides}: {error}") from None
    resolved = base.replace(**{"network.padded_hidden": max(padded_hidden, base.network.padded_hidden)})
    return resolve_backend(resolved)  # "auto" -> the physics that runs here, in every stored row


def make_trials(configs: Sequence[Dict[str, Any]], seeds: Sequence[int], padded_hidden: int,
                source: str = "<space>", cells: Sequence[Dict[str, Any]] = ({},)) -> List[Trial]:
    """Resolved, validated trials (configs x cells x seeds, in that order); fails on any bad
    config before compiling, naming the space file, the configuration and the field.

    A configuration's trials share its config_id (the hash of its config without the cell and
    seed), so the objective pools every cell and seed of it; `overrides` never hold the cell."""
    trials = []
    for overrides in configs:
        resolved = resolved_config(overrides, padded_hidden, source)
        config_id = hashlib.sha256(resolved.replace(seed=0).to_json().encode()).hexdigest()[:16]
        for cell in cells:
            in_cell = resolved_config({**overrides, **cell}, padded_hidden, source) if cell else resolved
            for seed in seeds:
                config = in_cell.replace(seed=int(seed))
                trials.append(Trial(dict(overrides), int(seed), config, space_lib.trial_id(config, seed), config_id,
                                    dict(cell)))
    return trials


def group_trials(trials: Sequence[Trial]) -> Dict[str, List[Trial]]:
    """Trials by static key (insertion order kept)."""
    from netaif_jax import rollout
    groups: Dict[str, List[Trial]] = {}
    for trial in trials:
        groups.setdefault(rollout.static_key(trial.config), []).append(trial)
    return groups


# ----- compiled programs ----------------------------------------------------------------------
class _Programs:
    """init over T trials and one chunk over T x envs envs, for one static key."""

    def __init__(self, representative: RunConfig, n_trials: int, env, counter: "Evaluator"):
        import jax
        from netaif_jax import rollout
        self.n_trials = n_trials
        self.envs_per_trial = representative.envs
        self.chunk = min(representative.chunk, representative.iterations)
        self.trial = rollout.Experiment(representative.replace(devices=1), env=env)
        # Local devices only: under jax.distributed each process sweeps its own trials.
        self.batch = rollout.Experiment(representative.replace(envs=n_trials * representative.envs),
                                        env=self.trial.env, per_env_params=True,
                                        devices=jax.local_devices()[: representative.devices])
        # Several devices: one block of the batch per device, each run by the single-device
        # program (rollout.DeviceBlocks: bit for bit one device in exact CPU mode).
        self.blocks = self.batch.blocks()
        self._counter = counter
        self._options = getattr(self.trial.env, "compiler_options", None)   # MJX on a CPU (envs.mjx_import)
        self._init = None
        self._advance = None
        self._jax = jax

    def _shard(self, tree):
        """(params, carry) of a batch placed in device blocks (as is on one device)."""
        if self.blocks is None:
            return tree
        return self.blocks.place(tree, (self.batch.params_in_axes, 0))

    def init(self, keys, templates):
        jax = self._jax
        if self._init is None:
            fn = lambda k, t: self.trial.concat_trials(*jax.vmap(self.trial.init)(k, t))  # noqa: E731
            self._init = self._counter.compile(jax.jit(fn, compiler_options=self._options), keys, templates)
        return self._shard(self._init(keys, templates))

    def advance(self, params, carry):
        jax = self._jax
        if self._advance is None:
            shapes = jax.tree.map(lambda x: jax.ShapeDtypeStruct(x.shape, x.dtype), (params, carry))
            fn = lambda p, c: self.batch.advance(p, c, self.chunk)[0]  # noqa: E731
            if self.blocks is None:
                self._advance = self._counter.compile(jax.jit(fn, compiler_options=self._options), *shapes)
            else:
                self._advance = self._counter.compile_blocks(self.blocks, fn, shapes,
                                                             (self.batch.params_in_axes, 0), self._options)
        return self._advance(params, carry)


class Evaluator:
    """Runs batches of same-static-key trials; caches compiled programs; counts compiles."""

    def __init__(self, batch_trials: int, devices: int = 0):
        import jax
        check_positive_int("batch_trials", batch_trials)
        self.devices = devices or jax.local_device_count()
        self.batch_trials = batch_trials
        self.programs: Dict[tuple, _Programs] = {}
        self.envs: Dict[str, Any] = {}
        self.compiles = 0
        self.compile_s = 0.0

    def compile(self, jitted, *args):
        start = time.perf_counter()
        compiled = jitted.lower(*args).compile()
        self.compile_s += time.perf_counter() - start
        self.compiles += 1
        return compiled

    def compile_blocks(self, blocks, fn, shapes, in_axes, compiler_options=None):
        """One block program per device (counted once: the devices share one program)."""
        start = time.perf_counter()
        compiled = blocks.compile(fn, shapes, in_axes=in_axes, out_axes=0, compiler_options=compiler_options)
        self.compile_s += time.perf_counter() - start
        self.compiles += 1
        return compiled

    def padded_size(self, n_trials: int, envs_per_trial: int) -> int:
        """Trials per program: n rounded up so trials x envs divides over the devices."""
        step = self.devices // math.gcd(envs_per_trial, self.devices)
        return -(-n_trials // step) * step

    def programs_for(self, representative: RunConfig, n_trials: int) -> _Programs:
        import envs
        from netaif_jax import rollout
        key = (rollout.static_key(representative), n_trials)
        if key not in self.programs:
            env_key = representative.env.to_json()
            if env_key not in self.envs:
                self.envs[env_key] = envs.make("valve", representative.env)
            self.programs[key] = _Programs(representative.replace(devices=self.devices), n_trials,
                                           self.envs[env_key], self)
        return self.programs[key]

    def start(self, trials: Sequence[Trial], size: Optional[int] = None):
        """(programs, params, carry) of a batch, padded by repeating the last trial to `size`
        trials (default batch_trials) rounded up to fit the devices: one program per group."""
        import jax
        size = self.padded_size(max(size or self.batch_trials, len(trials)), trials[0].config.envs)
        programs = self.programs_for(trials[0].config, size)
        padded = list(trials) + [trials[-1]] * (size - len(trials))
        keys = np.stack([np.asarray(jax.random.PRNGKey(t.config.seed)) for t in padded])
        templates = [programs.trial.template(t.config) for t in padded]
        stacked = jax.tree_util.tree_map(lambda *x: np.stack([np.asarray(v) for v in x]), *templates)
        params, carry = programs.init(keys, stacked)
        return programs, params, carry

    def gather(self, programs: _Programs, params, carry, trial_indices: Sequence[int]):
        """The batch of the given trials (positions in the current batch), padded and re-programmed."""
        import jax
        n = programs.envs_per_trial
        size = self.padded_size(len(trial_indices), n)
        chosen = list(trial_indices) + [trial_indices[-1]] * (size - len(trial_indices))
        rows = np.concatenate([np.arange(t * n, (t + 1) * n) for t in chosen])
        new = self.programs_for(programs.trial.run, size)
        take = lambda x: x[rows]  # noqa: E731
        params, carry = jax.tree_util.tree_map(take, (params, carry))
        params, carry = new._shard((params, carry))
        return new, params, carry


def per_env_results(programs: _Programs, carry, n_trials: int) -> Dict[str, np.ndarray]:
    """Per-env arrays [n_trials, envs] of the first n_trials trials, at the carry's iteration."""
    info = carry.env_state.info
    n = programs.envs_per_trial
    tol = programs.trial.run.tolerance_deg
    error = np.abs(np.asarray(info["angle_error_deg"]))[: n_trials * n].reshape(n_trials, n)
    last_outside = np.asarray(carry.last_outside)[: n_trials * n].reshape(n_trials, n)
    converged = error <= tol
    failed = (np.asarray(info["failed"]) > 0)[: n_trials * n].reshape(n_trials, n)
    from netaif_jax import rollout
    outcome = rollout.outcome_arrays(carry, error.reshape(-1), converged.reshape(-1), failed.reshape(-1),
                                     n=n_trials * n)
    return {
        "final_error_deg": error,
        "converged": converged,
        "iterations_to_convergence": np.where(converged, last_outside + 1, -1),
        "failed": failed,
        "failure_class": outcome["failure_class"].reshape(n_trials, n),
        "resets_total": np.asarray(carry.net_state.resets_total)[: n_trials * n].reshape(n_trials, n),
        "shape_id": np.asarray(carry.shape_ids)[: n_trials * n].reshape(n_trials, n),
    }


def rows_of(trial: Trial, results: Dict[str, np.ndarray], t: int, iterations_run: int, extra: dict) -> List[dict]:
    """One row per handle shape present in trial t's envs."""
    from netaif_jax import metrics, topology
    from netaif_jax.config import n_channels
    counts = topology.build(trial.config.network, n_channels(), n_channels()).counts()
    rows = []
    for shape_index, shape in enumerate(SHAPES):
        keep = results["shape_id"][t] == shape_index
        if not keep.any():
            continue
        error = results["final_error_deg"][t][keep]
        converged = results["converged"][t][keep]
        iters = results["iterations_to_convergence"][t][keep]
        summary = metrics.summarize(error, converged, iters, trial.config.env.target_deg,
                                    results["failed"][t][keep], results["failure_class"][t][keep])
        median_iters = summary["iterations_to_convergence"]["median"]
        row = {
            "trial_id": trial.trial_id, "config_id": trial.config_id, "seed": trial.seed, "shape": shape,
            "case": trial.config.env.case, "deviation": trial.config.env.deviation,
            "task": trial.config.env.task, "envs": int(keep.sum()),
            "final_error_mean_deg": summary["final_error_deg"]["mean"],
            "final_error_median_deg": summary["final_error_deg"]["median"],
            "final_error_p95_deg": summary["final_error_deg"]["p95"],
            "final_error_max_deg": summary["final_error_deg"]["max"],
            "accuracy_pct": summary["accuracy_pct"],
            "converged_fraction": summary["converged_fraction"],
            "iterations_to_convergence_median": float("nan") if median_iters is None else median_iters,
            "iterations_charged_mean": float(np.mean(np.where(converged, iters, iterations_run))),
            "failed_fraction": summary["failed_fraction"],
            "resets_total_mean": float(np.mean(results["resets_total"][t][keep])),
            **{f"{name}_fraction": share for name, share in summary["failure_classes"].items()
               if name != "converged"},
            "iterations_run": iterations_run, **counts,
            "overrides_json": json.dumps({k: strategies.encode(v) for k, v in trial.overrides.items()}, sort_keys=True),
            "cell_json": json.dumps({k: strategies.encode(v) for k, v in trial.cell.items()}, sort_keys=True),
            "config_json": trial.config.to_json(),
            **{f"config.{k}": strategies.encode(v) for k, v in trial.overrides.items()},
            **extra,
        }
        rows.append(row)
    return rows


# ----- the sweep ------------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class SweepSettings:
    """The fully resolved settings of a sweep (written to OUT/sweep.json)."""

    space_path: str
    strategy: str = "grid"
    trials: int = 0              # configurations for random / optuna / halving-with-distributions
    batch_trials: int = 64       # trials (configuration x seed) per compiled batch
    seed: int = 0                # of the random / Optuna proposals
    eta: int = 3                 # halving: keep the best 1/eta at each rung
    rungs: int = 3               # halving: number of rungs
    devices: int = 0             # 0: every local device

    def __post_init__(self):
        check_choice("strategy", self.strategy, strategies.STRATEGIES)
        check_positive_int("trials", self.trials, minimum=0)
        if self.strategy in ("random", "optuna") and self.trials < 1:
            raise ConfigError(f"trials: got {self.trials}; allowed: >= 1 for strategy {self.strategy}")
        check_positive_int("batch_trials", self.batch_trials)
        check_positive_int("seed", self.seed, minimum=0)
        check_positive_int("eta", self.eta, minimum=2)
        check_positive_int("rungs", self.rungs)
        check_positive_int("devices", self.devices, minimum=0)


class Sweep:
    """One sweep: a space, settings and an output folder. `run()` evaluates what is not stored."""

    def __init__(self, space: space_lib.Space, settings: SweepSettings, out_dir: str,
                 objective: Optional[Objective] = None, resume: bool = False,
                 progress: bool = True, on_batch: Optional[Callable[[int], None]] = None):
        import jax
        self.space = space
        self.settings = settings
        self.objective = objective or objective_of(space)
        self.out_dir = out_dir
        self.process_index, self.process_count = jax.process_index(), jax.process_count()
        self.store = ResultStore(out_dir, self.process_index, self.process_count)
        self.padding = space_padding(space)
        self.seeds = space.seed_values
        self.on_batch = on_batch
        self.progress = progress
        self.evaluated_trials = 0
        self.skipped_trials = 0
        self.batches = 0
        self._check_resume(resume)
        # Validate every fixed trial now: a bad space fails before anything compiles.
        if len(space.cells) > 1 and settings.strategy == "halving":
            # Cells compile apart (the env is static), so a rung would rank each cell alone.
            raise ConfigError(f"{space.path}: cells: halving ranks one compiled batch at a time and cannot "
                              "pool cells; use the grid, random or optuna strategy")
        if settings.strategy != "optuna":
            self.candidates = strategies.candidate_configs(space, settings.strategy, settings.trials, settings.seed)
            self.trials = make_trials(self.candidates, self.seeds, self.padding, space.path, space.cells)
        self.evaluator = Evaluator(settings.batch_trials, settings.devices)

    # -- bookkeeping ---------------------------------------------------------------------------
    def _manifest(self) -> dict:
        return {"settings": dataclasses.asdict(self.settings), "objective": dataclasses.asdict(self.objective),
                "space": {"base": dict(self.space.base), "seeds": self.space.seeds, "cells": list(self.space.cells),
                          "first_seed": self.space.first_seed,
                          "parameters": [dataclasses.asdict(p) for p in self.space.parameters]},
                "padded_hidden": self.padding}

    def _check_resume(self, resume: bool) -> None:
        path = os.path.join(self.out_dir, "sweep.json")
        manifest = json.loads(json.dumps(self._manifest(), default=list))
        if os.path.exists(path):
            with open(path) as f:
                stored = json.load(f)
            if not resume:
                raise ConfigError(f"{self.out_dir}: holds a sweep already; pass --resume to continue it "
                                  "or choose another --out")
            if stored.get("manifest") != manifest:
                raise ConfigError(f"{self.out_dir}: --resume needs the same space and settings as the "
                                  "stored sweep.json")
        with open(path, "w") as f:
            json.dump({"manifest": manifest}, f, indent=2)

    def _partition(self, items: list) -> list:
        """Under jax.distributed each process takes every process_count-th item."""
        return items[self.process_index::self.process_count]

    def _batches(self, trials: Sequence[Trial]):
        """(batch, program size): batches of trials that share a static key, whole
        configurations (all seeds) together; one program size per group."""
        per_batch = max(1, self.settings.batch_trials // len(self.seeds)) * len(self.seeds)
        for group in group_trials(trials).values():
            size = min(per_batch, len(group))
            for start in range(0, len(group), per_batch):
                yield group[start:start + per_batch], size

    def _evaluate(self, batch: Sequence[Trial], size: int, rung_budgets: Optional[List[int]] = None) -> List[dict]:
        """Runs a batch to its budget (or through halving rungs) and returns its rows."""
        start = time.perf_counter()
        programs, params, carry = self.evaluator.start(batch, size)
        run = batch[0].config
        budgets = rung_budgets or [run.iterations]
        active = list(range(len(batch)))      # positions in `batch`
        positions = list(range(len(batch)))   # positions of active trials in the current program
        done, rows = 0, []
        for rung, budget in enumerate(budgets):
            while done < budget:
                carry = programs.advance(params, carry)
                done += programs.chunk
            results = per_env_results(programs, carry, max(positions) + 1)
            rung_rows = {i: rows_of(batch[i], results, p, done, {"rung": rung})
                         for i, p in zip(active, positions)}
            if rung == len(budgets) - 1:
                rows += [r for i in active for r in rung_rows[i]]
                break
            values = self._config_values([r for i in active for r in rung_rows[i]])
            keep_configs = set(strategies.survivors(values, self.settings.eta))
            stopped = [i for i in active if batch[i].config_id not in keep_configs]
            rows += [r for i in stopped for r in rung_rows[i]]
            kept = [(i, p) for i, p in zip(active, positions) if batch[i].config_id in keep_configs]
            programs, params, carry = self.evaluator.gather(programs, params, carry, [p for _, p in kept])
            active = [i for i, _ in kept]
            positions = list(range(len(active)))
        wall = time.perf_counter() - start
        for row in rows:
            row.update(batch_wall_s=wall, wall_s=wall / len(batch), strategy=self.settings.strategy,
                       compile_group=_group_name(batch[0].config))
        return rows

    def _config_values(self, rows: List[dict]) -> Dict[str, float]:
        """Objective per configuration id over the given rows."""
        import pandas as pd
        frame = pd.DataFrame(rows)
        return {cid: self.objective.value(g) for cid, g in frame.groupby("config_id")}

    def _store(self, rows: List[dict], n_trials: int, bar) -> None:
        self.store.append(rows)
        self.evaluated_trials += n_trials
        self.batches += 1
        if bar is not None:
            bar.update(n_trials)
        if self.on_batch is not None:
            self.on_batch(self.batches)

    # -- strategies ----------------------------------------------------------------------------
    def run(self) -> dict:
        from tqdm import tqdm
        wall_start = time.perf_counter()
        stored = self.store.stored_trial_ids()
        if self.settings.strategy == "optuna":
            self._run_optuna(stored)
        else:
            todo = self._partition([t for t in self.trials if t.trial_id not in stored])
            self.skipped_trials = len(self.trials) - len(todo) if self.process_count == 1 else len(stored)
            bar = tqdm(total=len(todo), desc="trials", unit="trial", disable=not self.progress)
            budgets = None
            if self.settings.strategy == "halving":
                run = self.trials[0].config
                budgets = strategies.halving_budgets(run.iterations, min(run.chunk, run.iterations),
                                                     self.settings.eta, self.settings.rungs)
            for batch, size in self._batches(todo):
                self._store(self._evaluate(batch, size, budgets), len(batch), bar)
            bar.close()
        return self._finish(time.perf_counter() - wall_start)

    def _run_optuna(self, stored) -> None:
        from tqdm import tqdm
        search = strategies.OptunaSearch(self.space, self.settings.seed + self.process_index)
        table = self.store.load()
        done_configs = 0
        if len(table):
            for config_id, g in table.groupby("config_id", sort=False):
                overrides = {k: strategies.decode(v) for k, v in json.loads(g["overrides_json"].iloc[0]).items()}
                search.add_completed([overrides], [self.objective.value(g)])
                done_configs += 1
        self.skipped_trials = len(stored)
        target = self.settings.trials
        per_batch = max(1, self.settings.batch_trials // len(self.seeds))
        bar = tqdm(total=max(0, target - done_configs) * len(self.seeds) * len(self.space.cells), desc="trials", unit="trial",
                   disable=not self.progress)
        while done_configs < target:
            configs, handles = search.ask(min(per_batch, target - done_configs))
            trials = make_trials(configs, self.seeds, self.padding, self.space.path, self.space.cells)
            rows = []
            for batch, size in self._batches(trials):
                rows += self._evaluate(batch, per_batch * len(self.seeds))
            self._store(rows, len(trials), bar)
            import pandas as pd
            frame = pd.DataFrame(rows)
            by_config = {cid: self.objective.value(g) for cid, g in frame.groupby("config_id")}
            search.tell(handles, [by_config[t.config_id] for t in trials[::len(self.seeds) * len(self.space.cells)]])
            done_configs += len(configs)
        bar.close()

    # -- the end -------------------------------------------------------------------------------
    def _finish(self, wall_s: float) -> dict:
        table = self.store.load()
        summary = {
            "strategy": self.settings.strategy, "trials_evaluated": self.evaluated_trials,
            "trials_skipped_as_stored": self.skipped_trials, "batches": self.batches,
            "rows": int(len(table)), "programs_compiled": self.evaluator.compiles,
            "compile_groups": len({k[0] for k in self.evaluator.programs}),
            "compile_s": self.evaluator.compile_s, "wall_s": wall_s,
            "trials_per_s": self.evaluated_trials / wall_s if wall_s > 0 else 0.0,
            "devices": self.evaluator.devices,
        }
        if len(table):
            ranking = rank_configs(table, self.objective)
            best = ranking.iloc[0]
            # Rebuilt from the overrides: a row's config_json holds one cell of the configuration.
            best_overrides = {k: strategies.decode(v) for k, v in json.loads(best["overrides_json"]).items()}
            best_config = resolved_config({**self.space.base, **best_overrides}, self.padding, self.space.path)
            with open(os.path.join(self.out_dir, "best_config.json"), "w") as f:
                f.write(best_config.replace(seed=0).to_json())
            summary["best"] = {"config_id": best["config_id"], "objective": float(best["objective"]),
                               "overrides": json.loads(best["overrides_json"])}
            ranking.to_csv(os.path.join(self.out_dir, "ranking.csv"), index=False)
        path = os.path.join(self.out_dir, "sweep.json")
        with open(path) as f:
            data = json.load(f)
        data["summary"] = summary
        with open(path, "w") as f:
            json.dump(data, f, indent=2, default=str)
        return summary


def _group_name(run: RunConfig) -> str:
    from netaif_jax import rollout
    return hashlib.sha256(rollout.static_key(run).encode()).hexdigest()[:8]


def rank_configs(table, objective: Objective):
    """One row per configuration (over its seeds and shapes), best objective first."""
    import pandas as pd
    records = []
    for config_id, g in table.groupby("config_id", sort=False):
        final = g[g["iterations_run"] == g["iterations_run"].max()]
        records.append({
            "config_id": config_id, "objective": objective.value(g), "rows": len(g),
            "seeds": g["seed"].nunique(), "iterations_run": int(g["iterations_run"].max()),
            "final_error_median_deg": float(final["final_error_median_deg"].median()),
            "converged_fraction": float(final["converged_fraction"].mean()),
            "accuracy_pct": float(final["accuracy_pct"].mean()),
            "bytes": int(g["bytes"].iloc[0]), "overrides_json": g["overrides_json"].iloc[0],
        })
    frame = pd.DataFrame(records)
    # Configurations stopped early by halving rank after those that ran the full budget.
    frame["_full"] = frame["iterations_run"] == frame["iterations_run"].max()
    frame = frame.sort_values(["_full", "objective"], ascending=[False, True]).drop(columns="_full")
    return frame.reset_index(drop=True)


def format_ranking(ranking, top: int = 8, swept: Optional[Sequence[str]] = None) -> str:
    """The end-of-sweep table: the best configurations, showing the swept keys only."""
    lines = [f"{'rank':>4} {'config':<10}{'objective':>11}{'median err':>12}{'converged':>11}{'bytes':>7}  swept values"]
    for i, r in ranking.head(top).iterrows():
        overrides = json.loads(r["overrides_json"])
        shown = {k: v for k, v in overrides.items() if swept is None or k in swept}
        lines.append(f"{i + 1:>4} {r['config_id'][:8]:<10}{r['objective']:>11.4f}{r['final_error_median_deg']:>11.3f}°"
                     f"{100 * r['converged_fraction']:>10.1f}%{r['bytes']:>7}  "
                     + ", ".join(f"{k}={v}" for k, v in shown.items()))
    return "\n".join(lines)
