"""Facets of the convex hull of a few points (the 2n pulleys), in numpy.

The workspace checks need the hull of 4 (planar) or 6 (spatial) points; every ``d``-subset
spans a candidate hyperplane and those with all points on one side are the facets. That is
``C(2n, d)`` ≤ 20 planes, against scipy.spatial's Qhull, whose import alone is most of a
short run's start-up. ``tests/mechanism/test_hull.py`` checks it against Qhull.
"""

from __future__ import annotations

from itertools import combinations

import numpy as np

__all__ = ["facets", "inside"]

TOL = 1e-12
"""relative tolerance (of the points' extent) on which side of a plane a point lies"""


def facets(points: np.ndarray) -> np.ndarray | None:
    """Hull facets of ``points`` (k, d), d = 2 or 3, as rows ``[normal, offset]`` (k', d + 1)
    with unit outward normals (``normal·x + offset ≤ 0`` inside, as Qhull's ``equations``); a
    face holding more than d points appears once per d-subset. None when the points span
    fewer than d dimensions (collinear in 2-D, coplanar in 3-D)."""
    pts = np.asarray(points, dtype=float)
    k, d = pts.shape
    centre = pts.mean(axis=0)
    extent = float(np.max(np.linalg.norm(pts - centre, axis=1)))
    if extent == 0.0 or np.linalg.matrix_rank(pts - centre, tol=TOL * extent) < d:
        return None
    eps = TOL * extent
    rows = []
    for idx in combinations(range(k), d):
        q = pts[list(idx)]
        if d == 2:
            t = q[1] - q[0]
            nrm = np.array([t[1], -t[0]])
        else:
            nrm = np.cross(q[1] - q[0], q[2] - q[0])
        length = float(np.linalg.norm(nrm))
        if length <= eps * eps:
            continue  # the subset is itself degenerate
        nrm = nrm / length
        off = -float(nrm @ q[0])
        side = pts @ nrm + off
        if np.all(side <= eps):
            rows.append(np.append(nrm, off))
        elif np.all(side >= -eps):
            rows.append(np.append(-nrm, -off))
    return np.array(rows) if rows else None


def inside(eq: np.ndarray, p: np.ndarray, margin: float = 0.0) -> np.ndarray:
    """True where ``p`` (..., d) lies inside the hull of facets ``eq``, shrunk by ``margin`` (m)."""
    p = np.asarray(p, dtype=float)
    return np.all(p @ eq[:, :-1].T + eq[:, -1] <= -margin, axis=-1)
