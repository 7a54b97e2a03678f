"""scripts/bench.py's report plumbing: merging runs split over device calls, and rendering.

No JAX programs run here: the reports are small dicts shaped like the suite's JSON, so these
tests check the bookkeeping that turns several device calls into one BENCHMARKS.md section.
"""

from __future__ import annotations

import copy
import os
import sys

import pytest

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "scripts"))

import bench  # noqa: E402


def _report(device: str, rows: list, command: str, **parts) -> dict:
    report = {"command": command, "loop": rows,
              "environment": {"device": device, "platform": "gpu", "device_count": 1, "date": "2026-12-14",
                              "versions": {"jax": "0.11.2", "mujoco": "4.0.1"}, "commit": "abc1234+dirty"},
              "settings": {"iterations": 100, "repeats": 2, "sizes": [r["envs"] for r in rows]}}
    report.update(parts)
    return report


def _row(envs: int, netaif: float, replay: float, bare: float) -> dict:
    return {"envs": envs, "iterations": 100, "compile_s": {"bare": 1.0, "netaif": 2.0},
            "bare_physics_steps_per_s": bare, "replay_physics_steps_per_s": replay,
            "netaif_physics_steps_per_s": netaif, "netaif_over_replay": netaif / replay,
            "netaif_over_bare": netaif / bare}


def test_merge_takes_rows_by_batch_size_with_the_later_run_winning():
    first = _report("H100", [_row(1024, 1.0, 1.0, 2.0), _row(4096, 3.0, 4.0, 5.0),
                             {"envs": 16384, "skipped": "time budget"}], "bench.py --sizes 1024 4096 16384")
    second = _report("H100", [_row(16384, 9.0, 9.0, 10.0), _row(4096, 3.5, 4.0, 5.0)], "bench.py --sizes 16384 4096")
    merged = bench.merge([first, second], commit="e3909dd")
    assert [r["envs"] for r in merged["loop"]] == [1024, 4096, 16384]
    assert merged["loop"][2]["netaif_physics_steps_per_s"] == 9.0        # the skipped row was replaced
    assert merged["loop"][1]["netaif_physics_steps_per_s"] == 3.5        # later run wins
    assert merged["environment"]["commit"] == "e3909dd"
    assert "bench.py --sizes 16384 4096" in merged["command"]
    text = bench.render(merged)
    assert "| 16,384 | legacy-10-iterations | 2 x 100 | 4 | 1.00x | 10 |" in text   # rows before presets: legacy
    assert "skipped" not in text


def test_presets_of_one_size_stay_separate_rows_with_a_ratio_to_the_first():
    legacy = dict(_row(16384, 8.0, 8.0, 10.0), physics_preset="legacy-10-iterations", netaif_control_steps_per_s=4.0)
    fast = dict(_row(16384, 24.0, 24.0, 30.0), physics_preset="newton-6", netaif_control_steps_per_s=12.0)
    merged = bench.merge([_report("H200", [legacy, fast], "a"),
                          _report("H200", [dict(fast, netaif_control_steps_per_s=13.0)], "b")])
    assert [(r["envs"], r["physics_preset"]) for r in merged["loop"]] == [(16384, "legacy-10-iterations"), (16384, "newton-6")]
    text = bench.render(merged)
    assert "| 16,384 | legacy-10-iterations | 2 x 100 | 4 | 1.00x |" in text
    assert "| 16,384 | newton-6 | 2 x 100 | 13 | 3.25x |" in text           # the later run of that preset won


def test_merge_keeps_a_skip_when_no_run_measured_that_size():
    first = _report("H100", [{"envs": 65536, "skipped": "time budget"}], "a")
    merged = bench.merge([first, _report("H100", [_row(1024, 1.0, 1.0, 2.0)], "b")])
    assert [r["envs"] for r in merged["loop"]] == [1024, 65536]
    assert "skipped: time budget" in bench.render(merged)


def test_merge_refuses_reports_from_different_cards():
    with pytest.raises(SystemExit, match="different devices"):
        bench.merge([_report("H100", [_row(1024, 1.0, 1.0, 2.0)], "a"),
                     _report("H200", [_row(4096, 1.0, 1.0, 2.0)], "b")])


def test_a_deploy_only_report_from_another_host_is_merged_and_named():
    deploy = {"summary": {"paper_size_network_median_us": 19.4, "paper_size_controller_median_us": 64.9}}
    gpu = _report("H100", [_row(1024, 1.0, 1.0, 2.0)], "gpu", ppo={"envs": 8, "num_timesteps": 80,
                                                                   "wall_s": 1.0, "env_steps_per_s": 5.0})
    cpu = _report("cpu", [], "cpu", deploy=copy.deepcopy(deploy))
    merged = bench.merge([gpu, cpu])
    assert merged["environment"]["device"] == "H100"
    assert merged["ppo"]["env_steps_per_s"] == 5.0
    text = bench.render(merged)
    assert "one core of the cpu host" in text and "19.4 us" in text


def test_write_markdown_replaces_only_the_marked_section(tmp_path):
    path = tmp_path / "BENCHMARKS.md"
    path.write_text(f"# Benchmarks\n\nhand-written\n\n{bench.BEGIN}\nold\n{bench.END}\n\ntail\n")
    bench.write_markdown(str(path), f"{bench.BEGIN}\nnew\n{bench.END}")
    text = path.read_text()
    assert "hand-written" in text and "tail" in text and "new" in text and "old" not in text
