"""NetAIF's reliability on the paper's grid: converged share, errors and failure classes per cell.

    python scripts/reliability.py --config CONFIG.json --seeds 1024 --out DIR [--label NAME]
        [--cells default A:0.75 B:0.75 C:0.75] [--targets 45:clockwise 10:counterclockwise ...]

One stage per (target, direction): the cells (randomization case and deviation) of a stage
are data in one compiled program (reproduce.NetaifGrid), `--seeds` envs per shape and cell.
Evaluation seeds start at `--first-seed` (default 0), apart from any sweep's (sweeps use
`first_seed` in their space). Each finished stage is written to DIR/LABEL__TARGET_DIRECTION.json
at once, and an interrupted run re-started with the same command skips finished stages.
Prints one row per cell and shape; DIR/summary.md collects every stage of every label.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), ".."))

from netaif_jax import runtime  # noqa: E402


def parse_cells(items):
    from netaif_jax.reproduce import Cell
    cells = []
    for item in items:
        case, _, deviation = item.partition(":")
        deviation = float(deviation or 0.0)
        cells.append(Cell("fig6", case, case=case, deviation=deviation if case != "default" else 0.0))
    return cells


def stage_rows(result, rows, target_deg):
    """Per (cell, shape) summaries with failure classes, from per-env results."""
    from envs.valve.config import SHAPES
    from netaif_jax import metrics
    out = []
    keys = {}
    for i, (cell, shape_id) in enumerate(rows):
        keys.setdefault((cell.case, cell.deviation, shape_id), []).append(i)
    for (case, deviation, shape_id), index in keys.items():
        index = np.asarray(index)
        s = metrics.summarize(result["final_error_deg"][index], result["converged"][index],
                              result["iterations_to_convergence"][index], target_deg, result["failed"][index],
                              result["failure_class"][index])
        lost = result["grasp_lost_at"][index]
        out.append({"case": case, "deviation": deviation, "shape": SHAPES[shape_id], "envs": s["envs"],
                    "converged_fraction": s["converged_fraction"],
                    "mean_error_deg": s["final_error_deg"]["mean"], "median_error_deg": s["final_error_deg"]["median"],
                    "p95_error_deg": s["final_error_deg"]["p95"], "accuracy_pct": s["accuracy_pct"],
                    "iterations_median": s["iterations_to_convergence"]["median"],
                    "failure_classes": s["failure_classes"],
                    "grasp_lost_at_median": float(np.median(lost[lost >= 0])) if (lost >= 0).any() else None})
    return out


def markdown(stages) -> str:
    lines = ["| config | target | case | shape | envs | converged | mean err | p95 err | accuracy | iters (median) "
             "| grasp lost | spun | stalled | still conv. | nan |",
             "| --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for stage in stages:
        for r in stage["rows"]:
            f = r["failure_classes"]
            case = r["case"] if r["case"] == "default" else f"{r['case']} {r['deviation']:g}"
            it = "-" if r["iterations_median"] is None else f"{r['iterations_median']:.0f}"
            lines.append(
                f"| {stage['label']} | {stage['target_deg']:g}° {stage['direction']} | {case} | {r['shape']} | {r['envs']} "
                f"| {100 * r['converged_fraction']:.1f}% | {r['mean_error_deg']:.3f}° | {r['p95_error_deg']:.3f}° "
                f"| {r['accuracy_pct']:.2f}% | {it} | {100 * f['grasp_lost']:.1f}% | {100 * f['spun']:.1f}% "
                f"| {100 * f['stalled']:.1f}% | {100 * f['still_converging']:.1f}% | {100 * f['nan']:.1f}% |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=None, help="RunConfig JSON (default: RunConfig(), the library defaults)")
    parser.add_argument("--label", default=None, help="name of this configuration in the tables (default: file stem)")
    parser.add_argument("--seeds", type=int, default=1024, help="envs per shape and cell")
    parser.add_argument("--first-seed", dest="first_seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--cells", nargs="+", default=["default", "A:0.75", "B:0.75", "C:0.75"])
    parser.add_argument("--targets", nargs="+", default=["45:clockwise"], help="TARGET_DEG:DIRECTION per stage")
    parser.add_argument("--batch-envs", dest="batch_envs", type=int, default=0, help="0: the whole stage in one batch")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    runtime.configure()
    import jax
    from envs.valve.config import SHAPES
    from netaif_jax import reproduce
    from netaif_jax.config import RunConfig

    base = RunConfig.from_json(open(args.config).read()) if args.config else RunConfig()
    label = args.label or (os.path.splitext(os.path.basename(args.config))[0] if args.config else "defaults")
    cells = parse_cells(args.cells)
    os.makedirs(args.out, exist_ok=True)
    rows = reproduce.layout(cells, lambda cell: SHAPES, args.seeds)
    batch = args.batch_envs or len(rows)
    deviations = tuple(sorted({0.0, 0.75} | {c.deviation for c in cells}))
    cfg = reproduce.preset("full", seeds=args.seeds, iterations=args.iterations, deviations=deviations,
                           seed=args.first_seed, chunk=500, trace_every=0)
    for target in args.targets:
        target_deg, _, direction = target.partition(":")
        direction = direction or "clockwise"
        path = os.path.join(args.out, f"{label}__{float(target_deg):g}_{direction}.json")
        if os.path.exists(path):
            print(f"{path}: done already, skipped", flush=True)
            continue
        run = base.replace(**{"env.target_deg": float(target_deg), "env.direction": direction})
        start = time.perf_counter()
        grid = reproduce.NetaifGrid(cfg, run, batch, log=lambda m: print(m, file=sys.stderr, flush=True))
        parts = [grid.evaluate(rows[i:i + batch], k, f"{label} {target}") for k, i in enumerate(range(0, len(rows), batch))]
        result = {k: np.concatenate([p[k] for p in parts]) for k in
                  ("final_error_deg", "converged", "iterations_to_convergence", "failed", "failure_class",
                   "grasp_lost_at")}
        stage = {"label": label, "target_deg": float(target_deg), "direction": direction, "seeds": args.seeds,
                 "first_seed": args.first_seed, "iterations": args.iterations,
                 "rows": stage_rows(result, rows, float(target_deg)),
                 "compile_s": grid.compile_s, "run_s": grid.run_s, "wall_s": time.perf_counter() - start,
                 "device": jax.devices()[0].device_kind, "jax_version": jax.__version__,
                 "config": run.to_dict()}
        with open(path + ".tmp", "w") as f:
            json.dump(stage, f, indent=1)
        os.replace(path + ".tmp", path)
        print(markdown([stage]), flush=True)
        print(f"{label} {target}: {stage['wall_s']:.0f} s wall ({grid.compile_s:.0f} s compile)", flush=True)
    stages = []
    for name in sorted(os.listdir(args.out)):
        if name.endswith(".json") and "__" in name:
            with open(os.path.join(args.out, name)) as f:
                stages.append(json.load(f))
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write(markdown(stages))
    return 0


if __name__ == "__main__":
    sys.exit(main())
