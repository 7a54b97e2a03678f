"""How a sweep picks configurations: grid, random, Optuna (TPE, batched ask/tell), halving.

A strategy only proposes override dicts ({dotted key: value}) and learns from objective
values; evaluation (batched, vectorized) is the runner's job, so strategies are testable on
toy objectives without any simulation.
"""

from __future__ import annotations

import json
import math
from typing import Any, Dict, List, Sequence, Tuple

from sweeps import space as space_lib

STRATEGIES = ("grid", "random", "optuna", "halving")


def candidate_configs(space: space_lib.Space, strategy: str, n_trials: int, seed: int) -> List[Dict[str, Any]]:
    """The fixed configuration list of grid / random / halving (halving draws randomly when the
    space has distributions, else takes the grid)."""
    if strategy == "grid" or (strategy == "halving" and not space.sampled):
        return space_lib.grid_trials(space)
    return space_lib.random_trials(space, n_trials, seed)


# ----- Optuna -------------------------------------------------------------------------------
def encode(value):
    """Optuna categoricals hold only None/bool/int/float/str: lists travel as JSON text."""
    return json.dumps(list(value)) if isinstance(value, (list, tuple)) else value


def decode(value):
    if isinstance(value, str) and value.startswith("["):
        return tuple(json.loads(value))
    return value


def _distributions(space: space_lib.Space):
    import optuna.distributions as d
    out = {}
    for p in space.parameters:
        if p.kind in ("grid", "choice"):
            out[p.key] = d.CategoricalDistribution([encode(v) for v in p.values])
        elif p.kind == "uniform":
            out[p.key] = d.FloatDistribution(float(p.values[0]), float(p.values[1]))
        elif p.kind == "loguniform":
            out[p.key] = d.FloatDistribution(float(p.values[0]), float(p.values[1]), log=True)
        else:
            out[p.key] = d.IntDistribution(int(p.values[0]), int(p.values[1]))
    return out


class OptunaSearch:
    """TPE through Optuna's ask/tell: ask a whole batch, evaluate it at once, tell it back.

    Objectives are minimized. `seed` makes the proposals reproducible; `add_completed`
    re-tells configurations already evaluated (a resumed sweep keeps what it learnt).
    """

    def __init__(self, space: space_lib.Space, seed: int, n_startup_trials: int = 10):
        import optuna
        optuna.logging.set_verbosity(optuna.logging.WARNING)
        self.space = space
        self.distributions = _distributions(space)
        sampler = optuna.samplers.TPESampler(seed=seed, n_startup_trials=n_startup_trials,
                                             multivariate=True, constant_liar=True)
        self.study = optuna.create_study(direction="minimize", sampler=sampler)

    def ask(self, n: int) -> Tuple[List[Dict[str, Any]], list]:
        """n override dicts (space.base included) and their Optuna trial handles."""
        trials = [self.study.ask(self.distributions) for _ in range(n)]
        configs = [{**self.space.base, **{k: decode(v) for k, v in t.params.items()}} for t in trials]
        return configs, trials

    def tell(self, trials: Sequence, values: Sequence[float]) -> None:
        for trial, value in zip(trials, values):
            self.study.tell(trial, float(value) if math.isfinite(value) else float("inf"))

    def add_completed(self, configs: Sequence[Dict[str, Any]], values: Sequence[float]) -> None:
        import optuna
        for config, value in zip(configs, values):
            params = {k: encode(config[k]) for k in self.distributions}
            self.study.add_trial(optuna.trial.create_trial(
                params=params, distributions=self.distributions,
                value=float(value) if math.isfinite(value) else float("inf")))

    @property
    def best_value(self) -> float:
        return self.study.best_value


# ----- successive halving -------------------------------------------------------------------
def halving_budgets(iterations: int, chunk: int, eta: int, rungs: int) -> List[int]:
    """Iteration budgets of the rungs: iterations / eta^(rungs-1), ..., iterations, each a
    positive multiple of the chunk (the compiled step)."""
    budgets = []
    for k in range(rungs - 1, -1, -1):
        b = max(chunk, int(iterations / eta ** k) // chunk * chunk)
        if not budgets or b > budgets[-1]:
            budgets.append(b)
    budgets[-1] = iterations
    return budgets


def survivors(values: Dict[str, float], eta: int) -> List[str]:
    """The best ceil(n / eta) keys by value (lower is better; ties broken by key)."""
    keep = max(1, math.ceil(len(values) / eta))
    ranked = sorted(values, key=lambda k: (values[k] if math.isfinite(values[k]) else math.inf, k))
    return ranked[:keep]
