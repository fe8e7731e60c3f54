"""The numpy hull (mechanism/hull.py) against scipy's Qhull on random point sets and queries."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import ConvexHull, Delaunay

from cableloop.mechanism import hull
from tests.conftest import MECHS


@pytest.mark.parametrize("d,k", [(2, 4), (2, 5), (3, 6), (3, 7)])
def test_facets_and_inside_agree_with_qhull(d, k):
    rng = np.random.default_rng(7 * d + k)
    for _ in range(60):
        pts = rng.normal(size=(k, d)) * rng.uniform(0.1, 3.0)
        eq = hull.facets(pts)
        assert eq is not None
        ref = ConvexHull(pts).equations
        # every Qhull facet is one of ours, and every one of ours supports the set
        for row in ref:
            assert np.min(np.max(np.abs(eq - row), axis=1)) < 1e-9, row
        assert np.all(pts @ eq[:, :-1].T + eq[:, -1] <= 1e-9)
        q = rng.normal(size=(400, d)) * 2.0
        dist = np.max(q @ ref[:, :-1].T + ref[:, -1], axis=1)  # > 0 outside
        clear = np.abs(dist) > 1e-9
        want = Delaunay(pts).find_simplex(q) >= 0
        np.testing.assert_array_equal(hull.inside(eq, q)[clear], want[clear])
        margin = 0.05
        np.testing.assert_array_equal(hull.inside(eq, q, margin)[np.abs(dist + margin) > 1e-9],
                                      (dist <= -margin)[np.abs(dist + margin) > 1e-9])


def test_degenerate_points_have_no_hull():
    assert hull.facets(np.array([[0.0, 0.0], [1.0, 1.0], [2.0, 2.0], [-1.0, -1.0]])) is None
    flat = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [1, 1, 0], [2, 3, 0], [-1, 2, 0]], dtype=float)
    assert hull.facets(flat) is None
    assert hull.facets(np.zeros((4, 2))) is None


@pytest.mark.parametrize("name", sorted(MECHS))
def test_mechanism_contains_is_qhulls(name):
    mech = MECHS[name]
    pts = np.vstack([mech.a, mech.b])
    q = np.random.default_rng(1).uniform(-1.5, 1.5, size=(2000, mech.d)) * mech.size
    eq = ConvexHull(pts).equations
    dist = np.max(q @ eq[:, :-1].T + eq[:, -1], axis=1)
    for margin in (0.0, 0.02 * mech.size):
        clear = np.abs(dist + margin) > 1e-9
        np.testing.assert_array_equal(mech.contains(q, margin)[clear], (dist <= -margin)[clear])
