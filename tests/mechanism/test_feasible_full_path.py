"""Section 5's ω_max against a brute force over the whole sinusoid path (both sides of the
centre), on a layout that is not point-symmetric: a search over half the path finds a
different, wrong limit there."""

from __future__ import annotations

import numpy as np
import pytest

from cableloop.mechanism.dynamics import dynamic_cable_forces
from cableloop.mechanism.frequency import feasible_frequency
from cableloop.mechanism.geometry import Mechanism


def _skewed() -> Mechanism:
    a = np.array([[0.34, 0.26], [-0.28, 0.31]])
    b = np.array([[-0.30, -0.33], [0.27, -0.29]])
    return Mechanism("planar", a, b, 0.25, 0.5, 20.0, 0.0, 0.3)


def _brute(mech, e, amp, margin, s) -> float:
    """The largest ω with min over ``s`` of Eq. 10 at p = A e s, p̈ = -ω² p above ``margin`` (bisection)."""
    p = amp * s[:, None] * e

    def ok(w):
        fa, fb = dynamic_cable_forces(mech, p, -w * w * p)
        return float(min(fa.min(), fb.min())) >= margin

    lo, hi = 0.0, 1.0
    while ok(hi):
        hi *= 2
        if hi > 1e4:
            return float("inf")
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if ok(mid) else (lo, mid)
    return lo


@pytest.mark.parametrize("angle", np.linspace(0, np.pi, 7)[:-1])
def test_omega_max_is_the_whole_paths_limit(angle):
    mech = _skewed()
    e = np.array([np.cos(angle), np.sin(angle)])
    amp, margin = 0.08, 0.5
    full = _brute(mech, e, amp, margin, np.linspace(-1, 1, 8001))
    got = feasible_frequency(mech, e, amp, margin=margin).omega_max
    assert got == pytest.approx(full, rel=2e-4)


def test_the_layout_tells_the_two_halves_apart():
    """Where the halves differ, the limit comes from the negative one for some direction: a
    half-path search would report a higher, infeasible ω there."""
    mech = _skewed()
    worse_on_negative = 0
    for angle in np.linspace(0, np.pi, 7)[:-1]:
        e = np.array([np.cos(angle), np.sin(angle)])
        pos = _brute(mech, e, 0.08, 0.5, np.linspace(0, 1, 4001))
        full = _brute(mech, e, 0.08, 0.5, np.linspace(-1, 1, 8001))
        worse_on_negative += pos > full * 1.01
    assert worse_on_negative >= 1
