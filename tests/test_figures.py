"""The report's figures (experiments/report.py) from small synthetic result frames: one colour
per method, line style for the shape set, the legend outside the panels, accuracy clipped with
the clipped points marked, every method on each Tables 5-6 panel with the paper's level, and
no two tick labels overprinting (the renderer's text extents); and that check can fail.

Matplotlib only (Agg), no JAX, no env: ~5 s.
"""

from __future__ import annotations

import matplotlib

matplotlib.use("Agg")

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import pandas as pd  # noqa: E402
import pytest  # noqa: E402

from envs.valve.config import SHAPES  # noqa: E402
from experiments import report  # noqa: E402
from experiments.protocol import TEST_GRID, TESTS, fig6_cells, preset  # noqa: E402

# More methods than tab10 has colours would need: the report's real list plus SAC's family.
METHODS = ["NetAIF", "NetAIF trained (frozen)", "NetAIF trained (adaptive)", "PD", "PPO", "SAC", "SAC-HER",
           "SAC-NOISE", "SAC-HER-NOISE"]
CFG = preset("full")


def _fig6_table(seed: int = 0) -> pd.DataFrame:
    """Fig. 6 rows of every method: errors from near 0 to far past 45 deg (accuracies to -400%)."""
    rng = np.random.default_rng(seed)
    rows = []
    for m, method in enumerate(METHODS):
        for cell in fig6_cells(CFG):
            for shape in SHAPES:
                scale = 0.01 * 10 ** (m / 2) * (1 + 4 * cell.deviation)
                for error in rng.gamma(1.0, scale, 4):
                    rows.append({"method": method, "experiment": "fig6", "test": cell.test, "case": cell.case,
                                 "deviation": cell.deviation, "shape": shape, "final_error_deg": error,
                                 "backend": "mujoco"})
    return pd.DataFrame(rows)


def _points(seed: int = 1) -> list:
    """Bisection point records of every method on every test, accuracies falling through 95%
    and below the clipping floor."""
    rng = np.random.default_rng(seed)
    points = []
    for m, method in enumerate(METHODS):
        for test in TESTS:
            grid = getattr(CFG, TEST_GRID[test])
            for index in sorted(rng.choice(len(grid), 5, replace=False)):
                accuracy = 100 - (index + m) ** 2 * 1.5 * rng.uniform(0.5, 1.5)
                decision = "pass" if accuracy >= 97 else ("fail" if accuracy < 93 else "undecided")
                points.append({"method": method, "test": test, "value": grid[index], "unit": TESTS[test][1],
                               "index": int(index), "accuracy_pct": accuracy, "decision": decision})
    return points


@pytest.fixture(scope="module")
def figures():
    fig6 = report.fig6_figure(CFG, _fig6_table(), METHODS)
    robustness = report.robustness_figure(CFG, _points(), METHODS)
    yield fig6, robustness
    plt.close("all")


def _lines(fig):
    """Every data line the report drew (each carries a gid: 'method|shape set', 'method', plus
    '|clipped' on a clipped point; 'paper' on the paper's level)."""
    return [line for ax in fig.axes for line in ax.get_lines() if line.get_gid()]


def test_no_two_tick_labels_overlap(figures):
    for fig in figures:
        assert report.overlapping_tick_labels(fig) == []
        assert len(report._label_boxes(fig)) > 20     # the check saw the labels it guards


def test_the_overlap_check_can_fail():
    """Fifty long labels on a narrow axis overprint, the check says so, and thinning fixes it."""
    fig, ax = plt.subplots(figsize=(3, 2), dpi=90)
    ax.plot(np.arange(50), np.arange(50))
    ax.set_xticks(np.arange(50), [f"level {i}" for i in range(50)])
    assert len(report.overlapping_tick_labels(fig)) > 10
    report.separate_tick_labels(fig)
    assert report.overlapping_tick_labels(fig) == []
    plt.close(fig)


def test_one_colour_per_method_and_a_line_style_per_shape_set(figures):
    fig6, robustness = figures
    for fig in (fig6, robustness):
        colours = {}
        for line in _lines(fig):
            method = line.get_gid().split("|")[0]
            if method != "paper":
                colours.setdefault(method, set()).add(matplotlib.colors.to_hex(line.get_color()))
        assert set(colours) == set(METHODS)
        assert all(len(c) == 1 for c in colours.values()), colours
        assert len({next(iter(c)) for c in colours.values()}) == len(METHODS)   # no colour stands for two
    styles = {line.get_gid().split("|")[1]: line.get_linestyle() for line in _lines(fig6)
              if line.get_gid().count("|") == 1 and line.get_linestyle() != "None"}
    assert styles == {"all shapes": "-", "circle": "--"}


def test_the_legend_sits_outside_every_panel(figures):
    for fig in figures:
        fig.canvas.draw()
        renderer = fig.canvas.get_renderer()
        (legend,) = fig.legends
        box = legend.get_window_extent(renderer)
        assert not any(report._overlap(box, ax.get_window_extent(renderer)) for ax in fig.axes)
        assert {t.get_text() for t in legend.get_texts()} >= set(METHODS)


def test_accuracy_is_clipped_and_clipped_points_are_marked(figures):
    fig6, robustness = figures
    for fig in figures:
        for ax in fig.axes:
            if ax.get_yscale() == "linear":
                assert ax.get_ylim()[0] >= report.ACCURACY_FLOOR_PCT - 10
        clipped = _lines(fig)
        clipped = [line for line in clipped if line.get_gid().endswith("|clipped")]
        assert clipped, "the synthetic data go below the floor: some points must be marked"
        for line in clipped:
            assert line.get_marker() == "v" and np.allclose(line.get_ydata(), report.ACCURACY_FLOOR_PCT)
        drawn = np.concatenate([line.get_ydata() for ax in fig.axes if ax.get_yscale() == "linear"
                                for line in ax.get_lines() if line.get_gid() not in (None, "paper")])
        assert np.nanmin(drawn) >= report.ACCURACY_FLOOR_PCT


def test_every_method_on_each_robustness_panel_with_the_papers_level(figures):
    _, robustness = figures
    paper = {**report.PAPER_T5, **report.PAPER_T6}
    assert len(robustness.axes) == len(TESTS)
    for ax, test in zip(robustness.axes, TESTS):
        gids = {line.get_gid().split("|")[0] for line in ax.get_lines() if line.get_gid()}
        assert gids >= set(METHODS), (test, gids)
        (marker,) = [line for line in ax.get_lines() if line.get_gid() == "paper"]
        assert np.allclose(marker.get_xdata(), paper[test])
        assert ax.get_xscale() == "log"
