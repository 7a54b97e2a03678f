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


# ----- the sequential rule (SequentialRule): its stated wrong-side rate, on synthetic draws ---------
RULE = bisection.SequentialRule()                      # 32 per shape x 3 shapes, cap 256 per shape
NAIVE = bisection.SequentialRule(virtual_error_deg=0.0, bonferroni=False)  # a plain 95% t interval
THETA = RULE.threshold_error_deg   # 2.25 deg: accuracy 95%
REPLICATES = 400


@pytest.fixture(scope="module")
def check():
    """Wrong-side rates of the rule and the naive rule on every CHECK_CASES case (400 each)."""
    return bisection.operating_check(RULE, REPLICATES)


def _gamma(seed, shape, mean_deg):
    return bisection.synthetic_errors(np.random.default_rng(seed), "gamma", shape, mean_deg, (REPLICATES, RULE.cap))


def test_the_synthetic_draws_have_the_stated_mean():
    rng = np.random.default_rng(0)
    for kind, parameter in (("gamma", 0.3), ("gamma", 3.0), ("failures", 0.02), ("failures", 0.03)):
        errors = bisection.synthetic_errors(rng, kind, parameter, 2.5, (200, 2000))
        assert abs(errors.mean() - 2.5) < 0.05, (kind, parameter, errors.mean())
    failures = bisection.synthetic_errors(rng, "failures", 0.02, 2.5, (200, 2000))
    assert abs(np.mean(failures >= 45.0) - 0.02) < 0.002 and failures.max() <= 90.0


def test_the_rule_decides_the_wrong_side_at_most_alpha(check):
    """Means 5-20% either side of the line; gamma errors from skewed to near-symmetric, and a
    1-3% chance of a 45-90 deg failure: a pass below 95% or a fail at or above it in at most
    alpha of 400 replicates each (measured: at most 1.5%)."""
    for row in check:
        assert row["rule"] <= RULE.alpha, row
    assert len(check) == len(bisection.CHECK_CASES) == 18


def test_the_naive_rule_is_fooled_by_rare_huge_failures(check):
    """The check can fail: a 1-3% chance of a 45-90 deg error hides from 96 envs often enough
    that a plain t interval passes means above the line 18-40% of the time."""
    fooled = [row["naive"] for row in check if row["kind"] == "failures" and row["factor"] > 1]
    assert len(fooled) == 4 and min(fooled) > 3 * RULE.alpha, fooled


def test_the_naive_rule_is_fooled_by_repeated_looks_on_plain_gamma_draws(check):
    """Without Bonferroni, eight looks at 95% each pass a mean 5% above the line too often."""
    (row,) = [r for r in check if (r["kind"], r["parameter"], r["factor"]) == ("gamma", 0.3, 1.05)]
    assert row["naive"] > 1.5 * RULE.alpha and row["rule"] <= RULE.alpha


def test_points_far_from_the_line_stop_early_and_near_it_run_to_the_cap():
    clear_pass, _ = RULE.replay(_gamma(11, 1.0, 0.2))           # 99.6% accuracy
    clear_fail, used_fail = RULE.replay(_gamma(12, 1.0, 10.0))   # 77.8%
    near, used_near = RULE.replay(_gamma(13, 1.0, THETA))       # exactly 95%
    assert (clear_pass == "pass").all() and (clear_fail == "fail").all()
    assert (used_fail == RULE.block).all()                      # one block decides a clear failure
    assert RULE.min_pass_n() == 2 * RULE.block                  # a pass needs the virtual env outvoted
    assert (near == "undecided").mean() > 0.9 and (used_near[near == "undecided"] == RULE.cap).all()


def test_judge_reads_one_point_as_replay_does():
    rows = np.concatenate([_gamma(21, 1.0, 0.5)[:3], _gamma(22, 1.0, THETA)[:3], _gamma(23, 1.0, 6.0)[:3]])
    decisions, used = RULE.replay(rows)
    assert set(decisions) == {"pass", "undecided", "fail"}
    for row, decision, n in zip(rows, decisions, used):
        judgement = RULE.judge(row[:n])
        assert judgement.n == n and judgement.decision == decision
        assert judgement.low_pct < judgement.accuracy_pct < judgement.high_pct
        np.testing.assert_allclose(judgement.accuracy_pct, 100 * (1 - row[:n].mean() / 45.0))
    small = RULE.judge(rows[0, :1])                              # one env: no interval yet
    assert small.decision == "open" and small.high_pct == math.inf


def test_a_wrong_rule_fails_naming_the_field():
    with pytest.raises(ConfigError, match="'cap' = 100.*multiple of block=32"):
        bisection.SequentialRule(block=32, cap=100)
    with pytest.raises(ConfigError, match="'alpha' = 0.7"):
        bisection.SequentialRule(alpha=0.7)


# ----- many searches, each point sequential (next_look / record) ------------------------------------
def _run_searches(true_accuracy, grids, rng, points_per_round=3):
    """Drives sequential searches to the end on synthetic errors: a level's envs have mean
    error 45 (1 - true_accuracy(search, value) / 100), gamma distributed."""
    state, looks = bisection.sequential_start(grids), 0
    while True:
        state, wanted = bisection.next_look(state, points_per_round)
        if not wanted:
            return state, looks
        looks += 1
        errors = {}
        for p in wanted:
            mean = 45.0 * (1 - true_accuracy(p.search, grids[p.search][p.index]) / 100.0)
            errors[(p.search, p.index)] = rng.gamma(1.0, mean, RULE.block)
        state = bisection.record(state, RULE, errors, {key: 1.0 for key in errors})


def test_sequential_searches_find_known_levels_with_fewer_envs_than_a_fixed_cap():
    grid = list(np.geomspace(0.01, 1.0, 15))
    cliffs = {"a": 0.05, "b": 0.3, "none": 0.001, "all": 10.0}
    # Accuracy 99% below each search's cliff, 80% above it: every point is far from the line.
    state, looks = _run_searches(lambda s, v: 99.0 if v <= cliffs[s] else 80.0, {s: grid for s in cliffs},
                                 np.random.default_rng(3))
    assert state.done
    for name, cliff in cliffs.items():
        expected = [g for g in grid if g <= cliff]
        assert bisection.result(grid, state.brackets[name])[0] == (expected[-1] if expected else None), name
    records = [p.record() for p in state.points]
    assert all(r["decision"] in ("pass", "fail", "moot") for r in records)
    assert all(r["n"] in (RULE.block, 2 * RULE.block) for r in records if r["decision"] != "moot")
    assert sum(r["n"] for r in records) < 0.3 * len(records) * RULE.cap
    assert all(r["cpu_s"] == r["looks"] for r in records)       # one CPU second per look, summed
    assert looks <= 2 * 3                                       # two rounds of at most two looks


def test_an_undecided_point_counts_as_not_passing_and_moot_points_stop():
    grid = [1.0, 2.0, 3.0]
    # One round holds all three levels: 1 passes, 3 fails at once, 2 sits on the line and runs
    # to the cap undecided, which the bracket reads as a failure.
    state, _ = _run_searches(lambda s, v: {1.0: 99.0, 2.0: 95.0, 3.0: 70.0}[v], {"t": grid},
                             np.random.default_rng(4))
    by_index = {p.index: p for p in state.points}
    assert by_index[0].decision == "pass" and by_index[2].decision == "fail"
    assert by_index[1].decision == "undecided" and by_index[1].record()["n"] == RULE.cap
    assert by_index[1].record()["distinct"] == RULE.cap          # gamma draws: every env its own
    # A point fed copies of one episode per shape says so: n envs, 3 distinct errors.
    copies = bisection.record(bisection.next_look(bisection.sequential_start({"c": [1.0]}), 1)[0], RULE,
                              {("c", 0): np.tile([0.2, 0.5, 0.9], RULE.block // 3 + 1)[:RULE.block]})
    assert copies.points[0].record()["n"] == RULE.block and copies.points[0].record()["distinct"] == 3
    assert state.brackets["t"] == bisection.Bracket(0, 1)
    # A failure at a lower level makes a still-open higher point of its round moot.
    state = bisection.sequential_start({"t": [1.0, 2.0, 3.0, 4.0]})
    state, wanted = bisection.next_look(state, 2)
    assert [p.index for p in wanted] == [1, 2]
    state = bisection.record(state, RULE, {("t", 1): np.full(RULE.block, 30.0),
                                           ("t", 2): np.random.default_rng(5).gamma(1.0, THETA, RULE.block)})
    assert [p.decision for p in state.points] == ["fail", "moot"]
    stopped = bisection.stop(bisection.next_look(state, 2)[0])
    assert [p.decision for p in stopped.points] == ["fail", "moot", "stopped"]
