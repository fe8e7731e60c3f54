import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.mechanism.kinematics import inverse, unit_vectors
from cableloop.mechanism.statics import in_workspace, spring_force, static_actuator_force, static_cable_forces
from tests.conftest import MECHS
from tests.mechanism.helpers import workspace_points


def direct(mech, p, fe):
    """Eqs. 3 and 5 stacked and solved as one 2n×2n system (no Eq. 6/7 algebra)."""
    sa, sb, _, _ = unit_vectors(mech, p)
    fs = spring_force(mech, inverse(mech, p)[0])
    n = mech.n
    A = np.block([[sa, sb], [np.eye(n), np.eye(n)]])
    x = np.linalg.solve(A, np.concatenate([fe, fs / 2]))
    return x[:n], x[n:]


@settings(max_examples=80, deadline=None)
@given(name=st.sampled_from(sorted(MECHS)), seed=st.integers(0, 10_000))
def test_static_forces_against_direct_solve(name, seed):
    mech = MECHS[name]
    rng = np.random.default_rng(seed)
    p = workspace_points(mech, rng, 1)[0]
    fe = rng.normal(size=mech.d) * 0.1 * mech.fo
    fa, fb = static_cable_forces(mech, p, fe)
    fa2, fb2 = direct(mech, p, fe)
    np.testing.assert_allclose(fa, fa2, rtol=1e-9, atol=1e-9 * mech.fo)
    np.testing.assert_allclose(fb, fb2, rtol=1e-9, atol=1e-9 * mech.fo)
    np.testing.assert_allclose(static_actuator_force(mech, p, fe), fa - fb, atol=1e-12)


def test_reference_forces_are_quarter_preload(mech):
    fa, fb = static_cable_forces(mech, mech.p_ref)
    np.testing.assert_allclose(fa, mech.fo / 4, rtol=1e-12)
    np.testing.assert_allclose(fb, mech.fo / 4, rtol=1e-12)


def test_workspace_contains_centre_lines_planar():
    """Section 5: the static workspace includes the segments joining the side midpoints."""
    for name in ("planar", "planar_k+", "planar_k-"):
        mech = MECHS[name]
        s = np.linspace(-1, 1, 101)[:, None] * mech.size
        assert in_workspace(mech, np.hstack([s, 0 * s]), margin=-1e-9).all()
        assert in_workspace(mech, np.hstack([0 * s, s]), margin=-1e-9).all()


def test_inscribed_sphere_claim_spatial():
    """Section 5 says the inscribed sphere (radius a/√3) is always in the workspace.
    Eqs. 3-7 say otherwise: a sphere of radius 0.5a is, but towards the octahedron's
    edges the boundary lies at ≈0.535a < a/√3 ≈ 0.577a (docs/paper.md)."""
    rng = np.random.default_rng(7)
    u = rng.normal(size=(2000, 3))
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    for name in ("spatial", "spatial_k+", "spatial_k-"):
        mech = MECHS[name]
        assert in_workspace(mech, u * 0.5 * mech.size).all()
        edge = np.array([0.0, 1.0, 1.0]) / np.sqrt(2)
        assert not in_workspace(mech, edge * 0.55 * mech.size)
        assert in_workspace(mech, np.array([1.0, 1, 1]) / np.sqrt(3) * mech.size / np.sqrt(3) * 0.999)


def test_outside_hull_is_outside_workspace(mech):
    assert not in_workspace(mech, np.full(mech.d, 1.2 * mech.size))
