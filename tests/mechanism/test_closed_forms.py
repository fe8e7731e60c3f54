"""Every closed form of sections 5-6 against the numerical evaluation of Eqs. 1-11.

The ones found to agree are asserted equal to ~1e-9; the ones found wrong are
asserted to differ, so docs/paper.md (generated from VERDICTS) cannot go stale."""

import math

import numpy as np
import pytest

from cableloop.mechanism.closed_forms import fm_max_paper, natural_frequency_reference_paper, omega_max_paper
from cableloop.mechanism.dynamics import actuator_force
from cableloop.mechanism.frequency import direction_vector, feasible_frequency
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.modes import natural_modes

PLANAR = [(1, 1, 1, 1, 0), (1, 1, 0.5, 1, 0.5), (0.3, 0.3, 0.5, 20, -10), (0.3, 0.25, 0.5, 20, 20),
          (1, 1, 1, 1, -0.5)]
SPATIAL = [(1, 1, 1, 10, 0), (1, 1, 0.5, 10, 3), (0.5, 0.3, 0.5, 20, -10), (0.5, 0.3, 0.5, 20, 20)]


@pytest.mark.parametrize("params", PLANAR)
@pytest.mark.parametrize("d", ["centre", "diagonal"])
def test_planar_omega_max(params, d):
    m = Mechanism.planar(*params)
    num = feasible_frequency(m, direction_vector(m, d), m.size).omega_max
    assert omega_max_paper(m, d, m.size) == pytest.approx(num, rel=1e-9)


@pytest.mark.parametrize("params", PLANAR)
@pytest.mark.parametrize("d", ["centre", "diagonal"])
def test_planar_fm_max_disagrees(params, d):
    m = Mechanism.planar(*params)
    num = feasible_frequency(m, direction_vector(m, d), m.size).fm_max
    assert abs(fm_max_paper(m, d, m.size) - num) > 0.02 * num


@pytest.mark.parametrize("params", SPATIAL)
def test_spatial_centre(params):
    m = Mechanism.spatial(*params)
    e, amp = direction_vector(m, "centre"), m.size / math.sqrt(3)
    lim = feasible_frequency(m, e, amp)
    assert omega_max_paper(m, "centre", amp) == pytest.approx(lim.omega_max, rel=1e-9)
    # fm_max as printed = |fm| at the turning point p = A e (ṗ = 0, p̈ = -ω² p).
    p = amp * e
    at_turn = np.abs(actuator_force(m, p, 0 * p, -lim.omega_max**2 * p)).max()
    assert fm_max_paper(m, "centre", amp) == pytest.approx(at_turn, rel=1e-9)
    assert lim.fm_max >= at_turn * (1 - 1e-12)


@pytest.mark.parametrize("params", SPATIAL)
@pytest.mark.parametrize("lam", [0.1, 0.3, 0.55])
def test_spatial_diagonal(params, lam):
    m = Mechanism.spatial(*params)
    lim = feasible_frequency(m, direction_vector(m, "diagonal"), lam * m.size)
    assert omega_max_paper(m, "diagonal", lam * m.size) == pytest.approx(lim.omega_max, rel=1e-9)
    assert fm_max_paper(m, "diagonal", lam * m.size) == pytest.approx(lim.fm_max, rel=1e-9)


@pytest.mark.parametrize("params", PLANAR)
def test_planar_reference_natural_frequency_is_printed_value_squared(params):
    m = Mechanism.planar(*params)
    w = natural_modes(m, m.p_ref).omega
    np.testing.assert_allclose(np.square(w), natural_frequency_reference_paper(m), rtol=1e-12)


@pytest.mark.parametrize("params", SPATIAL)
def test_spatial_reference_natural_frequency(params):
    m = Mechanism.spatial(*params)
    w = natural_modes(m, m.p_ref).omega
    np.testing.assert_allclose(w, math.sqrt(m.fo / (m.mp * m.size)), rtol=1e-12)
    printed = natural_frequency_reference_paper(m)  # a·fo/mp: wrong units
    if m.size == 1.0:  # the paper's normalised a = 1: a·fo/mp = fo/(mp·a) = ω²
        assert printed == pytest.approx(w[0] ** 2)
        return
    assert abs(printed - w[0]) > 0.05 * w[0] and abs(math.sqrt(printed) - w[0]) > 0.05 * w[0]
