"""Sweep results on disk: one parquet table, one row per (trial, shape), appended atomically.

Each append writes the whole table to a temporary file in the same folder and renames it
over the old one (os.replace is atomic on POSIX), so a sweep killed at any moment leaves
the table as it was after the last finished batch: only the batch in flight is lost.
Under jax.distributed every process keeps its own file (results.process{i}-of-{n}.parquet);
`load` reads them all.
"""

from __future__ import annotations

import glob
import os
from typing import Iterable, Set

import pandas as pd


class ResultStore:
    def __init__(self, out_dir: str, process_index: int = 0, process_count: int = 1):
        self.out_dir = out_dir
        os.makedirs(out_dir, exist_ok=True)
        name = "results.parquet" if process_count == 1 else \
            f"results.process{process_index}-of-{process_count}.parquet"
        self.path = os.path.join(out_dir, name)

    def load(self) -> pd.DataFrame:
        """Every stored row, of every process's file."""
        paths = sorted(glob.glob(os.path.join(self.out_dir, "results*.parquet")))
        frames = [pd.read_parquet(p) for p in paths]
        return pd.concat(frames, ignore_index=True) if frames else pd.DataFrame()

    def stored_trial_ids(self) -> Set[str]:
        table = self.load()
        return set(table["trial_id"]) if len(table) else set()

    def append(self, rows: Iterable[dict]) -> None:
        """Adds rows to this process's file atomically (temporary file, fsync, rename)."""
        new = pd.DataFrame(list(rows))
        if not len(new):
            return
        table = pd.concat([pd.read_parquet(self.path), new], ignore_index=True) \
            if os.path.exists(self.path) else new
        tmp = self.path + f".tmp-{os.getpid()}"
        table.to_parquet(tmp, index=False)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
