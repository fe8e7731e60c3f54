"""Rigid-cable dynamics (paper section 4, Eqs. 8-11).

Massless springs and free pulleys, frictionless pulleys, inextensible cables:
the state is ``(p, ṗ)``. Everything broadcasts over leading axes so a whole
trajectory is evaluated in one call.
"""

from __future__ import annotations

import numpy as np

from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import inverse, jacobian, kl_pdot, unit_vectors
from cableloop.mechanism.statics import spring_force

__all__ = ["dynamic_cable_forces", "actuator_force", "forward_dynamics", "mass_matrix"]


def _mv(m: np.ndarray, v: np.ndarray) -> np.ndarray:
    return np.einsum("...ij,...j->...i", m, v)


def dynamic_cable_forces(mech: Mechanism, p: np.ndarray, pddot: np.ndarray
                         ) -> tuple[np.ndarray, np.ndarray]:
    """Cable forces ``fa, fb`` (..., n) for acceleration ``p̈`` at ``p`` (Eq. 10).

    ``fa = (E + Sba⁻¹ Sa) fs/2 - Sba⁻¹ Mp p̈``, ``fb = -Sba⁻¹ Sa fs/2 + Sba⁻¹ Mp p̈``
    with ``Sba = Sb - Sa``; satisfies Eq. 5 (``fs = 2fa + 2fb``) and Eq. 9.
    """
    p = np.asarray(p, dtype=float)
    sa, sb, _, _ = unit_vectors(mech, p)
    delta, _ = inverse(mech, p)
    half_fs = 0.5 * spring_force(mech, delta)
    rhs = mech.mp * np.asarray(pddot, dtype=float) - _mv(sa, half_fs)
    fb = np.linalg.solve(sb - sa, rhs[..., None])[..., 0]
    return half_fs - fb, fb


def actuator_force(mech: Mechanism, p: np.ndarray, pdot: np.ndarray, pddot: np.ndarray) -> np.ndarray:
    """Feedforward actuator forces ``fm`` (..., n) in N (Eq. 11).

    ``fm = 1/2 Sba⁻¹ (Sa + Sb) fs - 2 Sba⁻¹ Mp p̈ + Mm (Jl p̈ + Kl ṗ)`` (``Mm = diag(mm_i)``).
    """
    p = np.asarray(p, dtype=float)
    pddot = np.asarray(pddot, dtype=float)
    sa, sb, _, _ = unit_vectors(mech, p)
    delta, _ = inverse(mech, p)
    fs = spring_force(mech, delta)
    rhs = 0.5 * _mv(sa + sb, fs) - 2.0 * mech.mp * pddot
    term = np.linalg.solve(sb - sa, rhs[..., None])[..., 0]
    lmddot = _mv(jacobian(mech, p), pddot) + kl_pdot(mech, p, pdot)
    return term + mech.mm_i * lmddot


def mass_matrix(mech: Mechanism, p: np.ndarray) -> np.ndarray:
    """Generalised mass ``M(p) = mp E + Jlᵀ Mm Jl`` (..., d, d) of the rigid model
    (``Mm = diag(mm_i)``)."""
    jl = jacobian(mech, p)
    return mech.mp * np.eye(mech.d) + np.einsum("...ni,n,...nj->...ij", jl, mech.mm_i, jl)


def forward_dynamics(mech: Mechanism, p: np.ndarray, pdot: np.ndarray, fm: np.ndarray,
                     f_ext: np.ndarray | None = None) -> np.ndarray:
    """``p̈`` (..., d) for actuator forces ``fm`` (the inverse of Eq. 11).

    Eq. 5 and Eq. 8 give ``fa, fb = fs/4 ∓ (Mm l̈m - fm)/2``; Eq. 9 (plus an
    external force ``f_ext`` on the end-effector) then reads
    ``(mp E + Jlᵀ Mm Jl) p̈ = 1/4 (Sa + Sb) fs + 1/2 Sba (Mm Kl ṗ - fm) + f_ext``.
    """
    p = np.asarray(p, dtype=float)
    sa, sb, _, _ = unit_vectors(mech, p)
    delta, _ = inverse(mech, p)
    fs = spring_force(mech, delta)
    rhs = 0.25 * _mv(sa + sb, fs) + 0.5 * _mv(sb - sa, mech.mm_i * kl_pdot(mech, p, pdot) - np.asarray(fm))
    if f_ext is not None:
        rhs = rhs + f_ext
    return np.linalg.solve(mass_matrix(mech, p), rhs[..., None])[..., 0]
