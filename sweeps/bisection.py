"""Bisection over a sorted grid for the largest value that still passes a test (Tables 5-6),
and the sequential rule that decides, block by block of envs, whether one grid point passes.

The test is assumed monotone: passing at a value means passing at every smaller one. Each
round proposes several grid points inside the open bracket at once, so a caller can
evaluate them (for many searches) in one vectorized batch; k points per round shrink the
bracket by a factor k + 1. Pure Python and NumPy (SciPy for t quantiles): it never sees JAX,
never runs an env and never reads a file.

The sequential rule (SequentialRule; Tables 5-6's criterion is accuracy >= 95%, accuracy =
100 (1 - mean |final error| / 45 deg), so a point passes when the mean error is at most
theta = 2.25 deg). A point draws its envs in blocks (say 32 per shape) up to a cap (256 per
shape): J = cap / block looks. After each look of n envs it forms an interval of the accuracy:

* its low end is 100 (1 - U / 45), U the one-sided Student-t upper bound of the mean error at
  level alpha / J, computed on the n errors **plus one virtual env at 90 deg** (twice the
  target: a valve turned the whole target the wrong way);
* its high end is 100 (1 - L / 45), L the one-sided Student-t lower bound of the mean error at
  level alpha / J on the n errors alone.

It stops as soon as the interval lies wholly at or above the threshold (**pass**) or wholly
below it (**fail**); at the cap a point whose interval still holds the threshold is
**undecided**, and the bisection counts it as not passing (a tolerated level is claimed only
where it was shown). Stated error rate: **a point decides the wrong side (pass while its true
accuracy is below 95%, or fail while it is at or above) with probability at most alpha = 5%**,
whatever the true mean, for errors within 0-90 deg (tested, not proved: below). Why: Bonferroni over the J looks gives each side at most J x alpha / J
wherever the t bound holds; the t bound alone does not hold for rare huge failures (a 2%
chance of a 45-90 deg error hides from 96 envs 14% of the time, and the t interval of the
envs seen is then tiny), which is what the virtual env guards: a pass must survive one
failure as bad as any the task produces. Lower bounds are not fooled the same way (a large
error widens its own interval). Tested, not proved: operating_check replays the rule on 400
synthetic sequences per case (CHECK_CASES: gamma errors, and 1-3% chances of a 45-90 deg
failure, at means 5-20% either side of the line); tests/test_bisection.py checks the wrong
side is decided at most alpha of the time (measured at 32 to 256 per shape over 3 shapes: at
most 1.75%) and that the naive rule (a plain 95% t interval at every look, no virtual env)
decides it 22-43% of the time on the failure mixtures above the line. The guard's price: at
the cap it moves the pass bound by ~0.4 deg, so points between ~95% and ~96.5% stay undecided.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Callable, List, Mapping, Optional, Sequence, Tuple

import numpy as np

from envs.config_util import check_positive_int, check_range, fail


@dataclasses.dataclass(frozen=True)
class Bracket:
    """Search state over grid indices: `passing` is the largest index known to pass (-1: none
    known), `failing` the smallest known to fail (len(grid): none known). Done when adjacent."""

    passing: int
    failing: int

    @property
    def done(self) -> bool:
        return self.failing - self.passing <= 1


def start(grid: Sequence[float], field: str = "grid") -> Bracket:
    """The open bracket of a grid; `field` names it in errors (e.g. the config field)."""
    if len(grid) == 0:
        fail(field, list(grid), "needs at least one value")
    if any(b <= a for a, b in zip(grid, grid[1:])):
        fail(field, list(grid), "must be strictly increasing")
    return Bracket(-1, len(grid))


def propose(bracket: Bracket, points_per_round: int) -> List[int]:
    """Up to k grid indices strictly inside the bracket, evenly spaced (none when done)."""
    check_positive_int("points_per_round", points_per_round)
    inside = bracket.failing - bracket.passing - 1
    if inside <= 0:
        return []
    k = min(points_per_round, inside)
    # Split the open interval into k + 1 near-equal parts; rounding keeps indices distinct.
    picks = [bracket.passing + round((j + 1) * (inside + 1) / (k + 1)) for j in range(k)]
    return sorted(set(min(max(p, bracket.passing + 1), bracket.failing - 1) for p in picks))


def update(bracket: Bracket, indices: Sequence[int], passed: Sequence[bool]) -> Bracket:
    """The bracket after evaluating `indices`. A pass above a known failure (a non-monotone
    test) is ignored: the smallest failure bounds the answer."""
    failing = min([i for i, ok in zip(indices, passed) if not ok] + [bracket.failing])
    passing = max([i for i, ok in zip(indices, passed) if ok and i < failing] + [bracket.passing])
    passing = min(passing, failing - 1)
    return Bracket(passing, failing)


def result(grid: Sequence[float], bracket: Bracket) -> Tuple[Optional[float], str]:
    """(largest passing value or None, a phrase for a report: 'x', '< grid[0]' or '>= grid[-1]')."""
    if bracket.passing < 0:
        return None, f"< {grid[0]:g}"
    value = grid[bracket.passing]
    return value, (f">= {value:g}" if bracket.passing == len(grid) - 1 else f"{value:g}")


def bisect(grid: Sequence[float], evaluate: Callable[[List[float]], Sequence[bool]],
           points_per_round: int = 3) -> Tuple[Bracket, int]:
    """Runs one search to the end; evaluate(values) -> pass flags, called once per round.

    Returns (final bracket, rounds). Rounds <= ceil(log_{k+1}(len(grid) + 1)).
    """
    bracket, rounds = start(grid), 0
    while not bracket.done:
        indices = propose(bracket, points_per_round)
        bracket = update(bracket, indices, list(evaluate([grid[i] for i in indices])))
        rounds += 1
    return bracket, rounds


# ----- the sequential rule: when one point has seen enough envs (see the module docstring) ---------
@dataclasses.dataclass(frozen=True)
class Judgement:
    """What the rule makes of one point's envs so far: n envs, the point estimate of the
    accuracy, its interval [low_pct, high_pct] (-inf/+inf where a bound needs more envs) and
    the decision: "pass", "fail", "undecided" (at the cap) or "open" (draw another block)."""

    n: int
    accuracy_pct: float
    low_pct: float
    high_pct: float
    decision: str


@dataclasses.dataclass(frozen=True)
class SequentialRule:
    """Stops a point as soon as its accuracy interval clears the threshold, or at the cap.

    Counts are pooled envs (a caller drawing 32 per shape over 3 shapes has block = 96).
    virtual_error_deg: the pass bound's one virtual env (default 2 x target_deg; 0: none);
    bonferroni: split alpha over the looks. Both off is the naive rule (tests only)."""

    block: int = 96
    cap: int = 768
    threshold_pct: float = 95.0
    target_deg: float = 45.0
    alpha: float = 0.05                  # wrong-side rate per point, for any true mean
    virtual_error_deg: float = 90.0
    bonferroni: bool = True

    def __post_init__(self):
        check_positive_int("block", self.block)
        check_positive_int("cap", self.cap)
        if self.cap % self.block:
            fail("cap", self.cap, f"must be a multiple of block={self.block} (the looks are whole blocks)")
        check_range("threshold_pct", self.threshold_pct, 0.0, 100.0, low_inclusive=False, high_inclusive=False)
        check_range("target_deg", self.target_deg, 0.0, low_inclusive=False)
        check_range("alpha", self.alpha, 0.0, 0.5, low_inclusive=False, high_inclusive=False)
        check_range("virtual_error_deg", self.virtual_error_deg, 0.0)

    @property
    def looks(self) -> int:
        return self.cap // self.block

    @property
    def threshold_error_deg(self) -> float:
        """The largest mean |error| that passes (2.25 deg at 95% of 45 deg)."""
        return self.target_deg * (1.0 - self.threshold_pct / 100.0)

    def _quantile(self, df):
        from scipy import stats
        level = self.alpha / self.looks if self.bonferroni else self.alpha
        return stats.t.ppf(1.0 - level, np.maximum(df, 1))

    def interval(self, n, total, total_sq) -> Tuple[np.ndarray, np.ndarray]:
        """(low_pct, high_pct) of the accuracy after n envs whose |errors| sum to `total` and
        whose squares sum to `total_sq` (arrays of one shape [R], or scalars)."""
        n, total, total_sq = (np.asarray(x, np.float64) for x in (n, total, total_sq))
        virtual = 1.0 if self.virtual_error_deg > 0 else 0.0
        upper = self._bound(n + virtual, total + virtual * self.virtual_error_deg,
                            total_sq + virtual * self.virtual_error_deg ** 2, +1.0)
        lower = self._bound(n, total, total_sq, -1.0)
        return 100.0 * (1.0 - upper / self.target_deg), 100.0 * (1.0 - lower / self.target_deg)

    def _bound(self, n, total, total_sq, side: float):
        """One-sided t bound of the mean (side +1 upper, -1 lower); +-inf below 2 envs."""
        with np.errstate(divide="ignore", invalid="ignore"):
            mean = total / n
            variance = np.maximum(total_sq - n * mean * mean, 0.0) / (n - 1.0)
            bound = mean + side * self._quantile(n - 1.0) * np.sqrt(variance / n)
        return np.where(n >= 2, bound, side * np.inf)

    def _decide(self, n, low, high) -> np.ndarray:
        decision = np.full(np.shape(low), "open", dtype=object)
        decision[np.asarray(n) >= self.cap] = "undecided"
        decision[high < self.threshold_pct] = "fail"
        decision[low >= self.threshold_pct] = "pass"
        return decision

    def judge(self, errors_deg: Sequence[float]) -> Judgement:
        """The rule on one point's |final errors| [n] (deg), in any order."""
        errors = np.abs(np.asarray(errors_deg, np.float64))
        if errors.size == 0:
            fail("errors_deg", [], "needs at least one env")
        low, high = self.interval(errors.size, errors.sum(), np.square(errors).sum())
        decision = self._decide(errors.size, np.atleast_1d(low), np.atleast_1d(high))[0]
        accuracy = 100.0 * (1.0 - errors.mean() / self.target_deg)
        return Judgement(int(errors.size), float(accuracy), float(low), float(high), str(decision))

    def replay(self, errors_deg: np.ndarray) -> Tuple[np.ndarray, np.ndarray]:
        """(decision [R], envs used [R]) the rule reaches on R independent sequences of draws
        errors_deg [R, cap] (each row the envs in the order they would be drawn), looking
        after every block exactly as a caller does: the error rate's test, vectorized."""
        errors = np.abs(np.asarray(errors_deg, np.float64))
        if errors.ndim != 2 or errors.shape[1] < self.cap:
            fail("errors_deg", errors.shape, f"must be [R, >= cap={self.cap}]")
        totals, squares = np.cumsum(errors, axis=1), np.cumsum(errors ** 2, axis=1)
        decision = np.full(errors.shape[0], "open", dtype=object)
        used = np.zeros(errors.shape[0], np.int64)
        for look in range(1, self.looks + 1):
            n = look * self.block
            still = decision == "open"
            low, high = self.interval(n, totals[:, n - 1], squares[:, n - 1])
            decision[still] = self._decide(n, low, high)[still]
            used[still] = n
        return decision, used

    def min_pass_n(self) -> Optional[int]:
        """The fewest envs (a look) at which a point can pass at all, every error 0; None: never
        before the cap (the virtual env needs some envs to be outvoted)."""
        for look in range(1, self.looks + 1):
            n = look * self.block
            if self.interval(n, 0.0, 0.0)[0] >= self.threshold_pct:
                return n
        return None


# ----- many searches at once, each point sequential --------------------------------------------------
@dataclasses.dataclass(frozen=True)
class Point:
    """One grid point of one search: its envs' |final errors| so far (in draw order), the CPU
    seconds its share of the batches took, and its decision ("open", "pass", "fail",
    "undecided", "moot": the bracket moved past it before it decided, "stopped": a time
    budget ended the search)."""

    search: str
    index: int
    round: int
    errors_deg: Tuple[float, ...] = ()
    looks: int = 0
    cpu_s: float = 0.0
    judgement: Optional[Judgement] = None
    decision: str = "open"

    def record(self) -> dict:
        """What a report reads (JSON-ready, the errors left out: the results frame holds them).
        distinct: how many of the n errors differ; fewer than n where envs ran the same episode
        (a frozen network on a row with nothing drawn per env), whose copies add no information."""
        j = self.judgement
        return {"search": self.search, "index": self.index, "round": self.round, "n": len(self.errors_deg),
                "distinct": len(set(self.errors_deg)),
                "looks": self.looks, "accuracy_pct": None if j is None else j.accuracy_pct,
                "low_pct": None if j is None or not math.isfinite(j.low_pct) else j.low_pct,
                "high_pct": None if j is None or not math.isfinite(j.high_pct) else j.high_pct,
                "decision": self.decision, "cpu_s": self.cpu_s}


@dataclasses.dataclass(frozen=True)
class Sequential:
    """Every search's bracket and every point it opened, in the order opened."""

    brackets: Mapping[str, Bracket]
    points: Tuple[Point, ...] = ()

    @property
    def done(self) -> bool:
        return all(b.done for b in self.brackets.values()) and not self.open

    @property
    def open(self) -> List[Point]:
        return [p for p in self.points if p.decision == "open"]


def sequential_start(grids: Mapping[str, Sequence[float]]) -> Sequential:
    """The state before anything ran: each search's open bracket over its grid."""
    return Sequential({name: start(grid, name) for name, grid in grids.items()})


def next_look(state: Sequential, points_per_round: int) -> Tuple[Sequential, List[Point]]:
    """(state, the points that need one more block): a search with no open point and an open
    bracket starts its next round of propose()'s points; every open point draws again."""
    points = list(state.points)
    for name, bracket in state.brackets.items():
        if any(p.search == name and p.decision == "open" for p in points):
            continue
        round_no = 1 + max([p.round for p in points if p.search == name], default=0)
        points += [Point(name, index, round_no) for index in propose(bracket, points_per_round)]
    state = dataclasses.replace(state, points=tuple(points))
    return state, state.open


def record(state: Sequential, rule: SequentialRule, errors: Mapping[Tuple[str, int], Sequence[float]],
           cpu_s: Optional[Mapping[Tuple[str, int], float]] = None) -> Sequential:
    """The state after one look: errors[(search, index)] are an open point's new envs. Each
    such point is judged on all its envs; decided points update their bracket (undecided
    counts as not passing); open points the bracket has moved past become "moot"."""
    cpu_s = cpu_s or {}
    points, decided = [], {}
    for p in state.points:
        key = (p.search, p.index)
        if p.decision == "open" and key in errors:
            new = tuple(float(e) for e in np.abs(np.asarray(errors[key], np.float64)))
            judgement = rule.judge(p.errors_deg + new)
            p = dataclasses.replace(p, errors_deg=p.errors_deg + new, looks=p.looks + 1,
                                    cpu_s=p.cpu_s + float(cpu_s.get(key, 0.0)), judgement=judgement,
                                    decision=judgement.decision)
            if p.decision != "open":
                decided.setdefault(p.search, []).append(p)
        points.append(p)
    brackets = dict(state.brackets)
    for name, mine in decided.items():
        brackets[name] = update(brackets[name], [p.index for p in mine], [p.decision == "pass" for p in mine])
    points = [dataclasses.replace(p, decision="moot") if p.decision == "open" and not
              (brackets[p.search].passing < p.index < brackets[p.search].failing) else p for p in points]
    return Sequential(brackets, tuple(points))


def stop(state: Sequential) -> Sequential:
    """The state when a time budget ends the searches: open points become "stopped"."""
    return dataclasses.replace(state, points=tuple(dataclasses.replace(p, decision="stopped")
                                                   if p.decision == "open" else p for p in state.points))


# ----- the rule's operating check on synthetic draws (tests/test_bisection.py, the report) ----------
# (kind, parameter, true mean / threshold): gamma errors of shape k, and rare failures with
# probability p of a 45-90 deg error over small gamma errors, at means 5-20% either side of the line.
CHECK_CASES: Tuple[Tuple[str, float, float], ...] = tuple(
    [("gamma", k, f) for k in (0.3, 1.0, 3.0) for f in (0.8, 0.95, 1.05, 1.2)]
    + [("failures", p, f) for p, f in ((0.01, 1.05), (0.02, 1.05), (0.02, 1.2), (0.02, 0.9), (0.03, 1.05),
                                       (0.03, 0.95))])


def synthetic_errors(rng: np.random.Generator, kind: str, parameter: float, mean_deg: float,
                     size: Tuple[int, int]) -> np.ndarray:
    """|errors| [R, n] with a known mean: kind "gamma" (shape `parameter`), or "failures" (with
    probability `parameter` a failure uniform on 45-90 deg, mean 67.5: the valve stopped short
    or turned the wrong way; else a gamma(1) error whose mean makes the total mean_deg)."""
    if kind == "gamma":
        return rng.gamma(parameter, mean_deg / parameter, size=size)
    if kind != "failures":
        fail("kind", kind, "allowed values are 'gamma', 'failures'")
    small_mean = (mean_deg - parameter * 67.5) / (1 - parameter)
    if small_mean <= 0:
        fail("parameter", parameter, f"failures alone exceed mean_deg={mean_deg}")
    failed = rng.random(size) < parameter
    return np.where(failed, rng.uniform(45.0, 90.0, size), rng.gamma(1.0, small_mean, size))


def wrong_side_rate(rule: SequentialRule, errors_deg: np.ndarray, true_mean_deg: float) -> float:
    """Share of the sequences errors_deg [R, cap] on which the rule decides the wrong side."""
    decision, _ = rule.replay(errors_deg)
    wrong = "pass" if true_mean_deg > rule.threshold_error_deg else "fail"
    return float(np.mean(decision == wrong))


def operating_check(rule: SequentialRule, replicates: int = 400, seed: int = 0) -> List[dict]:
    """The rule's and the naive rule's (a plain t interval at level alpha at every look, no
    virtual env) wrong-side rates on every CHECK_CASES case, `replicates` sequences each:
    [{"kind", "parameter", "factor", "rule", "naive"}]. Deterministic in `seed`."""
    naive = dataclasses.replace(rule, virtual_error_deg=0.0, bonferroni=False)
    rows = []
    for number, (kind, parameter, factor) in enumerate(CHECK_CASES):
        mean = factor * rule.threshold_error_deg
        errors = synthetic_errors(np.random.default_rng(seed + number), kind, parameter, mean, (replicates, rule.cap))
        rows.append({"kind": kind, "parameter": parameter, "factor": factor,
                     "rule": wrong_side_rate(rule, errors, mean), "naive": wrong_side_rate(naive, errors, mean)})
    return rows
