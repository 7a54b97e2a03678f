"""The Tables 5-6 stage files' n (issue 47): envs that ran the same episode count once, and a
row's intervals rest on its distinct episodes. scripts/experiment1/reliability.py writes the
count; scripts/experiment3/tables.py reads it. Plain NumPy on made-up per-env results."""

from __future__ import annotations

import importlib.util
import os

import numpy as np
import pytest

from experiments.protocol import Cell

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _script(path: str):
    spec = importlib.util.spec_from_file_location(os.path.basename(path)[:-3], os.path.join(ROOT, path))
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture(scope="module")
def scripts():
    return _script("scripts/experiment1/reliability.py"), _script("scripts/experiment3/tables.py")


def _result(errors_deg):
    """Per-env results as NetaifGrid.evaluate returns them, for these final errors."""
    errors = np.asarray(errors_deg, np.float32)
    n = errors.size
    return {"final_error_deg": errors, "converged": np.abs(errors) <= 0.5,
            "iterations_to_convergence": np.where(np.abs(errors) <= 0.5, 300, -1), "failed": np.zeros(n, bool),
            "failure_class": np.where(np.abs(errors) <= 0.5, 0, 3).astype(np.int32), "grasp_lost_at": np.full(n, -1)}


def test_copies_of_an_episode_count_once_and_a_deterministic_row_gets_no_interval(scripts):
    reliability, tables = scripts
    cell = Cell("table5", "location_circle", value=0.05)
    # square: 4 copies of one episode; triangle: 4 distinct episodes
    rows = [(cell, 0)] * 4 + [(cell, 1)] * 4
    result = _result([2.0, 2.0, 2.0, 2.0, 0.1, 0.3, 1.5, 4.0])
    stage_rows = reliability.stage_rows(result, rows, 45.0, "clockwise")
    assert [r["distinct_episodes"] for r in stage_rows] == [1, 4]
    assert [r["envs"] for r in stage_rows] == [4, 4]
    count, text = tables.distinct_episodes(stage_rows)
    assert (count, text) == (5, "5")
    # The intervals rest on the 5 episodes, not the 8 envs: wider than over 8.
    _, _, (low5, high5), _, (clow5, chigh5), _, _ = tables.pooled(stage_rows, count)
    _, _, (low8, high8), _, (clow8, chigh8), _, _ = tables.pooled(stage_rows)
    assert high5 - low5 == pytest.approx((high8 - low8) * np.sqrt(8 / 5))
    assert chigh5 - clow5 > chigh8 - clow8
    # A row of copies alone: one episode per shape.
    copies = reliability.stage_rows(_result([2.0] * 4 + [3.0] * 4), rows, 45.0, "clockwise")
    assert tables.distinct_episodes(copies) == (2, "2")
    # Stage files written before the count: sd 0 counts once per shape, anything else is "?".
    old = [{k: v for k, v in r.items() if k != "distinct_episodes"} for r in copies]
    assert tables.distinct_episodes(old) == (2, "2 (sd 0)")
    old_mixed = [{k: v for k, v in r.items() if k != "distinct_episodes"} for r in stage_rows]
    assert tables.distinct_episodes(old_mixed) == (None, "?")


def test_blocks_of_one_stage_pool_into_one_row(scripts):
    """tables.py --pool-blocks: a stage run as blocks NAME_b0, NAME_b1 (each its own seeds) reads
    as one stage NAME whose envs and distinct episodes add up; other stages stay as they are."""
    reliability, tables = scripts
    cell = Cell("fig6", "default")
    rows = [(cell, 0)] * 2

    def stage(name, errors, label="trained"):
        return {"label": label, "stage": name, "rows": reliability.stage_rows(_result(errors), rows, 45.0, "clockwise")}
    pooled = tables.pool_blocks([stage("table4_b1", [0.3, 0.2]), stage("table4_b0", [0.1, 0.2]),
                                 stage("paper", [1.0, 2.0]), stage("table4_b0", [0.4, 0.4], label="pd")])
    assert sorted((s["label"], s["stage"]) for s in pooled) == [("pd", "table4"), ("trained", "paper"),
                                                                 ("trained", "table4")]
    merged = next(s for s in pooled if (s["label"], s["stage"]) == ("trained", "table4"))
    assert merged["blocks"] == 2 and [r["envs"] for r in merged["rows"]] == [4]   # one (cell, shape) row
    assert merged["rows"][0]["mean_error_deg"] == pytest.approx(np.mean([0.1, 0.2, 0.3, 0.2]))
    # The union of the blocks' episodes: 0.2 ended both blocks alike, so 3 distinct of 4.
    assert tables.distinct_episodes(merged["rows"]) == (3, "3")
    # Blocks written before the union was recorded: one episode where every block ran the same one,
    # else an upper bound.
    old = [{k: v for k, v in r.items() if k != "distinct_final_errors_deg"} for r in
           stage("t_b0", [0.4, 0.4])["rows"] + stage("t_b1", [0.4, 0.4])["rows"]]
    same = tables.pool_blocks([{"label": "x", "stage": "t_b0", "rows": old[:1]},
                               {"label": "x", "stage": "t_b1", "rows": old[1:]}])
    assert tables.distinct_episodes(same[0]["rows"]) == (1, "1")
    other = [{k: v for k, v in r.items() if k != "distinct_final_errors_deg"} for r in
             stage("t_b0", [0.1, 0.2])["rows"] + stage("t_b1", [0.3, 0.4])["rows"]]
    bound = tables.pool_blocks([{"label": "x", "stage": "t_b0", "rows": other[:1]},
                                {"label": "x", "stage": "t_b1", "rows": other[1:]}])
    assert tables.distinct_episodes(bound[0]["rows"]) == (4, "<= 4")
