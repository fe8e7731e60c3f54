"""The real-time single-pose kernels against the vectorised reference model."""

import numpy as np

from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces, forward_dynamics
from cableloop.mechanism.fast import PointModel
from cableloop.mechanism.kinematics import inverse
from tests.mechanism.helpers import workspace_points


def test_terms_match_reference(mech):
    pm = PointModel(mech)
    rng = np.random.default_rng(3)
    for p in workspace_points(mech, rng, 25):
        pd, pdd = rng.normal(0, 0.5, mech.d), rng.normal(0, 5.0, mech.d)
        t = pm.terms(p, pd, pdd)
        np.testing.assert_allclose(t.fm, actuator_force(mech, p, pd, pdd), rtol=1e-10, atol=1e-10)
        fa, fb = dynamic_cable_forces(mech, p, pdd)
        np.testing.assert_allclose(t.fa, fa, rtol=1e-10, atol=1e-10)
        np.testing.assert_allclose(t.fb, fb, rtol=1e-10, atol=1e-10)
        delta, lm = inverse(mech, p)
        np.testing.assert_allclose(t.lm, lm, atol=1e-14)
        np.testing.assert_allclose(t.delta, delta, atol=1e-14)
        # Bm = ∂fm/∂p̈: Eq. 11 is affine in p̈, so one difference per column is exact up to rounding.
        for j in range(mech.d):
            e = np.zeros(mech.d)
            e[j] = 1.0
            col = actuator_force(mech, p, pd, pdd + e) - actuator_force(mech, p, pd, pdd)
            np.testing.assert_allclose(t.Bm[:, j], col, rtol=1e-8, atol=1e-8)


def test_forward_accel_matches_reference_and_inverts_eq11(mech):
    pm = PointModel(mech)
    rng = np.random.default_rng(4)
    for p in workspace_points(mech, rng, 25):
        pd, fm = rng.normal(0, 0.5, mech.d), rng.normal(0, 3.0, mech.n)
        acc = pm.forward_accel(p, pd, fm)
        np.testing.assert_allclose(acc, forward_dynamics(mech, p, pd, fm), rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(pm.terms(p, pd, acc).fm, fm, rtol=1e-9, atol=1e-9)


def test_measurement_jacobian_by_central_differences(mech):
    pm = PointModel(mech)
    rng = np.random.default_rng(5)
    h = 1e-6
    for p in workspace_points(mech, rng, 20):
        z, H = pm.measure(p)
        delta, lm = inverse(mech, p)
        np.testing.assert_allclose(z, np.concatenate([lm, delta]), atol=1e-14)
        for j in range(mech.d):
            e = np.zeros(mech.d)
            e[j] = h
            fd = (pm.measure(p + e)[0] - pm.measure(p - e)[0]) / (2 * h)
            np.testing.assert_allclose(H[:, j], fd, atol=1e-7)


def test_reference_pose_at_rest_closed_form(mech):
    """At the symmetric reference pose, at rest: every cable carries fo/4 (Eq. 5, symmetry), fm = 0."""
    t = PointModel(mech).terms(mech.p_ref, np.zeros(mech.d), np.zeros(mech.d))
    np.testing.assert_allclose(t.fa, np.full(mech.n, mech.fo / 4), rtol=1e-12)
    np.testing.assert_allclose(t.fb, np.full(mech.n, mech.fo / 4), rtol=1e-12)
    np.testing.assert_allclose(t.fm, 0.0, atol=1e-12 * mech.fo)
