"""Grid bisection (sweeps/bisection.py) on synthetic monotone tests with known thresholds."""

import math

import numpy as np
import pytest

from envs.config_util import ConfigError
from sweeps import bisection


@pytest.mark.parametrize("k", [1, 2, 3, 5])
def test_bisection_finds_known_threshold_in_log_rounds(k):
    grid = list(np.round(np.linspace(0.0, 0.3, 31), 4))   # 31 sorted values
    bound = math.ceil(math.log(len(grid) + 1, k + 1))
    for threshold in [-0.01, 0.0, 0.013, 0.1, 0.2999, 0.3, 1.0]:
        calls = []

        def accuracy_ok(values):   # accuracy >= 95% exactly while value <= threshold
            calls.append(list(values))
            accuracy = [99.0 - 10.0 * v if v <= threshold else 94.0 - 100.0 * (v - threshold) for v in values]
            return [a >= 95.0 for a in accuracy]

        bracket, rounds = bisection.bisect(grid, accuracy_ok, points_per_round=k)
        value, text = bisection.result(grid, bracket)
        expected = [g for g in grid if g <= threshold]
        assert value == (expected[-1] if expected else None), (threshold, value)
        assert rounds <= bound and len(calls) == rounds
        assert all(len(c) <= k for c in calls)
        if not expected:
            assert text == "< 0"
        elif expected[-1] == grid[-1]:
            assert text.startswith(">=")


def test_non_monotone_pass_above_a_failure_is_ignored():
    b = bisection.update(bisection.Bracket(-1, 10), [2, 5, 7], [True, False, True])
    assert b == bisection.Bracket(2, 5)


def test_bad_grid_fails_before_anything_runs():
    with pytest.raises(ConfigError, match="'grid'.*strictly increasing"):
        bisection.start([0.1, 0.05])
    with pytest.raises(ConfigError, match="'points_per_round'"):
        bisection.propose(bisection.Bracket(-1, 4), 0)
