"""A sweep's objective: which metric of a configuration's rows is minimized, and its penalties.

Its own module because both the space file's parser (sweeps/space.py, which checks an
`objective:` block) and the runner (which ranks by it) use it; neither imports the other's
user.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Optional

import numpy as np

from envs.config_util import ConfigError, check_choice

METRIC_COLUMNS = ("final_error_mean_deg", "final_error_median_deg", "final_error_p95_deg",
                  "final_error_max_deg", "accuracy_pct", "converged_fraction",
                  "iterations_to_convergence_median", "iterations_charged_mean", "failed_fraction",
                  "resets_total_mean")
# Metrics of a configuration's pooled envs rather than a median over its rows:
# reliability = -(converged share of all its envs) + RELIABILITY_P95_WEIGHT * min(p95 error, 360 deg),
# so the converged share decides and the p95 error (exact with one env per row, else the p95
# of the rows' p95s) breaks ties: 1e-5 * 360 stays below one env in 256.
POOLED_METRICS = ("reliability",)
RELIABILITY_P95_WEIGHT = 1e-5


@dataclasses.dataclass(frozen=True)
class Objective:
    """Lower is better: median over a configuration's rows (seeds x shapes) of `metric` (or, for
    "reliability", POOLED_METRICS' pooled value),
    + iterations_weight x (mean iterations charged / budget; non-converged envs are charged
    the whole budget) + bytes_weight x (network bytes / 1024)."""

    metric: str = "final_error_median_deg"
    iterations_weight: float = 0.0
    bytes_weight: float = 0.0

    def __post_init__(self):
        check_choice("objective.metric", self.metric, METRIC_COLUMNS + POOLED_METRICS)
        for name in ("iterations_weight", "bytes_weight"):
            value = getattr(self, name)
            if not isinstance(value, (int, float)) or isinstance(value, bool) or value < 0:
                raise ConfigError(f"objective.{name}: got {value!r}; allowed: a number >= 0")

    def value(self, rows) -> float:
        """rows: a DataFrame of one configuration's rows."""
        if self.metric == "reliability":
            envs = rows["envs"].to_numpy(dtype=float)
            converged = float(np.sum(envs * rows["converged_fraction"].to_numpy(dtype=float)) / np.sum(envs))
            p95 = float(np.percentile(rows["final_error_p95_deg"].to_numpy(dtype=float), 95))
            value = -converged + RELIABILITY_P95_WEIGHT * min(p95 if np.isfinite(p95) else 360.0, 360.0)
        else:
            metric = rows[self.metric].to_numpy(dtype=float)
            sign = -1.0 if self.metric in ("accuracy_pct", "converged_fraction") else 1.0
            value = sign * float(np.nanmedian(metric)) if np.isfinite(metric).any() else math.inf
        budget = rows["iterations_run"].to_numpy(dtype=float)
        value += self.iterations_weight * float(np.mean(rows["iterations_charged_mean"] / budget))
        value += self.bytes_weight * float(rows["bytes"].iloc[0]) / 1024.0
        return value


def objective_of(space, overrides: Optional[dict] = None) -> Objective:
    """The Objective of a parsed Space (its `objective:` mapping), with `overrides` on top."""
    return Objective(**{**dict(space.objective), **(overrides or {})})
