"""Experiment 3's tables from reliability.py stage files: Tables 5-6 rows per protocol, pooled over shapes.

    python scripts/experiment3/tables.py runs/t37/eval --out docs/robustness/experiment3/tables.md

For every stage file (LABEL__STAGE.json) and row: envs and distinct episodes, the paper's accuracy (100 (1 - mean
|error| / 45°)) with a 95% interval (normal approximation on the pooled mean error), the
converged share with its Wilson interval, the median redraws per env, the share that let go and the largest failure
class; then one column per label with a mark where accuracy >= 95% (Tables 5-6's criterion).
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

PAPER = {"location_circle": 0.05, "orientation_circle": 20, "location_walk": 0.2, "orientation_walk": 20,
         "location_noise_A": 0.005, "location_noise_B": 0.01, "location_noise_C": 0.1,
         "orientation_noise_A": 2, "orientation_noise_B": 5, "orientation_noise_C": 20}


def _mean_and_sd(rows):
    """(envs, mean |error|, sd) of rows pooled by envs: within-row variance plus the spread of the
    row means."""
    n = sum(r["envs"] for r in rows)
    mean = sum(r["mean_error_deg"] * r["envs"] for r in rows) / n
    within = sum((r["error_sd_deg"] or 0.0) ** 2 * (r["envs"] - 1) for r in rows)
    between = sum(r["envs"] * (r["mean_error_deg"] - mean) ** 2 for r in rows)
    return n, mean, math.sqrt((within + between) / max(n - 1, 1))


def pooled(rows, distinct=None):
    """(envs, accuracy %, accuracy CI, converged share, Wilson CI, median redraws, worst failure) of
    rows. distinct: the rows' distinct episodes where fewer than their envs; the intervals then
    rest on that n (the normal interval's half-width times sqrt(envs / distinct), the Wilson
    interval on the distinct count), since copies of an episode add no information."""
    from netaif_jax.metrics import converged_interval
    n, mean, sd = _mean_and_sd(rows)   # over shapes
    effective = n if distinct is None else min(n, distinct)
    half = 1.96 * sd / math.sqrt(effective)
    accuracy = 100.0 * (1.0 - mean / 45.0)
    converged = round(sum(r["converged_fraction"] * r["envs"] for r in rows))
    low, high = converged_interval(round(converged * effective / n), effective)
    failures = {k: sum(r["failure_classes"][k] * r["envs"] for r in rows) / n
                for k in rows[0]["failure_classes"] if k != "converged"}
    worst = max(failures, key=failures.get)
    redraws = [r.get("redraws_median") for r in rows]
    redraws = None if any(x is None for x in redraws) else sorted(redraws)[len(redraws) // 2]
    return n, accuracy, (100.0 * (1 - (mean + half) / 45.0), 100.0 * (1 - (mean - half) / 45.0)), \
        converged / n, (low, high), redraws, (worst, failures[worst])


def released_share(rows):
    """The share of the rows' envs that let go (a frozen start's init.release_distance_m), by
    envs; None where a row did not record it (no release, or an older stage file)."""
    released = [r.get("released_fraction") for r in rows]
    if any(x is None for x in released):
        return None
    return sum(x * r["envs"] for x, r in zip(released, rows)) / sum(r["envs"] for r in rows)


def distinct_episodes(rows):
    """(count or None, text): the n a row's interval rests on, its distinct episodes summed over
    shapes. Stage files record them (reliability.py's distinct_episodes); in files written before
    they did, a shape whose every env ended with the same error (sd 0: a frozen network on a
    deterministic row) counts once, and any other shape's count was not recorded ("?")."""
    if all("distinct_episodes" in r for r in rows):
        count = sum(r["distinct_episodes"] for r in rows)
        if any(r.get("distinct_upper_bound") for r in rows):   # blocks whose union was not recorded
            return count, f"<= {count}"
        return count, str(count)
    if all(r["error_sd_deg"] == 0.0 for r in rows):
        return len(rows), f"{len(rows)} (sd 0)"
    return None, "?"


def _merge_block_rows(rows):
    """One row per (cell, shape) from the same row of several blocks: envs add up, and so do the
    converged share, mean and spread (by envs); distinct episodes are the union of the blocks'
    final errors where recorded, one where every block ran one and the same episode (a
    deterministic cell: equal mean error), else the sum, marked as an upper bound."""
    n, mean, sd = _mean_and_sd(rows)   # over blocks
    # Per-block statistics that do not pool (medians, percentiles, intervals) are left out.
    unpooled = ("accuracy_pct", "median_error_deg", "p95_error_deg", "converged_ci95", "iterations_median",
                "grasp_lost_at_median", "distinct_final_errors_deg")
    merged = dict({k: v for k, v in rows[0].items() if k not in unpooled}, envs=n, mean_error_deg=mean,
                  error_sd_deg=sd, converged_fraction=sum(r["converged_fraction"] * r["envs"] for r in rows) / n,
                  failure_classes={k: sum(r["failure_classes"][k] * r["envs"] for r in rows) / n
                                   for k in rows[0]["failure_classes"]})
    merged["released_fraction"] = released_share(rows)
    redraws = [r.get("redraws_median") for r in rows]
    merged["redraws_median"] = None if any(x is None for x in redraws) else float(sorted(redraws)[len(redraws) // 2])
    if all("distinct_final_errors_deg" in r for r in rows):
        merged["distinct_final_errors_deg"] = sorted(set().union(*(r["distinct_final_errors_deg"] for r in rows)))
        merged["distinct_episodes"] = len(merged["distinct_final_errors_deg"])
    elif all(r.get("distinct_episodes") == 1 for r in rows) and len({r["mean_error_deg"] for r in rows}) == 1:
        merged["distinct_episodes"] = 1
    elif all("distinct_episodes" in r for r in rows):
        merged["distinct_episodes"] = sum(r["distinct_episodes"] for r in rows)
        merged["distinct_upper_bound"] = True
    return merged


def pool_blocks(stages):
    """Stages NAME_bK of one label (blocks of one stage, each with its own seeds) as one stage
    NAME whose rows merge each (cell, shape) over the blocks; other stages as they are."""
    import re
    pooled_stages, index = [], {}
    for stage in sorted(stages, key=lambda s: (s["label"], s["stage"])):
        match = re.fullmatch(r"(.+)_b(\d+)", stage["stage"])
        if not match:
            pooled_stages.append(stage)
            continue
        key = (stage["label"], match.group(1))
        if key not in index:
            index[key] = len(pooled_stages)
            pooled_stages.append({**stage, "stage": match.group(1), "rows": [], "blocks": 0})
        merged = pooled_stages[index[key]]
        merged["rows"] = merged["rows"] + stage["rows"]
        merged["blocks"] += 1
    for stage in pooled_stages:
        if "blocks" in stage:
            groups = {}
            for r in stage["rows"]:
                key = (r["case"], r["deviation"], r["target_deg"], r["direction"], r.get("test"), r.get("test_value"),
                       r["shape"])
                groups.setdefault(key, []).append(r)
            stage["rows"] = [_merge_block_rows(rows) for rows in groups.values()]
    return pooled_stages


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("folder")
    parser.add_argument("--out", required=True)
    parser.add_argument("--pool-blocks", dest="pool_blocks", action="store_true",
                        help="pool a stage run as blocks (stages NAME_b0, NAME_b1, ... of one label, each "
                             "drawing its own seeds) into one stage NAME")
    args = parser.parse_args()
    stages = []
    for name in sorted(os.listdir(args.folder)):
        if name.endswith(".json") and "__" in name:
            with open(os.path.join(args.folder, name)) as f:
                stages.append(json.load(f))
    if args.pool_blocks:
        stages = pool_blocks(stages)
    lines = ["| protocol | stage | row | envs | distinct episodes | accuracy [95% CI] | converged [95% Wilson] | "
             "redraws (median) | let go | largest failure | backend |",
             "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: | --- | --- |"]
    held = {}
    for stage in stages:
        cells = {}
        for r in stage["rows"]:
            if r.get("test"):
                key = f"{r['test']} {r['test_value']:g}"
            else:
                key = r["case"] if r["case"] == "default" else f"{r['case']} {r['deviation']:g}"
                if stage["stage"] == "targets":
                    key = f"{r['target_deg']:g}° {r['direction']}"
            cells.setdefault(key, []).append(r)
        for key, rows in cells.items():
            count, distinct = distinct_episodes(rows)
            n, acc, (alow, ahigh), conv, (clow, chigh), redraws, (worst, share) = pooled(rows, count)
            red = "-" if redraws is None else f"{redraws:.0f}"
            # a frozen start's release (init.release_distance_m): the share of envs that let go
            released = released_share(rows)
            let_go = "-" if released is None else f"{100 * released:.0f}%"
            # One episode per shape: the row is deterministic, its numbers exact for these
            # episodes, and an interval over copies would be a false precision.
            one = count == len(rows)
            interval = "one episode per shape" if one else f"{alow:.1f}, {ahigh:.1f}"
            wilson = "one episode per shape" if one else f"{100 * clow:.1f}, {100 * chigh:.1f}"
            lines.append(f"| {stage['label']} | {stage['stage']} | {key} | {n} | {distinct} | "
                         f"{acc:.1f}% [{interval}] | "
                         f"{100 * conv:.1f}% [{wilson}] | {red} | {let_go} | {worst} {100 * share:.0f}% | "
                         f"{stage.get('backend', '?')} |")
            test = rows[0].get("test")
            if test in PAPER and abs(rows[0]["test_value"] - PAPER[test]) < 1e-12:
                held.setdefault(stage["label"], {})[test] = acc
    labels = sorted(held)
    summary = ["| row (paper's level) | " + " | ".join(labels) + " |", "| --- |" + " ---: |" * len(labels)]
    for test, value in PAPER.items():
        cells = []
        for label in labels:
            acc = held[label].get(test)
            cells.append("" if acc is None else f"{acc:.1f}%{' ✓' if acc >= 95.0 else ''}")
        summary.append(f"| {test} {value:g} | " + " | ".join(cells) + " |")
    summary.append("| rows held (>= 95%) | " + " | ".join(str(sum(a >= 95.0 for a in held[label].values()))
                                                       for label in labels) + " |")
    text = ("Accuracy at the paper's Table 5-6 levels (✓: >= 95%, the tables' criterion):\n\n" + "\n".join(summary)
            + "\n\nEvery row of every stage (an interval rests on the distinct episodes, not the envs: envs that ran "
            "the same episode count once; \"?\": not recorded by that stage file):\n\n" + "\n".join(lines) + "\n")
    with open(args.out, "w") as f:
        f.write(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
