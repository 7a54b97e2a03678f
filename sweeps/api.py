"""`sweeps.sweep(...)`: a vectorized NetAIF sweep from a script; `netaif sweep` calls the same.

    from sweeps import sweep
    result = sweep({"base": {"envs": 3, "iterations": 200}, "seeds": 2,
                    "network.threshold": {"loguniform": [0.1, 4.0]}},
                   out="runs/s", strategy="random", trials=8)
    result.ranking.head()          # one row per configuration, best first
    result.best_config             # a RunConfig, for netaif_jax.run(result.best_config)
"""

from __future__ import annotations

import dataclasses
import json
import os
from typing import Any, Dict, Mapping, Optional, Union


@dataclasses.dataclass
class SweepResult:
    summary: Dict[str, Any]
    table: Any            # pandas DataFrame: one row per trial and shape (OUT/results.parquet)
    ranking: Any          # pandas DataFrame: one row per configuration, best first
    best_config: Any      # RunConfig of the best configuration (None if nothing finished)
    out: str


def sweep(space: Union[str, Mapping[str, Any]], *, out: str, strategy: str = "grid", trials: int = 0,
          batch_trials: int = 64, seed: int = 0, eta: int = 3, rungs: int = 3, devices: int = 0,
          metric: Optional[str] = None, iterations_weight: Optional[float] = None,
          bytes_weight: Optional[float] = None, resume: bool = False, progress: bool = True,
          backend: Optional[str] = None) -> SweepResult:
    """Runs (or, with resume, continues) a sweep; every trial is validated before compiling.

    space: a YAML/JSON file or the same mapping (sweeps/space.py's format; a mapping is
    written to OUT/space.json, so resume works alike). metric / iterations_weight /
    bytes_weight override the space's objective. backend: the physics for every trial
    ("mujoco", "mjx", "auto"; default: the space's base, else auto), stored resolved per row.
    """
    from sweeps import runner, space as space_lib
    if backend is not None:  # before anything is written
        from envs.config_util import check_choice
        from envs.valve.config import BACKENDS
        check_choice("backend", backend, BACKENDS)
    if isinstance(space, Mapping):
        space_lib.parse(space, "<space>")   # a bad mapping fails here, before anything is written
        os.makedirs(out, exist_ok=True)
        path = os.path.join(out, "space.json")
        with open(path, "w") as f:
            json.dump(space, f, indent=1, sort_keys=True)
    else:
        path = space
    parsed = space_lib.load(path)
    if backend is not None:
        import dataclasses
        parsed = dataclasses.replace(parsed, base={**parsed.base, "env.backend": backend})
    settings = runner.SweepSettings(space_path=path, strategy=strategy, trials=trials, batch_trials=batch_trials,
                                    seed=seed, eta=eta, rungs=rungs, devices=devices)
    overrides = {k: v for k, v in (("metric", metric), ("iterations_weight", iterations_weight),
                                   ("bytes_weight", bytes_weight)) if v is not None}
    objective = runner.objective_of(parsed, overrides)
    from netaif_jax import runtime
    runtime.configure()
    runner_ = runner.Sweep(parsed, settings, out, objective=objective, resume=resume, progress=progress)
    summary = runner_.run()
    table = runner_.store.load()
    ranking = runner.rank_configs(table, objective) if len(table) else table
    best = None
    best_path = os.path.join(out, "best_config.json")
    if os.path.exists(best_path):
        from netaif_jax.config import RunConfig
        with open(best_path) as f:
            best = RunConfig.from_dict(json.load(f))
    return SweepResult(summary, table, ranking, best, out)
