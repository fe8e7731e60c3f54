"""Inverse and forward kinematics (paper section 2, Eqs. 1-2, Jl, Kl).

All functions broadcast over leading axes: ``p`` has shape ``(..., d)``.
Matrices ``Sa``, ``Sb`` have the unit vectors ``sa_i``, ``sb_i`` as columns,
shape ``(..., d, n)``.
"""

from __future__ import annotations

import numpy as np

from cableloop.errors import WorkspaceError
from cableloop.mechanism.geometry import Mechanism

__all__ = ["unit_vectors", "inverse", "jacobian", "kl_pdot", "kl_matrix", "forward", "forward_batch"]


def unit_vectors(mech: Mechanism, p: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """``Sa, Sb`` (..., d, n) and lengths ``|PA_i|, |PB_i|`` (..., n).

    ``sa_i = (a_i - p)/||a_i - p||``, ``sb_i = (b_i - p)/||b_i - p||``.
    """
    p = np.asarray(p, dtype=float)
    va = mech.a - p[..., None, :]  # (..., n, d)
    vb = mech.b - p[..., None, :]
    la = np.linalg.norm(va, axis=-1)
    lb = np.linalg.norm(vb, axis=-1)
    sa = np.swapaxes(va / la[..., None], -1, -2)
    sb = np.swapaxes(vb / lb[..., None], -1, -2)
    return sa, sb, la, lb


def inverse(mech: Mechanism, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Spring deformations ``δ`` and actuator displacements ``lm`` (m), each (..., n).

    From Eqs. 1-2: ``2δ - lm = na``, ``2δ + lm = nb`` with
    ``na = |PA| - |PoA|``, ``nb = |PB| - |PoB|``, hence
    ``δ = (na + nb)/4`` and ``lm = (nb - na)/2``.
    """
    _, _, la, lb = unit_vectors(mech, p)
    na = la - mech.la0
    nb = lb - mech.lb0
    return 0.25 * (na + nb), 0.5 * (nb - na)


def jacobian(mech: Mechanism, p: np.ndarray) -> np.ndarray:
    """``Jl = -1/2 (Sb - Sa)^T`` (..., n, d): ``l̇m = Jl ṗ``."""
    sa, sb, _, _ = unit_vectors(mech, p)
    return -0.5 * np.swapaxes(sb - sa, -1, -2)


def _sdot(s: np.ndarray, length: np.ndarray, pdot: np.ndarray) -> np.ndarray:
    """Time derivative of the unit vectors (columns of ``s``):
    ``ṡ = -(I - s sᵀ) ṗ / L`` since ``∂s/∂p = -(I - s sᵀ)/L``."""
    proj = np.einsum("...dn,...d->...n", s, pdot)  # sᵀṗ per cable
    return -(pdot[..., :, None] - s * proj[..., None, :]) / length[..., None, :]


def kl_pdot(mech: Mechanism, p: np.ndarray, pdot: np.ndarray) -> np.ndarray:
    """The velocity term ``Kl ṗ`` (..., n) of ``l̈m = Jl p̈ + Kl ṗ``.

    ``Kl ṗ = d(Jl)/dt ṗ = -1/2 (Ṡb - Ṡa)^T ṗ`` (paper: ``Kl = -1/2 [∂(Sb-Sa)^T/∂x ṗ, ...]``).
    """
    pdot = np.asarray(pdot, dtype=float)
    sa, sb, la, lb = unit_vectors(mech, p)
    dsa = _sdot(sa, la, pdot)
    dsb = _sdot(sb, lb, pdot)
    return -0.5 * np.einsum("...dn,...d->...n", dsb - dsa, pdot)


def kl_matrix(mech: Mechanism, p: np.ndarray, pdot: np.ndarray) -> np.ndarray:
    """The paper's ``Kl`` (..., n, d): column ``j`` is ``∂Jl/∂p_j · ṗ``."""
    p = np.asarray(p, dtype=float)
    pdot = np.asarray(pdot, dtype=float)
    sa, sb, la, lb = unit_vectors(mech, p)
    d = mech.d
    cols = []
    for j in range(d):
        # ∂s/∂p_j = -(e_j - s s_j)/L, so ∂(Sb-Sa)^T/∂p_j has rows (∂sb_i/∂p_j - ∂sa_i/∂p_j)^T.
        e = np.zeros(d)
        e[j] = 1.0
        dsa_j = -(e[:, None] - sa * sa[..., j:j + 1, :]) / la[..., None, :]
        dsb_j = -(e[:, None] - sb * sb[..., j:j + 1, :]) / lb[..., None, :]
        cols.append(-0.5 * np.einsum("...dn,...d->...n", dsb_j - dsa_j, pdot))
    return np.stack(cols, axis=-1)


def forward(mech: Mechanism, lm: np.ndarray, p0: np.ndarray | None = None,
            tol: float = 1e-12, max_iter: int = 50) -> np.ndarray:
    """End-effector position ``p`` (d,) from actuator displacements ``lm`` (n,).

    Newton's method on ``lm(p) = lm`` (Eqs. 1-2) with the Jacobian ``Jl``.
    With cables in tension the actuators alone fix ``p`` (n equations, n = d
    unknowns). Raises :class:`WorkspaceError` if it does not converge.
    """
    lm = np.asarray(lm, dtype=float)
    p = np.array(mech.p_ref if p0 is None else p0, dtype=float)
    for _ in range(max_iter):
        _, lm_p = inverse(mech, p)
        r = lm_p - lm
        if np.max(np.abs(r)) < tol:
            return p
        step = np.linalg.solve(jacobian(mech, p), r)
        # Damp steps that would leave the pulleys' hull.
        scale = 1.0
        while scale > 1e-3 and not mech.contains(p - scale * step):
            scale *= 0.5
        p = p - scale * step
    _, lm_p = inverse(mech, p)
    if np.max(np.abs(lm_p - lm)) < 1e-9:
        return p
    raise WorkspaceError(f"forward kinematics did not converge for lm={lm.tolist()}")


def forward_batch(mech: Mechanism, lm: np.ndarray, p0: np.ndarray, tol: float = 1e-12,
                  max_iter: int = 30) -> np.ndarray:
    """:func:`forward` for many readings at once: ``lm`` (m, n), initial guesses ``p0`` (m, d).

    Plain (undamped) Newton, vectorised; rows that do not converge are NaN.
    """
    lm = np.asarray(lm, dtype=float)
    p = np.array(p0, dtype=float)
    for _ in range(max_iter):
        _, lm_p = inverse(mech, p)
        r = lm_p - lm
        if np.all(np.abs(r) < tol):
            break
        p = p - np.linalg.solve(jacobian(mech, p), r[..., None])[..., 0]
    _, lm_p = inverse(mech, p)
    bad = ~np.all(np.abs(lm_p - lm) < 1e-9, axis=-1)
    p[bad] = np.nan
    return p
