"""Metrics of a batch of runs, defined once and used by every method and report.

Accuracy follows the paper's formula, 100 * (1 - mean error / target), computed on the
absolute error so a valve overturned past the target cannot score above 100% (the paper's
Table 3 shows values above 100%; ours never can).
"""

from __future__ import annotations

from typing import Dict

import numpy as np

from envs.valve.config import SHAPES


def accuracy_pct(errors_deg: np.ndarray, target_deg: float) -> float:
    """100 * (1 - mean |error| / target): the paper's accuracy, on absolute errors."""
    return float(100.0 * (1.0 - np.mean(np.abs(errors_deg)) / target_deg))


def error_summary(errors_deg: np.ndarray) -> Dict[str, float]:
    e = np.abs(np.asarray(errors_deg, dtype=np.float64))
    return {"mean": float(e.mean()), "median": float(np.median(e)),
            "p95": float(np.percentile(e, 95)), "max": float(e.max())}


def summarize(final_error_deg: np.ndarray, converged: np.ndarray, iterations_to_convergence: np.ndarray,
              target_deg: float, failed: np.ndarray) -> dict:
    """The shared result block: error stats, accuracy, converged fraction, iterations to converge."""
    converged_iters = iterations_to_convergence[converged]
    return {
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

    `result` needs final_error_deg, converged, iterations_to_convergence, failed, shape_id.
    """
    keys = ("final_error_deg", "converged", "iterations_to_convergence", "failed")
    out = summarize(*(result[k] for k in keys[:3]), target_deg, result["failed"])
    split = by_shape(result["shape_id"], **{k: result[k] for k in keys})
    out["per_shape"] = {shape: summarize(*(v[k] for k in keys[:3]), target_deg, v["failed"])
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
