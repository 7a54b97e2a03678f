"""The CPU ledger per label, from docs/cpu_ledger.tsv (one line per queue process).

    python scripts/queue/ledger.py            # markdown table: processes, wall h, CPU h, last exit
"""

from __future__ import annotations

import os
import sys

import pandas as pd

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


def table(path: str = os.path.join(ROOT, "docs", "cpu_ledger.tsv")) -> str:
    frame = pd.read_csv(path, sep="\t")
    rows = ["| label | processes | wall h | CPU h | first start | last end | last exit |",
            "| --- | ---: | ---: | ---: | --- | --- | ---: |"]
    for label, group in frame.groupby("label", sort=False):
        rows.append(f"| {label} | {len(group)} | {group.wall_s.sum() / 3600:.2f} | {group.cpu_s.sum() / 3600:.2f} | "
                    f"{group.start.min()} | {group.end.max()} | {group.exit.iloc[-1]} |")
    rows.append(f"| **all** | {len(frame)} | {frame.wall_s.sum() / 3600:.2f} | {frame.cpu_s.sum() / 3600:.2f} | "
                f"{frame.start.min()} | {frame.end.max()} | |")
    return "\n".join(rows)


if __name__ == "__main__":
    print(table(*sys.argv[1:]))
