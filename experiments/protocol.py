"""The paper's protocol as data: which tests, grids and cells a reproduction measures, and its sizes.

Shared by the runner (experiments/reproduce.py) and the report (experiments/report.py),
which both read it and never each other's internals. Nothing here runs anything.
"""

from __future__ import annotations

import dataclasses
import json
from typing import Dict, List, Tuple

import numpy as np

from envs.config_util import check_choice, check_positive_int, check_range, fail
from envs.valve.config import SHAPES
from sweeps import bisection

SIZES = ("full", "quick", "tiny")
FILTER_CASES = {"A": (0.0, 0.0), "B": (1.0, 0.0), "C": (1.0, 1.0)}  # (Kalman on, low-pass on), Table 6
# Table 5-6 tests: name -> (perturbation.SCALED_FIELDS index, unit, table, filter case).
TESTS: Dict[str, Tuple[int, str, str, str]] = {
    "location_circle": (0, "m", "table5", "A"),
    "orientation_circle": (1, "deg", "table5", "A"),
    "location_walk": (2, "m/s", "table5", "A"),
    "orientation_walk": (3, "deg/s", "table5", "A"),
    **{f"location_noise_{c}": (4, "m", "table6", c) for c in FILTER_CASES},
    **{f"orientation_noise_{c}": (5, "deg", "table6", c) for c in FILTER_CASES},
}
TEST_GRID = {"location_circle": "location_circle_m", "orientation_circle": "orientation_circle_deg",
             "location_walk": "location_walk_m_s", "orientation_walk": "orientation_walk_deg_s",
             **{f"location_noise_{c}": "location_noise_m" for c in FILTER_CASES},
             **{f"orientation_noise_{c}": "orientation_noise_deg" for c in FILTER_CASES}}
DISTURBANCE_FIELD = {"location_circle_m": "location_circle_amplitude_m",
                     "orientation_circle_deg": "orientation_circle_amplitude_deg",
                     "location_walk_m_s": "location_walk_speed_m_s",
                     "orientation_walk_deg_s": "orientation_walk_speed_deg_s",
                     "location_noise_m": "location_noise_m", "orientation_noise_deg": "orientation_noise_deg"}


def _grid(low: float, high: float, n: int) -> Tuple[float, ...]:
    """n increasing values, geometric from low to high (tolerances span decades)."""
    return tuple(float(f"{v:.4g}") for v in np.geomspace(low, high, n))


@dataclasses.dataclass(frozen=True)
class ReproduceConfig:
    """Sizes of one reproduction; `size` names the preset it came from (see preset())."""

    size: str = "full"
    iterations: int = 2000               # the paper's 2,000 training iterations
    seeds: int = 1024                    # Fig. 6 / Tables 1-4: envs (each its own network, model and
                                         # noise) per shape and cell
    robustness_shapes: Tuple[str, ...] = SHAPES
    deviations: Tuple[float, ...] = (0.0, 0.25, 0.5, 0.75, 1.0)   # Fig. 6; must hold 0 and 0.75
    points_per_round: int = 3            # bisection: grid points per test and round
    # Tables 5-6, sequential (sweeps.bisection.SequentialRule): a point draws bisection_block envs
    # per robustness shape at each look, until its accuracy interval clears the threshold or it
    # has bisection_cap per shape; it decides the wrong side at most bisection_alpha of the time.
    bisection_block: int = 32
    bisection_cap: int = 256
    bisection_alpha: float = 0.05
    batch_envs: int = 960                # every batch of every method runs at this one compiled size (10 blocks of 32 x 3)
    location_circle_m: Tuple[float, ...] = _grid(0.005, 0.2, 15)
    orientation_circle_deg: Tuple[float, ...] = _grid(1.0, 60.0, 15)
    location_walk_m_s: Tuple[float, ...] = _grid(0.005, 0.8, 15)
    orientation_walk_deg_s: Tuple[float, ...] = _grid(0.5, 80.0, 15)
    location_noise_m: Tuple[float, ...] = _grid(0.0005, 0.3, 15)
    orientation_noise_deg: Tuple[float, ...] = _grid(0.1, 60.0, 15)
    accuracy_threshold_pct: float = 95.0  # Tables 5-6's criterion
    tolerance_deg: float = 0.5
    chunk: int = 100
    trace_every: int = 20
    deploy_steps: int = 2000             # Table 8: recorded native-MuJoCo episode length
    deploy_repeats: int = 5
    video_frames: int = 40               # frames per GIF at most (the largest divisor of iterations up to it)
    seed: int = 0
    time_budget_s: float = 0.0           # 0: none; else no batch past each method's first is computed
                                         # after it (wall summed over the processes of a resumed
                                         # reproduction); a rerun with more budget goes on from there

    def __post_init__(self):
        check_choice("size", self.size, SIZES)
        for name in ("iterations", "seeds", "points_per_round", "bisection_block", "bisection_cap", "batch_envs",
                     "chunk", "deploy_steps", "deploy_repeats", "video_frames"):
            check_positive_int(name, getattr(self, name))
        if self.bisection_cap % self.bisection_block:
            fail("bisection_cap", self.bisection_cap,
                 f"must be a multiple of bisection_block={self.bisection_block} (a point's looks are whole blocks)")
        check_range("bisection_alpha", self.bisection_alpha, 0.0, 0.5, low_inclusive=False, high_inclusive=False)
        check_positive_int("trace_every", self.trace_every, minimum=0)
        if self.iterations % min(self.chunk, self.iterations):
            fail("chunk", self.chunk, f"must divide iterations={self.iterations}")
        if self.trace_every and self.chunk % self.trace_every:
            fail("trace_every", self.trace_every, f"must divide chunk={self.chunk}")
        for shape in self.robustness_shapes:
            check_choice("robustness_shapes", shape, SHAPES)
        if 0.0 not in self.deviations or 0.75 not in self.deviations:
            fail("deviations", self.deviations, "must include 0 (default case) and 0.75 (Tables 3-4)")
        for d in self.deviations:
            check_range("deviations", d, 0.0, 1.0)
        for grid in TEST_GRID.values():
            values = getattr(self, grid)
            bisection.start(values, grid)
            if values[0] <= 0:
                fail(grid, values, "must be positive (zero disturbance is the default case)")
        check_range("accuracy_threshold_pct", self.accuracy_threshold_pct, 0.0, 100.0)
        check_range("tolerance_deg", self.tolerance_deg, 0.0, low_inclusive=False)
        check_positive_int("seed", self.seed, minimum=0)
        check_range("time_budget_s", self.time_budget_s, 0.0)

    def to_dict(self) -> dict:
        return json.loads(json.dumps(dataclasses.asdict(self)))

    @classmethod
    def from_dict(cls, data: dict) -> "ReproduceConfig":
        from envs.config_util import from_dict
        return from_dict(cls, data)


def sequential_rule(cfg: ReproduceConfig, target_deg: float) -> bisection.SequentialRule:
    """Tables 5-6's stopping rule for one point, in pooled envs over the robustness shapes: the
    accuracy threshold at `target_deg`, a pass surviving one virtual env at twice the target."""
    shapes = len(cfg.robustness_shapes)
    return bisection.SequentialRule(block=cfg.bisection_block * shapes, cap=cfg.bisection_cap * shapes,
                                    threshold_pct=cfg.accuracy_threshold_pct, target_deg=target_deg,
                                    alpha=cfg.bisection_alpha, virtual_error_deg=2.0 * target_deg)


def preset(size: str, **overrides) -> ReproduceConfig:
    """full: Fig. 6 / Tables 1-4 at 1,024 envs per shape and cell, Tables 5-6 sequential from 32
    to 256 per shape and point, in 960-env batches (native MuJoCo on this 2-core VM: ~100 CPU s
    a NetAIF batch, ~75 a PD or PPO one, so a batch finishes inside a 14-minute process even on
    a third of a core; ~57 batches a method, ~5.5 CPU-hours for NetAIF, one trained mode, PD and
    PPO); quick: 2 CPU cores in a few minutes; tiny: the test's size
    (a few CPU minutes, numbers meaningless)."""
    check_choice("size", size, SIZES)
    if size == "quick":
        # Sized for 2 shared CPU cores: 80-env batches, 2 rounds (~110k env-iterations),
        # robustness on the circle, the paper's hardest shape. One look of 2 envs per point: no
        # point can pass at this size (a pass needs ~150 envs), the report says so.
        base = dict(iterations=500, seeds=2, robustness_shapes=("circle",), deviations=(0.0, 0.5, 0.75, 1.0),
                    points_per_round=1, bisection_block=2, bisection_cap=2, batch_envs=80,
                    location_circle_m=_grid(0.005, 0.2, 3),
                    orientation_circle_deg=_grid(1.0, 60.0, 3), location_walk_m_s=_grid(0.005, 0.8, 3),
                    orientation_walk_deg_s=_grid(0.5, 80.0, 3), location_noise_m=_grid(0.0005, 0.3, 3),
                    orientation_noise_deg=_grid(0.1, 60.0, 3), deploy_steps=1000, deploy_repeats=2)
    elif size == "tiny":
        # Two batches per method, as before the sequential rule: native programs are compiled per
        # process and the shared harness compiles per batch, so each batch more costs CI ~10 s.
        # The driver's other paths (several looks, a look over two batches, filler-only
        # batches, a kill mid-run) are tested on synthetic draws (tests/test_reproduce.py).
        base = dict(iterations=40, seeds=1, robustness_shapes=("square",), deviations=(0.0, 0.75),
                    points_per_round=1, bisection_block=1, bisection_cap=1, batch_envs=32, chunk=20, trace_every=10, location_circle_m=(0.01, 0.1),
                    orientation_circle_deg=(2.0, 20.0), location_walk_m_s=(0.02, 0.2),
                    orientation_walk_deg_s=(2.0, 20.0), location_noise_m=(0.005, 0.05),
                    orientation_noise_deg=(2.0, 20.0), deploy_steps=100, deploy_repeats=1, video_frames=4)
    else:
        base = {}
    return ReproduceConfig(size=size, **{**base, **overrides})


# ----- rows: one env each ------------------------------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Cell:
    """One grid point of one experiment; each shape of it gets `seeds` envs."""

    experiment: str          # "fig6", "table5" or "table6"
    test: str                # fig6: the case ("default", "A", "B", "C"); else a TESTS name
    case: str = "default"
    deviation: float = 0.0
    value: float = 0.0       # disturbance value (test unit)
    grid_index: int = -1
    filter_case: str = "A"
    target_deg: float = 0.0   # 0: the run's own target and direction
    direction: str = "clockwise"


def fig6_cells(cfg: ReproduceConfig) -> List[Cell]:
    cells = [Cell("fig6", "default")]
    cells += [Cell("fig6", case, case=case, deviation=d) for case in ("A", "B", "C") for d in cfg.deviations if d > 0]
    return cells


def test_cell(cfg: ReproduceConfig, test: str, index: int) -> Cell:
    _, _, table, filter_case = TESTS[test]
    return Cell(table, test, value=getattr(cfg, TEST_GRID[test])[index], grid_index=index, filter_case=filter_case)
