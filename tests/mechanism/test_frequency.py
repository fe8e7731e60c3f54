import numpy as np
import pytest

from cableloop.errors import WorkspaceError
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces
from cableloop.mechanism.frequency import default_amplitude, direction_vector, feasible_frequency

CASES = ["centre", "diagonal"]


def min_force_over_period(mech, e, amp, w, n=20001):
    th = np.linspace(0, 2 * np.pi, n)
    p = amp * np.sin(th)[:, None] * e
    fa, fb = dynamic_cable_forces(mech, p, -w * w * p)
    return min(fa.min(), fb.min())


def amplitude(mech, d):
    return default_amplitude(mech, d) if (mech.kind == "planar" or d == "centre") else 0.35 * mech.size


@pytest.mark.parametrize("d", CASES)
def test_omega_max_is_the_tension_boundary(mech, d):
    """Brute force in time: all cables taut just below ω_max, one slack just above."""
    e = direction_vector(mech, d)
    amp = amplitude(mech, d)
    lim = feasible_frequency(mech, e, amp)
    assert min_force_over_period(mech, e, amp, lim.omega_max * (1 - 1e-4)) >= -1e-9 * mech.fo
    assert min_force_over_period(mech, e, amp, lim.omega_max * (1 + 1e-3)) < 0


@pytest.mark.parametrize("d", CASES)
def test_fm_max_against_dense_sampling(mech, d):
    e = direction_vector(mech, d)
    amp = amplitude(mech, d)
    lim = feasible_frequency(mech, e, amp)
    th = np.linspace(0, 2 * np.pi, 200001)
    w = lim.omega_max
    p = amp * np.sin(th)[:, None] * e
    fm = actuator_force(mech, p, amp * w * np.cos(th)[:, None] * e, -w * w * p)
    assert lim.fm_max == pytest.approx(np.abs(fm).max(), rel=1e-7)


def test_margin_lowers_omega(mech):
    e = direction_vector(mech, "centre")
    amp = 0.5 * amplitude(mech, "centre")
    lo = feasible_frequency(mech, e, amp, margin=0.05 * mech.fo).omega_max
    hi = feasible_frequency(mech, e, amp).omega_max
    assert lo < hi
    assert min_force_over_period(mech, e, amp, lo * 0.9999) >= 0.05 * mech.fo - 1e-9


def test_amplitude_leaving_workspace_is_refused(mech):
    with pytest.raises(WorkspaceError, match="amplitude"):
        feasible_frequency(mech, direction_vector(mech, "diagonal"), 1.5 * mech.size)
    with pytest.raises(WorkspaceError, match="direction"):
        direction_vector(mech, "sideways")


def test_the_bracket_refinement_finds_scipys_minimum():
    """The bracket refinement against scipy's bounded Brent on unimodal brackets."""
    from scipy.optimize import minimize_scalar

    from cableloop.mechanism.frequency import _bounded_min

    rng = np.random.default_rng(3)
    for _ in range(40):
        c, k, w = rng.normal(), rng.uniform(0.1, 10.0), rng.uniform(0.01, 0.2)
        f = lambda x: k * (x - c) ** 2 + 0.1 * k * (x - c) ** 4  # noqa: E731
        lo, hi = c - rng.uniform(0.0, w), c + rng.uniform(0.0, w)
        x, fx = _bounded_min(f, lo, hi)
        assert fx == f(x)  # the value at the point returned
        ref = minimize_scalar(f, bounds=(lo, hi), method="bounded", options={"xatol": 1e-12})
        assert abs(x - ref.x) < 1e-7 and fx <= ref.fun + 1e-15
        assert lo <= x <= hi
    # a minimum at the bracket's edge (monotone f) is found at that edge
    x, _ = _bounded_min(lambda x: x, 0.5, 0.7)
    assert abs(x - 0.5) < 1e-11
