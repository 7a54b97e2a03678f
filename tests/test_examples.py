"""The README's example scripts (scripts/examples/) run end to end at a tiny size, so they never rot."""

from __future__ import annotations

import os
import subprocess
import sys

import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("script, extra, expect", [
    ("run_netaif.py", [], "failure classes:"),
    # The sweep API's run is covered in CI by tests/test_sweep_runner.py; the script's own
    # subprocess (its native programs are not persistently cached) runs in the slow set.
    pytest.param("sweep_from_script.py", [], "converged_fraction", marks=pytest.mark.slow),
    ("train_baseline.py", ["--method", "pd"], "pd: median final error"),
    ("export_and_deploy.py", [], "deployed steps"),
])
def test_example_runs(script, extra, expect, tmp_path):
    out = subprocess.run([sys.executable, os.path.join(ROOT, "scripts", "examples", script), "--tiny",
                          "--out", str(tmp_path / "out"), *extra], cwd=ROOT, capture_output=True, text=True,
                         timeout=900)
    assert out.returncode == 0, out.stderr[-3000:]
    assert expect in out.stdout, out.stdout[-2000:]
    if script == "train_baseline.py":
        # The PD floor through the shared harness (one env per shape, 300 iterations): every
        # grasped valve within 1 deg. This is that check; it shares the example's program.
        import json
        summary = json.loads((tmp_path / "out" / "summary.json").read_text())
        errors = {shape: block["final_error_deg"]["max"] for shape, block in summary["per_shape"].items()}
        assert set(errors) == {"square", "triangle", "circle"} and max(errors.values()) < 1.0, errors
        assert summary["failed_fraction"] == 0.0 and summary["accuracy_pct"] > 97.0, summary["accuracy_pct"]
