"""A plant change mid-episode (Experiment 3's adaptation test): converge, then change the plant.

A homeostat exists to adapt when its plant changes. This runs a batch for `before` iterations
on the run's own physics and target, then switches every env to another randomization case
and deviation (motor torque, valve properties, friction: envs/valve/randomization.py) and/or
another target, and runs `after` more iterations from the same state: the arm, the valve, the
network and its clocks carry on. It reports, per protocol, whether the networks converge
again and how many weights they redraw after the change.

The change is data the chunk program already reads: the per-env models are rebuilt each chunk
from the carry's model keys and the env's case (rollout.Experiment.advance), and the target is
info["target_angle_rad"]; so the second half is an ordinary continuation (run_chunks' start).
"""

from __future__ import annotations

import dataclasses
from typing import Optional

import numpy as np

from envs.config_util import check_positive_int, fail
from envs.valve.config import CASES, SHAPES, ValveConfig
from netaif_jax.config import RunConfig


@dataclasses.dataclass(frozen=True)
class PlantChange:
    """What changes at iteration `before`: the randomization case and deviation (case "default":
    no physics change) and the target (0: unchanged; else degrees in `direction`)."""

    before: int = 1000
    after: int = 1000
    case: str = "B"
    deviation: float = 0.75
    target_deg: float = 0.0
    direction: str = "clockwise"

    def __post_init__(self):
        check_positive_int("before", self.before)
        check_positive_int("after", self.after)
        if self.case not in CASES:
            fail("case", self.case, f"allowed values are {', '.join(CASES)}")
        ValveConfig(case=self.case, deviation=self.deviation, target_deg=self.target_deg or 45.0,
                    direction=self.direction)   # the same checks as the env's

    def label(self) -> str:
        parts = [] if self.case == "default" else [f"case {self.case} {self.deviation:g}"]
        if self.target_deg:
            parts.append(f"target {self.target_deg:g} deg {self.direction}")
        return ", ".join(parts) or "no change"


def run(base: RunConfig, change: PlantChange, progress: bool = False) -> dict:
    """Runs base (its init: random or trained networks) through the change. Returns numpy
    per-env results after each half: final |error| deg [B], converged [B], redraws [B]
    (before / after), the shape of each env, and the second half's iterations to converge."""
    import jax
    import jax.numpy as jnp
    from netaif_jax import rollout, trained
    first_run = base.replace(iterations=change.before, chunk=_chunk(change.before, base.chunk))
    first = rollout.Experiment(first_run)
    prepare = None
    if first.run.init.path:
        prepare = trained.loader(first.run)[1](first.params_in_axes)

    key = jax.random.PRNGKey(base.seed)
    before = rollout.run_chunks(first, key, prepare=prepare)
    env_changes = {}
    if change.case != "default":
        env_changes.update({"env.case": change.case, "env.deviation": change.deviation})
    second_run = first.run.replace(iterations=change.before + change.after,
                                   chunk=_chunk(change.after, _chunk(change.before, base.chunk)), **env_changes)
    second = rollout.Experiment(second_run)
    carry = before["carry"]
    if change.target_deg:
        target = ValveConfig(target_deg=change.target_deg, direction=change.direction).target_angle_rad
        info = dict(carry.env_state.info)
        info["target_angle_rad"] = jnp.full_like(info["target_angle_rad"], target)
        carry = carry.replace(env_state=carry.env_state.replace(info=info))
        # The convergence clock restarts at the change: the new goal is a new episode's.
    carry = carry.replace(last_outside=jnp.full_like(carry.last_outside, change.before))
    after = rollout.run_chunks(second, key, start=(before["params"], carry, change.before))
    resets_before = np.asarray(before["resets_total"])
    return {
        "change": dataclasses.asdict(change), "label": change.label(), "config": second.run.to_dict(),
        "shape": [SHAPES[i] for i in after["shape_id"]],
        "before": {"final_error_deg": before["final_error_deg"], "converged": before["converged"],
                   "redraws": resets_before},
        "after": {"final_error_deg": after["final_error_deg"], "converged": after["converged"],
                  "redraws": np.asarray(after["resets_total"]) - resets_before,
                  "iterations_to_convergence": np.where(after["converged"],
                                                        after["iterations_to_convergence"] - change.before, -1),
                  "failure_class": after["failure_class"]},
        "wall_s": before["wall_s"] + after["wall_s"],
    }


def _chunk(iterations: int, chunk: int) -> int:
    import math
    return math.gcd(iterations, chunk)


def summary_rows(label: str, result: dict, target_deg: Optional[float] = None) -> list:
    """One row per shape (and all): converged share and mean error before and after, redraws after."""
    from netaif_jax import metrics
    shapes = np.asarray(result["shape"])
    rows = []
    for shape in ("all",) + SHAPES:
        mask = np.ones(shapes.size, bool) if shape == "all" else shapes == shape
        if not mask.any():
            continue
        b, a = result["before"], result["after"]
        converged = int(a["converged"][mask].sum())
        low, high = metrics.converged_interval(converged, int(mask.sum()))
        rows.append({"protocol": label, "change": result["label"], "shape": shape, "envs": int(mask.sum()),
                     "converged_before": float(b["converged"][mask].mean()),
                     "converged_after": converged / mask.sum(), "converged_after_ci95": [low, high],
                     "mean_error_after_deg": float(np.abs(a["final_error_deg"][mask]).mean()),
                     "redraws_after_median": float(np.median(a["redraws"][mask])),
                     "reconverge_iterations_median": (float(np.median(a["iterations_to_convergence"][mask & a["converged"]]))
                                                      if (mask & a["converged"]).any() else None)})
    return rows
