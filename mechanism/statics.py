"""Statics (paper section 3, Eqs. 3-7) and the static workspace.

Sign convention (the paper's): ``fe`` in Eq. 3 is the force the cables
exert on the end-effector in equilibrium, ``Sa fa + Sb fb = fe``; an external
load ``f_load`` applied to the end-effector is balanced by ``fe = -f_load``.
"""

from __future__ import annotations

import numpy as np

from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import inverse, unit_vectors

__all__ = ["spring_force", "static_cable_forces", "static_actuator_force", "in_workspace", "workspace_grid"]


def spring_force(mech: Mechanism, delta: np.ndarray) -> np.ndarray:
    """``fs = fo + k δ`` (Eq. 4), in N, per loop."""
    return mech.fo_i + mech.k_i * np.asarray(delta, dtype=float)


def static_cable_forces(mech: Mechanism, p: np.ndarray, fe: np.ndarray | None = None
                        ) -> tuple[np.ndarray, np.ndarray]:
    """Cable forces ``fa, fb`` (..., n) holding the end-effector at ``p``.

    Eq. 7: ``M f = ff`` with ``M = diag(-Mb, Mb)``, ``Mb = Sb - Sa``,
    ``fae = fe - 1/2 Sb fs`` and ``fbe = fe - 1/2 Sa fs`` (Eq. 6), so
    ``-Mb fa = fae`` and ``Mb fb = fbe``.
    """
    p = np.asarray(p, dtype=float)
    sa, sb, _, _ = unit_vectors(mech, p)
    delta, _ = inverse(mech, p)
    fs = spring_force(mech, delta)
    fe_ = np.zeros(p.shape) if fe is None else np.broadcast_to(np.asarray(fe, dtype=float), p.shape)
    mb = sb - sa
    fae = fe_ - 0.5 * np.einsum("...dn,...n->...d", sb, fs)
    fbe = fe_ - 0.5 * np.einsum("...dn,...n->...d", sa, fs)
    fa = np.linalg.solve(-mb, fae[..., None])[..., 0]
    fb = np.linalg.solve(mb, fbe[..., None])[..., 0]
    return fa, fb


def static_actuator_force(mech: Mechanism, p: np.ndarray, fe: np.ndarray | None = None) -> np.ndarray:
    """``fm = fa - fb`` in static equilibrium (section 3), (..., n) N."""
    fa, fb = static_cable_forces(mech, p, fe)
    return fa - fb


def in_workspace(mech: Mechanism, p: np.ndarray, margin: float = 0.0,
                 fe: np.ndarray | None = None) -> np.ndarray:
    """Static workspace: inside the pulleys' hull with every cable force ≥ ``margin`` (N)."""
    p = np.asarray(p, dtype=float)
    inside = mech.contains(p, margin=-1e-9)
    out = np.zeros(p.shape[:-1], dtype=bool)
    if np.any(inside):
        with np.errstate(invalid="ignore", divide="ignore"):  # a point on a pulley: NaN → outside
            fa, fb = static_cable_forces(mech, p[inside], fe)
        out[inside] = np.all(fa >= margin, axis=-1) & np.all(fb >= margin, axis=-1)
    return out


def workspace_grid(mech: Mechanism, n: int = 101, z: float = 0.0, margin: float = 0.0
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """A planar slice (z = ``z`` for the spatial mechanism): grid X, Y and the mask."""
    xs = np.linspace(-mech.size, mech.size, n)
    X, Y = np.meshgrid(xs, xs, indexing="xy")
    pts = np.stack([X, Y], axis=-1) if mech.d == 2 else np.stack([X, Y, np.full_like(X, z)], axis=-1)
    return X, Y, in_workspace(mech, pts, margin)
