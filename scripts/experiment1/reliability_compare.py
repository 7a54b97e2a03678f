"""Reliability stage files side by side: converged share with its 95% interval, mean error and
failure classes per cell and shape, one column group per file (e.g. before and after a change).

    python scripts/experiment1/reliability_compare.py docs/backends/cpu/native__table4.json \
        docs/reliability/native_eval/defaults__table4.json --names "before (growth 0.3, floor 0.01)" after \
        --out docs/reliability/table4_before_after.md

Files are scripts/experiment1/reliability.py stage files (LABEL__STAGE.json); cells are matched on case,
deviation, target, direction and shape. The interval is Wilson's (netaif_jax.metrics.converged_interval).
"""

from __future__ import annotations

import argparse
import json
import os
import sys

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

CLASSES = ("grasp_lost", "spun", "stalled", "still_converging", "nan")


def cell_key(row) -> tuple:
    return (row["case"], row["deviation"], row["target_deg"], row["direction"], row["shape"])


def cell_name(key) -> str:
    case, deviation, target, direction, shape = key
    where = "default" if case == "default" else f"{case} {deviation:g}"
    turn = "cw" if direction == "clockwise" else "ccw"
    return f"{where}, {target:g}° {turn}, {shape}"


def converged_text(row) -> str:
    from netaif_jax.metrics import converged_interval
    n = int(row["envs"])
    count = int(round(row["converged_fraction"] * n))
    low, high = converged_interval(count, n)
    return f"{count}/{n} = {100 * count / n:.1f}% [{100 * low:.1f}, {100 * high:.1f}]"


def classes_text(row) -> str:
    n = int(row["envs"])
    parts = [f"{name.replace('_', ' ')} {int(round(row['failure_classes'][name] * n))}"
             for name in CLASSES if row["failure_classes"].get(name, 0) > 0]
    return ", ".join(parts) or "none"


def compare(files, names) -> str:
    stages = [json.load(open(f)) for f in files]
    rows = [{cell_key(r): r for r in s["rows"]} for s in stages]
    keys = [k for k in rows[-1] if all(k in r for r in rows)]
    header = ["cell", "n"] + [f"{name}: {what}" for name in names for what in ("converged [95% CI]", "mean err", "failures")]
    lines = ["| " + " | ".join(header) + " |", "| " + " | ".join(["---"] + ["---:"] * (len(header) - 1)) + " |"]
    for key in keys:
        cells = [cell_name(key), str(rows[-1][key]["envs"])]
        for r in rows:
            row = r[key]
            cells += [converged_text(row), f"{row['mean_error_deg']:.3f}°", classes_text(row)]
        lines.append("| " + " | ".join(cells) + " |")
    sources = "; ".join(f"{name}: `{f}` ({s['backend']}, seeds {s['first_seed']}+, {s['iterations']} iterations)"
                        for name, f, s in zip(names, files, stages))
    return "\n".join(lines) + f"\n\nSources: {sources}.\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("files", nargs="+", help="stage files, oldest first")
    parser.add_argument("--names", nargs="*", default=None, help="one column name per file (default: labels)")
    parser.add_argument("--out", default=None, help="write the markdown here too")
    args = parser.parse_args()
    names = args.names or [json.load(open(f))["label"] for f in args.files]
    if len(names) != len(args.files):
        parser.error(f"--names needs one name per file: {len(args.files)} files, {len(names)} names")
    text = compare(args.files, names)
    print(text)
    if args.out:
        with open(args.out, "w") as f:
            f.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
