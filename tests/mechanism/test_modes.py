import dataclasses

import numpy as np
import pytest

from cableloop.errors import WorkspaceError
from cableloop.mechanism.kinematics import unit_vectors
from cableloop.mechanism.modes import frequency_map, g_matrix, natural_modes, rigid_modes
from cableloop.mechanism.statics import static_cable_forces
from tests.mechanism.helpers import workspace_points


def test_g_against_finite_difference(mech):
    """G = ∂g/∂p of g(p) = Sa(p) fa + Sb(p) fb with fa, fb frozen at p0."""
    h = 1e-6
    for p0 in workspace_points(mech, np.random.default_rng(3), 6):
        fa, fb = static_cable_forces(mech, p0)

        def g(p):
            sa, sb, _, _ = unit_vectors(mech, p)
            return sa @ fa + sb @ fb

        fd = np.stack([(g(p0 + h * e) - g(p0 - h * e)) / (2 * h) for e in np.eye(mech.d)], axis=1)
        np.testing.assert_allclose(g_matrix(mech, p0), fd, rtol=1e-6, atol=1e-6 * mech.fo / mech.size)


def test_modes_are_eigenpairs(mech):
    p = workspace_points(mech, np.random.default_rng(4), 1)[0]
    m = natural_modes(mech, p)
    assert list(m.omega) == sorted(m.omega)
    G = g_matrix(mech, p)
    for w, u in zip(m.omega, m.shapes):
        np.testing.assert_allclose(-G @ np.array(u) / mech.mp, w * w * np.array(u), atol=1e-9 * w * w)


def test_rigid_model_reduces_to_paper_model(mech):
    """With mm → 0 and k = 0 the full linearisation equals section 6's."""
    m0 = dataclasses.replace(mech, mm=1e-9, k=0.0)
    p = workspace_points(m0, np.random.default_rng(6), 1)[0]
    np.testing.assert_allclose(rigid_modes(m0, p).omega, natural_modes(m0, p).omega, rtol=1e-5)


def test_outside_workspace_is_an_error(mech):
    with pytest.raises(WorkspaceError):
        natural_modes(mech, np.full(mech.d, 2 * mech.size))


def test_map_matches_pointwise(mech):
    X, Y, om, _ = frequency_map(mech, n=9)
    i, j = 3, 5
    p = np.array([X[i, j], Y[i, j]] + ([0.0] if mech.d == 3 else []))
    np.testing.assert_allclose(om[i, j], natural_modes(mech, p).omega, rtol=1e-9)


def test_force_mode_map(mech):
    """The force-mode map against rigid_modes at grid points, and at the reference (where
    Jlᵀ Jl = E) against the section-6 map times √(mp / (mp + mm)) (an independent relation)."""
    X, Y, om, sh = frequency_map(mech, n=9, model="force")
    _, _, paper, _ = frequency_map(mech, n=9)
    i, j = 3, 5
    p = np.array([X[i, j], Y[i, j]] + ([0.0] if mech.d == 3 else []))
    if np.isfinite(om[i, j]).all():
        np.testing.assert_allclose(om[i, j], rigid_modes(mech, p).omega, rtol=1e-7)
    np.testing.assert_allclose(np.linalg.norm(sh[4, 4], axis=0), 1.0)
    ratio = np.sqrt(mech.mp / (mech.mp + mech.mm))
    np.testing.assert_allclose(om[4, 4], paper[4, 4] * ratio, rtol=1e-5)  # the centre of the 9×9 grid
    with pytest.raises(ValueError, match="model 'x'"):
        frequency_map(mech, n=3, model="x")
