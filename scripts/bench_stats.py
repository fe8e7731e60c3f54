"""How far the benchmark's goal figure can be trusted on a noisy host.

The goal compares two p99s of period error; on this VM both sit where the host's noise
starts (about 1-2 % of periods are hit), so a p99 mostly says whether a loop's share of
hit periods was above or below 1 % in those minutes. These helpers say how well the
rounds resolve the ratio:

- :func:`pooled_ratio`: the goal figure, controller p99 over the better C loop's (floor
  ``RATIO_FLOOR_US``), pooled over rounds;
- :func:`bootstrap_ratio`: its spread when the rounds are resampled (with replacement, the
  same rounds for all loops: a round's loops ran in the same minute);
- :func:`share_over`: the fraction of periods off by more than a threshold, per loop;
- :func:`noisy_rounds`: rounds in which only the controller's p99, or only the better C
  loop's, exceeded the goal, with a two-sided sign test (is one hit more often?).
Pure functions of the per-round period errors (µs); the tests check them on synthetic data.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import asdict, dataclass

import numpy as np

GOAL_RATIO = 1.25  # the goal: controller p99 <= 1.25x the better baseline's
RATIO_FLOOR_US = 1.0  # a spinning C loop's p99 is below the clock's resolution here: ratio against >= 1 µs

Rounds = Sequence[np.ndarray]  # one array of period errors (µs) per round


def ratio(ctrl_p99: float, *floor_p99: float) -> float:
    """Controller p99 over the better C loop's, that floored at ``RATIO_FLOOR_US``."""
    return ctrl_p99 / max(min(floor_p99), RATIO_FLOOR_US)


def _p99(rounds: Rounds, idx: Sequence[int]) -> float:
    return float(np.percentile(np.concatenate([rounds[i] for i in idx]), 99))


def pooled_ratio(ctrl: Rounds, floors: Sequence[Rounds], idx: Sequence[int] | None = None) -> float:
    """The goal figure over the rounds ``idx`` (all by default): periods pooled per loop."""
    idx = range(len(ctrl)) if idx is None else idx
    return ratio(_p99(ctrl, idx), *(_p99(f, idx) for f in floors))


@dataclass(frozen=True)
class Spread:
    """Percentiles of the pooled ratio over ``resamples`` resamplings of the rounds."""

    p2_5: float
    p50: float
    p97_5: float
    resamples: int

    def as_dict(self) -> dict:
        return asdict(self)


def bootstrap_ratio(ctrl: Rounds, floors: Sequence[Rounds], resamples: int = 1000, seed: int = 0) -> Spread:
    """The pooled ratio's spread: rounds drawn with replacement (paired across loops).

    A 95 % interval that straddles ``GOAL_RATIO`` means these rounds cannot tell whether the
    goal holds; one entirely above it, that the controller is worse beyond the host's noise."""
    n = len(ctrl)
    if n == 0 or any(len(f) != n for f in floors):
        raise ValueError(f"bootstrap_ratio: expected the same number of rounds (>= 1) for every loop, got "
                         f"{n} and {[len(f) for f in floors]}")
    rng = np.random.default_rng(seed)
    x = np.array([pooled_ratio(ctrl, floors, rng.integers(0, n, n)) for _ in range(resamples)])
    q = np.percentile(x, [2.5, 50, 97.5])
    return Spread(float(q[0]), float(q[1]), float(q[2]), resamples)


def share_over(rounds: Rounds, threshold_us: float = GOAL_RATIO * RATIO_FLOOR_US) -> float:
    """Fraction of all periods whose error exceeds ``threshold_us`` (p99 <= threshold iff <= ~1 %)."""
    e = np.concatenate(list(rounds)) if len(rounds) else np.empty(0)
    return float(np.mean(e > threshold_us)) if e.size else math.nan


def sign_test_p(a: int, b: int) -> float:
    """Two-sided exact sign test: P(a split at least this uneven | each of a + b rounds a coin flip)."""
    n = a + b
    if n == 0:
        return 1.0
    k = min(a, b)
    tail = sum(math.comb(n, i) for i in range(k + 1)) / 2 ** n
    return min(1.0, 2 * tail)


@dataclass(frozen=True)
class NoisyRounds:
    """Rounds whose p99 exceeded ``GOAL_RATIO``·``RATIO_FLOOR_US``: the controller's only,
    the better C loop's only, both; and the sign test of only-controller against only-floor."""

    controller_only: int
    floor_only: int
    both: int
    sign_test_p: float

    def as_dict(self) -> dict:
        return asdict(self)


def noisy_rounds(ctrl_p99: Sequence[float], floor_p99: Sequence[Sequence[float]]) -> NoisyRounds:
    """Per round: is the controller's p99, the better C loop's p99, over the goal's 1.25 µs?"""
    lim = GOAL_RATIO * RATIO_FLOOR_US
    best = [min(v) for v in zip(*floor_p99)]
    if len(best) != len(ctrl_p99):
        raise ValueError(f"noisy_rounds: {len(ctrl_p99)} controller rounds against {len(best)} floor rounds")
    c = [x > lim for x in ctrl_p99]
    f = [x > lim for x in best]
    co = sum(a and not b for a, b in zip(c, f))
    fo = sum(b and not a for a, b in zip(c, f))
    return NoisyRounds(co, fo, sum(a and b for a, b in zip(c, f)), sign_test_p(co, fo))
