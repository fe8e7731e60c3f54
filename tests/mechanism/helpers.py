"""Random poses inside the static workspace, for property tests."""

from __future__ import annotations

import numpy as np

from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.statics import in_workspace


def workspace_points(mech: Mechanism, rng: np.random.Generator, n: int, margin: float = 0.05) -> np.ndarray:
    """``n`` points with every static cable force ≥ margin·fo."""
    out = []
    while len(out) < n:
        p = rng.uniform(-0.9, 0.9, size=(64, mech.d)) * mech.size
        ok = in_workspace(mech, p, margin=margin * mech.fo)
        out.extend(p[ok])
    return np.array(out[:n])
