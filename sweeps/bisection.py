"""Bisection over a sorted grid for the largest value that still passes a test (Tables 5-6).

The test is assumed monotone: passing at a value means passing at every smaller one. Each
round proposes several grid points inside the open bracket at once, so a caller can
evaluate them (for many searches) in one vectorized batch; k points per round shrink the
bracket by a factor k + 1. Pure Python: it never sees JAX.
"""

from __future__ import annotations

import dataclasses
from typing import Callable, List, Optional, Sequence, Tuple

from envs.config_util import check_positive_int, fail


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
