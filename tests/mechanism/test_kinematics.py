import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import forward, inverse, jacobian, kl_matrix, kl_pdot, unit_vectors
from tests.conftest import MECHS
from tests.mechanism.helpers import workspace_points


def test_reference_is_zero(mech):
    delta, lm = inverse(mech, mech.p_ref)
    np.testing.assert_allclose(delta, 0, atol=1e-15)
    np.testing.assert_allclose(lm, 0, atol=1e-15)


def test_eqs_1_2_hold(mech):
    p = workspace_points(mech, np.random.default_rng(0), 20)
    delta, lm = inverse(mech, p)
    la = np.linalg.norm(mech.a - p[:, None], axis=-1)
    lb = np.linalg.norm(mech.b - p[:, None], axis=-1)
    np.testing.assert_allclose(2 * delta - lm, la - mech.la0, atol=1e-14)  # Eq. 1
    np.testing.assert_allclose(2 * delta + lm, lb - mech.lb0, atol=1e-14)  # Eq. 2


def test_jl_against_finite_differences(mech):
    h = 1e-6
    for p in workspace_points(mech, np.random.default_rng(1), 10):
        fd = np.stack([(inverse(mech, p + h * e)[1] - inverse(mech, p - h * e)[1]) / (2 * h)
                       for e in np.eye(mech.d)], axis=1)
        np.testing.assert_allclose(jacobian(mech, p), fd, atol=1e-8)


def test_kl_against_finite_differences(mech):
    """l̈m along p(t) = p0 + v t + ½ a t² by central differences of lm(p(t))."""
    rng = np.random.default_rng(2)
    h = 1e-4
    for p in workspace_points(mech, rng, 10, margin=0.1):
        v, a = rng.normal(size=(2, mech.d)) * mech.size
        path = lambda t: p + v * t + 0.5 * a * t * t  # noqa: E731
        lmdd = (inverse(mech, path(h))[1] - 2 * inverse(mech, path(0))[1] + inverse(mech, path(-h))[1]) / h**2
        model = jacobian(mech, p) @ a + kl_pdot(mech, p, v)
        np.testing.assert_allclose(model, lmdd, rtol=1e-5, atol=1e-6 * mech.size)
        np.testing.assert_allclose(kl_matrix(mech, p, v) @ v, kl_pdot(mech, p, v), atol=1e-12)


def test_vectorised_matches_loop(mech):
    p = workspace_points(mech, np.random.default_rng(3), 7)
    v = np.random.default_rng(4).normal(size=p.shape)
    batch = kl_pdot(mech, p, v)
    for i in range(len(p)):
        np.testing.assert_allclose(batch[i], kl_pdot(mech, p[i], v[i]), atol=1e-14)


def test_unit_vectors_point_to_pulleys(mech):
    p = workspace_points(mech, np.random.default_rng(5), 1)[0]
    sa, sb, la, lb = unit_vectors(mech, p)
    np.testing.assert_allclose(p + (sa * la).T, mech.a, atol=1e-14)
    np.testing.assert_allclose(p + (sb * lb).T, mech.b, atol=1e-14)


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(MECHS)), u=st.lists(st.floats(-0.8, 0.8), min_size=3, max_size=3))
def test_forward_inverts_inverse(name, u):
    mech: Mechanism = MECHS[name]
    p = np.array(u[: mech.d]) * mech.size / np.sqrt(mech.d)
    if not mech.contains(p, margin=0.02 * mech.size):
        return
    _, lm = inverse(mech, p)
    np.testing.assert_allclose(forward(mech, lm), p, atol=1e-10)


def test_forward_batch_matches_forward(mech):
    from cableloop.mechanism.kinematics import forward, forward_batch
    from tests.mechanism.helpers import workspace_points

    rng = np.random.default_rng(11)
    pts = workspace_points(mech, rng, 30)
    _, lm = inverse(mech, pts)
    guess = pts + rng.normal(0, 0.01 * mech.size, pts.shape)
    got = forward_batch(mech, lm, guess)
    np.testing.assert_allclose(got, pts, atol=1e-10)
    for i in range(5):
        np.testing.assert_allclose(got[i], forward(mech, lm[i]), atol=1e-10)
