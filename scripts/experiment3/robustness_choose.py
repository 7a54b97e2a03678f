"""Issue 31's screening rule on a robustness sweep (docs/robustness/README.md, section 3).

    python scripts/experiment3/robustness_choose.py runs/robust-screen [--json OUT.json]

Reads DIR/results.parquet (sweeps/spaces/robustness_native.yaml: the Table 4 grid and the
paper's ten disturbance rows as cells). Per configuration: R = the rows whose accuracy (the
paper's formula over the row's envs) is at least 95%, T = converged envs over the Table 4
cells. Excludes configurations with T below the defaults' T minus 2, ranks the rest by R,
then by the mean accuracy over the rows, prints the table and names the top candidate.
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np
import pandas as pd

ACCURACY_PASS_PCT = 95.0   # Tables 5-6's criterion
TABLE4_SLACK_ENVS = 2


def cell_name(cell: dict) -> str:
    """A short name of a cell mapping: 'default', 'A 0.75', 'orientation_noise_deg=2 (kalman)'."""
    disturbance = {k.rsplit(".", 1)[-1]: v for k, v in cell.items() if k.startswith("env.disturbance.")}
    if not disturbance:
        return cell.get("env.case", "default") + (f" {cell['env.deviation']:g}" if "env.deviation" in cell else "")
    (field, value), = disturbance.items()
    return f"{field}={value:g}" + (f" ({cell['env.filter.kind']})" if "env.filter.kind" in cell else "")


def per_config(table: pd.DataFrame) -> pd.DataFrame:
    """One row per configuration: its swept options, R, T, the rows' mean accuracy, per-cell values."""
    table = table.copy()
    table["cell"] = [cell_name(json.loads(c)) for c in table["cell_json"]]
    table["converged_envs"] = table["converged_fraction"] * table["envs"]
    table["accuracy_x_envs"] = table["accuracy_pct"] * table["envs"]
    out = []
    for config_id, rows in table.groupby("config_id", sort=False):
        cells = rows.groupby("cell", sort=False).agg(envs=("envs", "sum"), converged=("converged_envs", "sum"),
                                                      accuracy=("accuracy_x_envs", "sum"))
        cells["accuracy"] /= cells["envs"]
        disturbed = [c for c in cells.index if "=" in c]
        undisturbed = [c for c in cells.index if "=" not in c]
        record = {"config_id": config_id, **json.loads(rows["overrides_json"].iloc[0]),
                  "R": int(sum(cells.loc[c, "accuracy"] >= ACCURACY_PASS_PCT for c in disturbed)),
                  "T": int(round(cells.loc[undisturbed, "converged"].sum())),
                  "T_envs": int(cells.loc[undisturbed, "envs"].sum()),
                  "rows_mean_accuracy": float(cells.loc[disturbed, "accuracy"].mean())}
        record.update({f"acc {c}": float(cells.loc[c, "accuracy"]) for c in disturbed})
        record.update({f"conv {c}": float(cells.loc[c, "converged"] / cells.loc[c, "envs"]) for c in undisturbed})
        out.append(record)
    return pd.DataFrame(out)


def library_default(key: str):
    """The RunConfig default of a dotted field (network.command_limit -> 1.0)."""
    from netaif_jax.config import RunConfig
    value = RunConfig()
    for part in key.split("."):
        value = getattr(value, part)
    return value


def choose(frame: pd.DataFrame, options) -> dict:
    """The rule: exclude T < T(defaults) - slack; rank by R, then the rows' mean accuracy."""
    off = frame[np.all([np.isclose(frame[o].astype(float), float(library_default(o))) for o in options], axis=0)]
    if len(off) != 1:
        raise SystemExit("the sweep must hold exactly one configuration at the library defaults of its swept options")
    defaults = off.iloc[0]
    eligible = frame[frame["T"] >= defaults["T"] - TABLE4_SLACK_ENVS]
    ranked = eligible.sort_values(["R", "rows_mean_accuracy"], ascending=False)
    return {"defaults": defaults.to_dict(), "winner": ranked.iloc[0].to_dict(),
            "ranking": ranked[["config_id", *options, "R", "T", "rows_mean_accuracy"]].to_dict("records"),
            "excluded": frame.loc[~frame.index.isin(eligible.index), "config_id"].tolist()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("sweep_dir")
    parser.add_argument("--json", default=None, help="write the ranking and the choice here")
    args = parser.parse_args()
    table = pd.read_parquet(os.path.join(args.sweep_dir, "results.parquet"))
    frame = per_config(table)
    options = [c for c in frame.columns if c.startswith("network.") or c.startswith("control_law.")]
    pd.set_option("display.width", 250)
    pd.set_option("display.max_columns", 40)
    shown = frame[[*options, "R", "T", "T_envs", "rows_mean_accuracy"]].sort_values(["R", "rows_mean_accuracy"],
                                                                                    ascending=False)
    print(shown.to_string(index=False, float_format=lambda v: f"{v:.2f}"))
    per_row = frame[[*options, *[c for c in frame.columns if c.startswith("acc ")]]]
    print("\naccuracy per row (%):")
    print(per_row.to_string(index=False, float_format=lambda v: f"{v:.1f}"))
    result = choose(frame, options)
    winner = result["winner"]
    named = ", ".join(f"{o}={winner[o]:g}" for o in options)
    print(f"\ndefaults: R={result['defaults']['R']}, T={result['defaults']['T']}; "
          f"winner: {named} "
          f"(R={result['winner']['R']}, T={result['winner']['T']}, rows' mean accuracy "
          f"{result['winner']['rows_mean_accuracy']:.1f}%)")
    if args.json:
        with open(args.json, "w") as f:
            json.dump(result, f, indent=1, default=float)
    return 0


if __name__ == "__main__":
    sys.exit(main())
