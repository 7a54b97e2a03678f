"""Metrics of a batch of runs, defined once and used by every method and report.

Accuracy follows the paper's formula, 100 * (1 - mean error / target), computed on the
absolute error so a valve overturned past the target cannot score above 100% (the paper's
Table 3 shows values above 100%; ours never can).
"""

from __future__ import annotations

import math
from typing import Dict, NamedTuple, Tuple

import numpy as np

from envs.valve.config import SHAPES

# Why an env that did not converge failed, from its traced state (classify_failures). Order is
# priority: a blown-up env is "nan" whatever else happened, an arm too weak to hold itself
# ("underpowered", from its physics) outranks what it then did, a lost grasp outranks spinning.
# New classes go at the end, so stored codes keep their meaning.
FAILURE_CLASSES = ("converged", "grasp_lost", "spun", "stalled", "still_converging", "nan", "underpowered")
SPUN_DEG = 90.0                   # |error| past this (or the target + 45 deg, if larger): spun away
PROGRESS_WINDOW_FRACTION = 0.1    # "still converging": the error at least halved over the last
STILL_CONVERGING_RATIO = 0.5      # tenth of the budget


def accuracy_pct(errors_deg: np.ndarray, target_deg: float) -> float:
    """100 * (1 - mean |error| / target): the paper's accuracy, on absolute errors."""
    return float(100.0 * (1.0 - np.mean(np.abs(errors_deg)) / target_deg))


def error_summary(errors_deg: np.ndarray) -> Dict[str, float]:
    e = np.abs(np.asarray(errors_deg, dtype=np.float64))
    return {"mean": float(e.mean()), "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)), "max": float(e.max())}


def summarize(final_error_deg: np.ndarray, converged: np.ndarray, iterations_to_convergence: np.ndarray,
              target_deg: float, failed: np.ndarray, failure_class: np.ndarray = None) -> dict:
    """The shared result block: error stats, accuracy, converged fraction, iterations to converge,
    and (given classify_failures' codes) the share of envs in each failure class."""
    converged_iters = iterations_to_convergence[converged]
    out = {
        "envs": int(final_error_deg.shape[0]),
        "final_error_deg": error_summary(final_error_deg),
        "accuracy_pct": accuracy_pct(final_error_deg, target_deg),
        "converged_fraction": float(np.mean(converged)),
        "iterations_to_convergence": {
            "median": float(np.median(converged_iters)) if converged_iters.size else None,
            "p95": float(np.percentile(converged_iters, 95)) if converged_iters.size else None,
        },
        "failed_fraction": float(np.mean(failed)),
    }
    if failure_class is not None:
        out["failure_classes"] = failure_counts(failure_class)
    return out


def by_shape(shape_id: np.ndarray, **arrays) -> Dict[str, dict]:
    """Splits per-env arrays by handle shape: {shape: {name: array}} for shapes present."""
    out = {}
    for index, shape in enumerate(SHAPES):
        keep = shape_id == index
        if keep.any():
            out[shape] = {name: value[keep] for name, value in arrays.items()}
    return out


def summarize_by_shape(result: dict, target_deg: float) -> dict:
    """summarize() over all envs plus a 'per_shape' block, from per-env result arrays.

    `result` needs final_error_deg, converged, iterations_to_convergence, failed, shape_id;
    with failure_class (classify_failures' codes) each block also counts the failure classes.
    """
    keys = ("final_error_deg", "converged", "iterations_to_convergence", "failed")
    if "failure_class" in result:
        keys += ("failure_class",)
    out = summarize(*(result[k] for k in keys[:3]), target_deg, result["failed"], result.get("failure_class"))
    split = by_shape(result["shape_id"], **{k: result[k] for k in keys})
    out["per_shape"] = {shape: summarize(*(v[k] for k in keys[:3]), target_deg, v["failed"], v.get("failure_class"))
                        for shape, v in split.items()}
    return out


def update_last_outside(last_outside, error_deg, iteration, tolerance_deg):
    """Per-env convergence bookkeeping (jax or numpy): the last iteration the error was outside.

    An env has converged at iteration last_outside + 1 if its final error is inside the
    tolerance: it entered the tolerance then and stayed there. Every method uses this.
    """
    import jax.numpy as jnp
    return jnp.where(error_deg > tolerance_deg, iteration, last_outside)


def compiled_flops(compiled) -> float:
    """XLA's FLOP estimate of one call of a compiled program (naive, pre-fusion; a scan's body
    is counted once, whatever its length)."""
    analysis = compiled.cost_analysis()
    if isinstance(analysis, (list, tuple)):
        analysis = analysis[0] if analysis else {}
    return float((analysis or {}).get("flops", 0.0))


class Outcome(NamedTuple):
    """Per-env failure bookkeeping carried through a rollout: a few numbers per env, no trace.
    (A NamedTuple, so it is a JAX pytree while this module imports no JAX for NumPy users.)

    grasp_lost_at: [B] int32, first iteration the grip site was farther than the run's
    grasp_lost_m from the handle while the env was meant to hold it (-1: never).
    max_error_deg: [B] largest |angle error| seen. window_error_deg: [B] |angle error| at the
    start of the progress window (the last PROGRESS_WINDOW_FRACTION of the budget; +inf before).
    window_start: [B] int32, that window's first iteration (progress_window_start of the budget).
    It is data, not a constant, so one compiled chunk program serves every budget.
    """

    grasp_lost_at: "np.ndarray"
    max_error_deg: "np.ndarray"
    window_error_deg: "np.ndarray"
    window_start: "np.ndarray"


def progress_window_start(iterations: int) -> int:
    """The iteration whose error "still converging" compares the final error with."""
    return iterations - max(1, int(round(PROGRESS_WINDOW_FRACTION * iterations)))


def init_outcome(n_envs: int, window_start) -> Outcome:
    """Outcome of [n_envs] fresh envs; window_start: progress_window_start(budget) (int or [])."""
    import jax.numpy as jnp
    return Outcome(grasp_lost_at=jnp.full(n_envs, -1, jnp.int32), max_error_deg=jnp.zeros(n_envs),
                   window_error_deg=jnp.full(n_envs, jnp.inf),
                   window_start=jnp.broadcast_to(jnp.asarray(window_start, jnp.int32), (n_envs,)))


def update_outcome(outcome: Outcome, error_deg, grip_distance_m, holds_grasp, iteration,
                   grasp_lost_m: float) -> Outcome:
    """One iteration's update (jax; any batch shape). iteration: the count after this step."""
    import jax.numpy as jnp
    lost_now = holds_grasp & (grip_distance_m > grasp_lost_m) & (outcome.grasp_lost_at < 0)
    return Outcome(
        grasp_lost_at=jnp.where(lost_now, iteration, outcome.grasp_lost_at).astype(jnp.int32),
        max_error_deg=jnp.maximum(outcome.max_error_deg, error_deg),
        window_error_deg=jnp.where(iteration == outcome.window_start, error_deg, outcome.window_error_deg),
        window_start=outcome.window_start)


def spun_threshold_deg(target_deg):
    """|error| beyond which a valve has spun away: SPUN_DEG, or 45 deg past the start for a
    target larger than 45 deg (a 90 deg target starts 90 deg off)."""
    return np.maximum(SPUN_DEG, np.abs(target_deg) + 45.0)


def classify_failures(final_error_deg, converged, failed, grasp_lost_at, max_error_deg,
                      window_error_deg, target_deg=45.0, underpowered=None) -> np.ndarray:
    """Index into FAILURE_CLASSES per env (numpy [B] arrays in, int8 [B] out).

    nan: the physics blew up or an action was non-finite (the env froze itself);
    underpowered: `underpowered` [B] (bool, optional) is set: the env's arm motors cannot hold
    the arm against its own weight (envs.valve.scene.holding_strength), so no controller could;
    grasp_lost: the grip left the handle (Outcome.grasp_lost_at); spun: |error| passed
    spun_threshold_deg(target_deg) (a scalar or [B]); still_converging: the error at least
    halved over the progress window; stalled: everything else (grasp held, not spun, not
    inside tolerance).
    """
    final = np.abs(np.asarray(final_error_deg, float))
    code = np.full(final.shape, FAILURE_CLASSES.index("stalled"), np.int8)
    window = np.asarray(window_error_deg, float)
    still = np.isfinite(window) & (final <= STILL_CONVERGING_RATIO * window)  # inf: window not reached
    code[still] = FAILURE_CLASSES.index("still_converging")
    code[np.asarray(max_error_deg) > spun_threshold_deg(target_deg)] = FAILURE_CLASSES.index("spun")
    code[np.asarray(grasp_lost_at) >= 0] = FAILURE_CLASSES.index("grasp_lost")
    if underpowered is not None:
        code[np.asarray(underpowered, bool)] = FAILURE_CLASSES.index("underpowered")
    code[np.asarray(failed, bool)] = FAILURE_CLASSES.index("nan")
    code[np.asarray(converged, bool)] = FAILURE_CLASSES.index("converged")
    return code


def converged_interval(converged: int, n: int, z: float = 1.959964) -> Tuple[float, float]:
    """95% Wilson score interval (low, high) of a converged share of `converged` out of `n` envs.

    Wilson rather than the normal approximation: at 1,024 of 1,024 it still gives a lower bound
    (99.63%) instead of the degenerate [100%, 100%]."""
    if n <= 0:
        return math.nan, math.nan
    p = converged / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z * math.sqrt(p * (1 - p) / n + z * z / (4 * n * n)) / (1 + z * z / n)
    return max(0.0, centre - half), min(1.0, centre + half)


def failure_counts(classes: np.ndarray) -> Dict[str, float]:
    """Share of envs in each FAILURE_CLASSES entry (fractions that sum to 1)."""
    classes = np.asarray(classes)
    n = max(classes.size, 1)
    return {name: float(np.sum(classes == i)) / n for i, name in enumerate(FAILURE_CLASSES)}


def format_rows(summary: dict) -> str:
    """The per-shape result table every method prints at the end of a run (a summary's
    `per_shape` blocks: median and p95 error, accuracy, converged share, failure classes)."""
    rows = [("all", summary)] + list(summary.get("per_shape", {}).items())
    failures = [name for name in FAILURE_CLASSES[1:] if "failure_classes" in summary]
    lines = [f"{'shape':<9}{'envs':>6}{'median err':>12}{'p95 err':>10}{'accuracy':>10}"
             f"{'converged':>11}{'iters (median)':>16}" + "".join(f"{name:>17}" for name in failures)]
    for name, s in rows:
        it = s["iterations_to_convergence"]["median"]
        lines.append(f"{name:<9}{s['envs']:>6}{s['final_error_deg']['median']:>11.3f}°"
                     f"{s['final_error_deg']['p95']:>9.3f}°{s['accuracy_pct']:>9.2f}%"
                     f"{100 * s['converged_fraction']:>10.1f}%{('-' if it is None else f'{it:.0f}'):>16}"
                     + "".join(f"{100 * s['failure_classes'][f]:>17.1f}%" for f in failures))
    return "\n".join(lines)


def format_table(summary: dict) -> str:
    """format_rows plus the network's size and the run's speed (a NetAIF run's summary)."""
    net = summary["network"]
    # A frozen trained start's release (init.release_distance_m): how many envs let go.
    released = (f"\nlet go of the valve (out of reach): {summary['released_envs']} of {summary['config']['envs']} envs"
                if "released_envs" in summary and "config" in summary else "")
    return format_rows(summary) + released + (
        f"\nnetwork: {net['nodes']} nodes, {net['connections']} connections, {net['bytes']} bytes; "
        f"wall {summary['wall_s']:.1f} s (+{summary['compile_s']:.1f} s compile), "
        f"{summary['env_steps_per_s']:.0f} env steps/s on {summary['device']}")
