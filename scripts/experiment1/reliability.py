"""NetAIF's reliability on the paper's grid: converged share, errors and failure classes per cell.

    python scripts/experiment1/reliability.py --config CONFIG.json --out DIR [--label NAME] [--method pd] \
        --stage table4=default,A:0.75,B:0.75,C:0.75:1024 --stage targets=default@10ccw,default@90cw:512 \
        --stage paper=location_circle=0.05,orientation_noise_C=20:32

A cell is CASE[:DEVIATION][@TARGET{cw|ccw}] (the target defaults to the config's), or a
disturbance row of Tables 5-6, TEST=VALUE in the test's unit (m, deg, m/s, deg/s; TEST one of
experiments.protocol.TESTS: location_circle, orientation_circle, location_walk,
orientation_walk, location_noise_A/B/C, orientation_noise_A/B/C; the letter is the filter
case). Every cell of every stage is data (case, deviation, target, direction, disturbance,
filter) in one compiled program (reproduce.NetaifGrid; with --method pd the shared harness
runs the PD controller on NetAIF's control-law error instead); a stage gives each shape of
each of its cells SEEDS envs (after the last colon). Evaluation seeds come from `--first-seed` (default 0), apart from any sweep's
(sweeps set `first_seed` in their space). Each finished stage is written to
DIR/LABEL__STAGE.json at once; re-running the same command skips finished stages. Prints one
row per cell and shape; DIR/summary.md collects every stage of every label.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

from netaif_jax import runtime  # noqa: E402


def parse_cell(text: str):
    """CASE[:DEVIATION][@TARGET{cw|ccw}] or TEST=VALUE -> reproduce.Cell."""
    from envs.config_util import check_choice, fail
    from experiments.reproduce import TESTS, Cell
    if "=" in text:
        test, _, value = text.partition("=")
        check_choice("stage cell test", test, tuple(TESTS))
        try:
            value = float(value)
        except ValueError:
            fail(f"stage cell {text!r}", value, "must be a number in the test's unit")
        _, _, table, filter_case = TESTS[test]
        return Cell(table, test, value=value, filter_case=filter_case)
    body, _, target = text.partition("@")
    case, _, deviation = body.partition(":")
    deviation = float(deviation or 0.0) if case != "default" else 0.0
    if not target:
        return Cell("fig6", case, case=case, deviation=deviation)
    direction = "counterclockwise" if target.endswith("ccw") else "clockwise"
    degrees = float(target.removesuffix("ccw").removesuffix("cw"))
    return Cell("fig6", case, case=case, deviation=deviation, target_deg=degrees, direction=direction)


def parse_stage(text: str):
    """NAME=CELL,CELL,...:SEEDS -> (name, [Cell], seeds)."""
    name, _, body = text.partition("=")
    cells, _, seeds = body.rpartition(":")
    return name, [parse_cell(c) for c in cells.split(",")], int(seeds)


def stage_rows(result, rows, default_target_deg, default_direction):
    """Per (cell, shape) summaries with failure classes, from per-env results."""
    from envs.valve.config import SHAPES
    from netaif_jax import metrics
    out = []
    keys = {}
    for i, (cell, shape_id) in enumerate(rows):
        target = (cell.target_deg, cell.direction) if cell.target_deg > 0 else (default_target_deg, default_direction)
        test = (cell.test, cell.value) if cell.experiment != "fig6" else ("", 0.0)
        keys.setdefault((cell.case, cell.deviation) + target + test + (shape_id,), []).append(i)
    for (case, deviation, target_deg, direction, test, value, shape_id), index in keys.items():
        index = np.asarray(index)
        s = metrics.summarize(result["final_error_deg"][index], result["converged"][index],
                              result["iterations_to_convergence"][index], target_deg, result["failed"][index],
                              result["failure_class"][index])
        lost = result["grasp_lost_at"][index]
        converged = int(np.sum(result["converged"][index]))
        low, high = metrics.converged_interval(converged, len(index))
        errors = np.abs(np.asarray(result["final_error_deg"][index], np.float64))
        # Envs that ran the same episode (a frozen network on a deterministic row: a circle
        # without noise, the default physics) count once: the row's n of distinct episodes.
        outcome = np.stack([np.asarray(result[k][index], np.float64) for k in
                            ("final_error_deg", "iterations_to_convergence", "grasp_lost_at")], axis=1)
        distinct = int(np.unique(outcome, axis=0).shape[0])
        out.append({"case": case, "deviation": deviation, "target_deg": target_deg, "direction": direction,
                    "test": test, "test_value": value, "shape": SHAPES[shape_id], "envs": s["envs"],
                    "distinct_episodes": distinct,
                    # so that blocks of one stage (tables.py --pool-blocks) can count their union
                    "distinct_final_errors_deg": sorted({float(e) for e in result["final_error_deg"][index]}),
                    "converged_fraction": s["converged_fraction"],
                    "converged_ci95": [low, high],
                    "error_sd_deg": float(errors.std(ddof=1)) if errors.size > 1 else None,
                    "mean_error_deg": s["final_error_deg"]["mean"], "median_error_deg": s["final_error_deg"]["median"],
                    "p95_error_deg": s["final_error_deg"]["p95"], "accuracy_pct": s["accuracy_pct"],
                    "iterations_median": s["iterations_to_convergence"]["median"],
                    "failure_classes": s["failure_classes"],
                    "grasp_lost_at_median": float(np.median(lost[lost >= 0])) if (lost >= 0).any() else None,
                    # weights redrawn per env (NetAIF): a frozen network's are 0
                    "redraws_median": (float(np.median(result["resets_total"][index])) if "resets_total" in result
                                       else None),
                    # a frozen start that may let go (init.release_distance_m): the share that did
                    "released_fraction": (float(np.mean(result["released_at"][index] >= 0)) if "released_at" in result
                                          else None)})
    return out


def pooled_markdown(stages) -> str:
    """One row per configuration and cell, pooled over shapes: envs, accuracy (the paper's formula
    over the cell's envs, Tables 5-6's criterion), converged share, the converged share of the envs
    whose arm can hold itself up (leaving out the "underpowered" class, a physical limit:
    envs.valve.scene.holding_strength) and the largest failure class."""
    lines = ["| config | stage | cell | envs | accuracy | converged | converged, arm able to hold itself | largest failure |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | --- |"]
    for stage in stages:
        cells = {}
        several_targets = len({(r["target_deg"], r["direction"]) for r in stage["rows"]}) > 1
        for r in stage["rows"]:
            name = f"{r['test']} {r['test_value']:g}" if r.get("test") else (
                r["case"] if r["case"] == "default" else f"{r['case']} {r['deviation']:g}")
            if several_targets:
                name += f" @{r['target_deg']:g} {r['direction']}"
            cells.setdefault(name, []).append(r)
        for name, rows in cells.items():
            n = sum(r["envs"] for r in rows)
            accuracy = sum(r["accuracy_pct"] * r["envs"] for r in rows) / n
            converged = sum(r["converged_fraction"] * r["envs"] for r in rows) / n
            failures = {k: sum(r["failure_classes"].get(k, 0.0) * r["envs"] for r in rows) / n
                        for k in rows[0]["failure_classes"] if k != "converged"}
            capable = 1.0 - failures.get("underpowered", 0.0)
            worst = max(failures, key=failures.get)
            lines.append(f"| {stage['label']} | {stage['stage']} | {name} | {n} | {accuracy:.1f}% | {100 * converged:.1f}% "
                         f"| {100 * converged / max(capable, 1e-12):.1f}% | {worst} {100 * failures[worst]:.0f}% |")
    return "\n".join(lines) + "\n"


def markdown(stages) -> str:
    lines = ["| config | backend | target | case | shape | envs | converged [95% CI] | mean err | p95 err | accuracy | iters (median) "
             "| grasp lost | spun | stalled | still conv. | nan | underpowered |",
             "| --- | --- | --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for stage in stages:
        for r in stage["rows"]:
            f = r["failure_classes"]
            if "converged_ci95" not in r:  # stage files written before the interval was recorded
                from netaif_jax.metrics import converged_interval
                r["converged_ci95"] = converged_interval(round(r["converged_fraction"] * r["envs"]), r["envs"])
            low, high = r["converged_ci95"]
            case = r["case"] if r["case"] == "default" else f"{r['case']} {r['deviation']:g}"
            if r.get("test"):
                case = f"{r['test']} {r['test_value']:g}"
            it = "-" if r["iterations_median"] is None else f"{r['iterations_median']:.0f}"
            lines.append(
                f"| {stage['label']} | {stage.get('backend', 'mjx')} | {r['target_deg']:g}° {r['direction']} | {case} | {r['shape']} | {r['envs']} "
                f"| {100 * r['converged_fraction']:.1f}% [{100 * low:.1f}, {100 * high:.1f}] | {r['mean_error_deg']:.3f}° | {r['p95_error_deg']:.3f}° "
                f"| {r['accuracy_pct']:.2f}% | {it} | {100 * f['grasp_lost']:.1f}% | {100 * f['spun']:.1f}% "
                f"| {100 * f['stalled']:.1f}% | {100 * f['still_converging']:.1f}% | {100 * f['nan']:.1f}% "
                # stage files written before the class existed have no "underpowered"
                f"| {100 * f.get('underpowered', 0.0):.1f}% |")
    return "\n".join(lines) + "\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--config", default=None, help="RunConfig JSON (default: RunConfig(), the library defaults)")
    parser.add_argument("--label", default=None, help="name of this configuration in the tables (default: file stem)")
    parser.add_argument("--stage", action="append", required=True,
                        help="NAME=CELL,CELL,...:SEEDS (see above); repeat for more stages")
    parser.add_argument("--first-seed", dest="first_seed", type=int, default=0)
    parser.add_argument("--iterations", type=int, default=2000)
    parser.add_argument("--batch-envs", dest="batch_envs", type=int, default=0,
                        help="envs per compiled batch (0: the largest stage in one batch)")
    parser.add_argument("--set", action="append", metavar="KEY=VALUE",
                        help="override a field of the config, e.g. --set env.scene.physics_preset=legacy-10-iterations")
    parser.add_argument("--method", default="netaif", choices=("netaif", "pd", "rl"),
                        help="netaif (the config's network), pd (the PD baseline on the config's control law) "
                             "or rl (a trained brax policy: --run-dir)")
    parser.add_argument("--run-dir", dest="run_dir", default=None,
                        help="with --method rl: a `netaif baseline ... --out DIR` folder (its policy checkpoint)")
    parser.add_argument("--backend", default=None,
                        help="physics: mujoco (native, the CPU default), mjx or auto; recorded in every stage file")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    stages = [parse_stage(s) for s in args.stage]  # bad cells fail here, before any compile
    if (args.method == "rl") != (args.run_dir is not None):
        parser.error("--run-dir goes with --method rl (and --method rl needs it)")
    runtime.configure()
    import jax
    from envs.valve.config import SHAPES
    from experiments import reproduce
    from netaif_jax.config import RunConfig

    from envs.config_util import parse_value as _parse_value
    base = RunConfig.from_json(open(args.config).read()) if args.config else RunConfig()
    changes = {}
    for assignment in args.set or []:
        key, sep, value = assignment.partition("=")
        if not sep:
            parser.error(f"--set takes KEY=VALUE, got {assignment!r}")
        changes[key] = _parse_value(value)
    if args.backend is not None:
        changes["env.backend"] = args.backend
    from netaif_jax.config import resolve_backend
    base = resolve_backend(base.replace(**changes))   # a wrong field fails here, before any compile
    label = args.label or (os.path.splitext(os.path.basename(args.config))[0] if args.config else "defaults")
    if args.method == "pd" and not args.label:
        label = f"pd-{label}"
    if args.method == "rl" and not args.label:
        label = os.path.basename(os.path.normpath(args.run_dir))
    os.makedirs(args.out, exist_ok=True)
    layouts = {name: reproduce.layout(cells, lambda cell: SHAPES, seeds) for name, cells, seeds in stages}
    batch = args.batch_envs or max(len(rows) for rows in layouts.values())
    deviations = tuple(sorted({0.0, 0.75} | {c.deviation for _, cells, _ in stages for c in cells}))
    cfg = reproduce.preset("full", iterations=args.iterations, deviations=deviations, seed=args.first_seed,
                           chunk=500, trace_every=0)
    grid = None
    for number, (name, cells, seeds) in enumerate(stages):
        path = os.path.join(args.out, f"{label}__{name}.json")
        if os.path.exists(path):
            print(f"{path}: done already, skipped", flush=True)
            continue
        rows = layouts[name]
        start = time.perf_counter()
        log = lambda m: print(m, file=sys.stderr, flush=True)  # noqa: E731
        if args.method in ("pd", "rl"):   # the shared harness on the same rows; one program per stage size
            import dataclasses
            stage_cfg = dataclasses.replace(cfg, seed=args.first_seed + 1000 * number)
            result, info = reproduce.evaluate_baseline(args.run_dir, stage_cfg, base, rows, log)
            parts, compile_before = [result], 0.0
            grid_compile_s = info["compile_s"]
        else:
            if grid is None:  # one program pair for every stage
                grid = reproduce.NetaifGrid(cfg, base, batch, log=log)
            compile_before = grid.compile_s
            # Batch numbers fold into the run key: each stage draws its own seeds.
            parts = [grid.evaluate(rows[i:i + batch], 1000 * number + k, f"{label} {name}")
                     for k, i in enumerate(range(0, len(rows), batch))]
            grid_compile_s = grid.compile_s
        result = {k: np.concatenate([p[k] for p in parts]) for k in
                  ("final_error_deg", "converged", "iterations_to_convergence", "failed", "failure_class",
                   "grasp_lost_at") + tuple(k for k in ("resets_total", "released_at") if all(k in p for p in parts))}
        stage = {"label": label, "stage": name, "cells": [c.__dict__ for c in cells], "seeds": seeds,
                 "first_seed": args.first_seed, "iterations": args.iterations,
                 "rows": stage_rows(result, rows, base.env.target_deg, base.env.direction),
                 "method": args.method,
                 "compile_s": grid_compile_s - compile_before, "wall_s": time.perf_counter() - start,
                 "envs": len(rows), "device": jax.devices()[0].device_kind, "backend": base.env.backend, "jax_version": jax.__version__,
                 "config": base.to_dict(), "command": " ".join(sys.argv)}
        with open(path + ".tmp", "w") as f:
            json.dump(stage, f, indent=1)
        os.replace(path + ".tmp", path)
        print(markdown([stage]), flush=True)
        print(pooled_markdown([stage]), flush=True)
        print(f"{label} {name}: {len(rows)} envs, {stage['wall_s']:.0f} s wall ({stage['compile_s']:.0f} s compile)",
              flush=True)
    finished = []
    for name in sorted(os.listdir(args.out)):
        if name.endswith(".json") and "__" in name:
            with open(os.path.join(args.out, name)) as f:
                finished.append(json.load(f))
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write(markdown(finished) + "\nPooled over shapes:\n\n" + pooled_markdown(finished))
    return 0


if __name__ == "__main__":
    sys.exit(main())
