"""A plant change mid-episode after convergence, per protocol (Experiment 3's adaptation test).

    python scripts/experiment3/plant_change.py --init-from runs/t37/train_100000 --modes frozen adaptive online \
        --change case=B:0.75 --change case=C:0.9 --change target=80cw --envs 384 --seed 0 --out DIR

Each protocol (a trained start in each mode, and `--online` from random weights) runs the same
envs and seeds: `before` iterations on the default physics, then the change (experiments/
plant_change.py), then `after` more. Writes DIR/LABEL__CHANGE.json per run as it finishes
(a rerun skips finished ones) and DIR/summary.md.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", ".."))

from netaif_jax import runtime  # noqa: E402


def parse_change(text: str, before: int, after: int):
    """case=B:0.75, target=80cw / target=30ccw, or both joined by '+'."""
    from experiments.plant_change import PlantChange
    fields = {"before": before, "after": after, "case": "default", "deviation": 0.0}
    for part in text.split("+"):
        key, _, value = part.partition("=")
        if key == "case":
            case, _, deviation = value.partition(":")
            fields.update(case=case, deviation=float(deviation or 0.75))
        elif key == "target":
            direction = "counterclockwise" if value.endswith("ccw") else "clockwise"
            fields.update(target_deg=float(value.removesuffix("ccw").removesuffix("cw")), direction=direction)
        else:
            from envs.config_util import fail
            fail("--change", text, "takes case=CASE:DEVIATION and/or target=DEGREES{cw|ccw}, joined by '+'")
    return PlantChange(**fields)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--init-from", dest="init_from", default=None)
    parser.add_argument("--assignment", default="best_per_shape")
    parser.add_argument("--modes", nargs="*", default=["frozen", "adaptive"])
    parser.add_argument("--online", action="store_true", help="also the online learner from random weights")
    parser.add_argument("--change", action="append", required=True)
    parser.add_argument("--before", type=int, default=1000)
    parser.add_argument("--after", type=int, default=1000)
    parser.add_argument("--envs", type=int, default=96)
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--set", action="append", default=[], metavar="KEY=VALUE")
    parser.add_argument("--out", required=True)
    args = parser.parse_args()
    changes = [parse_change(c, args.before, args.after) for c in args.change]   # bad input fails here
    runtime.configure()
    from envs.config_util import parse_value
    from experiments import plant_change
    from netaif_jax.config import RunConfig
    base = RunConfig().replace(envs=args.envs, seed=args.seed, **{"env.shape": "mixed"},
                               **{k: parse_value(v) for k, _, v in (s.partition("=") for s in args.set)})
    protocols = [(f"trained_{m}", base.replace(**{"init.path": args.init_from, "init.mode": m,
                                                  "init.assignment": args.assignment}))
                 for m in (args.modes if args.init_from else [])]
    if args.online:
        protocols.append(("online", base))
    os.makedirs(args.out, exist_ok=True)
    for change in changes:
        for label, run in protocols:
            name = f"{label}__{change.label().replace(' ', '_').replace(',', '')}.json"
            path = os.path.join(args.out, name)
            if os.path.exists(path):
                print(f"{path}: done already, skipped", flush=True)
                continue
            result = plant_change.run(run, change)
            rows = plant_change.summary_rows(label, result)
            record = {"label": label, "rows": rows, "change": result["change"], "config": result["config"],
                      "wall_s": result["wall_s"], "command": " ".join(sys.argv)}
            with open(path + ".tmp", "w") as f:
                json.dump(record, f, indent=1, default=lambda x: x.tolist() if isinstance(x, np.ndarray) else str(x))
            os.replace(path + ".tmp", path)
            for r in rows:
                print(f"{label:18s} {r['change']:28s} {r['shape']:8s} n={r['envs']:4d} converged before "
                      f"{100 * r['converged_before']:5.1f}% after {100 * r['converged_after']:5.1f}% "
                      f"mean err after {r['mean_error_after_deg']:.3f} deg, redraws after {r['redraws_after_median']:.0f}",
                      flush=True)
    lines = ["| protocol | change | shape | envs | converged before | converged after [95% CI] | mean error after | "
             "redraws after (median) | re-converged in (median iterations) |", "| --- | --- | --- | ---: | ---: | ---: | ---: | ---: | ---: |"]
    for name in sorted(os.listdir(args.out)):
        if name.endswith(".json"):
            with open(os.path.join(args.out, name)) as f:
                for r in json.load(f)["rows"]:
                    low, high = r["converged_after_ci95"]
                    it = "-" if r["reconverge_iterations_median"] is None else f"{r['reconverge_iterations_median']:.0f}"
                    lines.append(f"| {r['protocol']} | {r['change']} | {r['shape']} | {r['envs']} | "
                                 f"{100 * r['converged_before']:.1f}% | {100 * r['converged_after']:.1f}% "
                                 f"[{100 * low:.1f}, {100 * high:.1f}] | {r['mean_error_after_deg']:.3f}° | "
                                 f"{r['redraws_after_median']:.0f} | {it} |")
    with open(os.path.join(args.out, "summary.md"), "w") as f:
        f.write("\n".join(lines) + "\n")
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    sys.exit(main())
