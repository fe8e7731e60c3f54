"""Single-pose model for the real-time loop: Eqs. 1-2, 10, 11 and the rigid
forward dynamics at one point, numba-compiled.

The vectorised functions of :mod:`cableloop.mechanism.kinematics` and
:mod:`cableloop.mechanism.dynamics` are the reference (tested against finite
differences and the paper's equations); their numpy overhead is tens of µs
per call at a single pose, too much for a 1 kHz cycle. These kernels compute
the same quantities in a few µs; ``tests/mechanism/test_fast.py`` checks them
against the reference at random poses.

The compiled kernels (``k_*``) are public for other kernels to call (the
controller's EKF and control law): ``k_measure`` (Eqs. 1-2 and their Jacobian),
``k_terms`` (Eqs. 10-11 for a motion), ``k_forward_accel`` (Eq. 11 solved for
``p̈``). Each takes the pose-independent arrays first: ``*PointModel.geometry,
*PointModel.params``.

Conventions as in :mod:`mechanism.kinematics`: ``Sa, Sb`` (d, n) have the unit
vectors ``sa_i = (a_i - p)/|a_i - p|`` as columns; ``Sba = Sb - Sa``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cableloop._jit import njit
from cableloop.mechanism.geometry import Mechanism

__all__ = ["PointModel", "PoseTerms", "k_mat", "k_mv", "k_inv", "k_units", "k_kl_pdot", "k_terms", "k_forward_accel",
           "k_measure", "k_friction", "FRICTION_SPEED", "friction_table"]

FRICTION_SPEED = 1e-3
"""m/s, the carriage speed over which Coulomb friction changes sign (``tanh(l̇m / v_s)``)"""


def friction_table(coulomb: float | tuple[float, ...] | np.ndarray, viscous: float | tuple[float, ...] | np.ndarray,
                   n: int) -> np.ndarray:
    """``fr`` (2, n) of :func:`k_friction` from per-carriage (or common) Coulomb (N) and viscous
    (N·s/m) friction."""
    return np.ascontiguousarray(np.vstack([np.broadcast_to(np.asarray(coulomb, dtype=float), (n,)),
                                           np.broadcast_to(np.asarray(viscous, dtype=float), (n,))]))


# Small dense linear algebra by hand: numba's ``@``/``np.linalg`` call BLAS/LAPACK,
# whose per-call overhead and code footprint dominate at d ≤ 3 and 2d ≤ 6 (and grow
# when the caches are cold, as they are in a control loop sharing the core).


@njit(cache=True)
def k_mat(A, B):
    """A @ B (either may be a transposed view: ``k_mat(A, B.T)`` is A Bᵀ)."""
    n, m = A.shape
    q = B.shape[1]
    C = np.zeros((n, q))
    for i in range(n):
        for k in range(m):
            a = A[i, k]
            for j in range(q):
                C[i, j] += a * B[k, j]
    return C


@njit(cache=True)
def k_mv(A, v):
    """A @ v."""
    n, m = A.shape
    out = np.empty(n)
    for i in range(n):
        acc = 0.0
        for k in range(m):
            acc += A[i, k] * v[k]
        out[i] = acc
    return out


@njit(cache=True)
def k_inv(M):
    """M⁻¹ by Gauss-Jordan elimination with partial pivoting; all NaN if M is singular
    (downstream checks see a non-finite result, nothing raises inside the cycle)."""
    n = M.shape[0]
    a = M.copy()
    inv = np.eye(n)
    for c in range(n):
        piv = c
        big = abs(a[c, c])
        for r in range(c + 1, n):
            if abs(a[r, c]) > big:
                big, piv = abs(a[r, c]), r
        if not big > 0.0:
            inv[:, :] = np.nan
            return inv
        if piv != c:
            for j in range(n):
                a[c, j], a[piv, j] = a[piv, j], a[c, j]
                inv[c, j], inv[piv, j] = inv[piv, j], inv[c, j]
        f = 1.0 / a[c, c]
        for j in range(n):
            a[c, j] *= f
            inv[c, j] *= f
        for r in range(n):
            if r != c:
                g = a[r, c]
                if g != 0.0:
                    for j in range(n):
                        a[r, j] -= g * a[c, j]
                        inv[r, j] -= g * inv[c, j]
    return inv


@njit(cache=True, fastmath=False)
def k_units(A, B, p):
    n, d = A.shape
    Sa = np.empty((d, n))
    Sb = np.empty((d, n))
    La = np.empty(n)
    Lb = np.empty(n)
    for i in range(n):
        sa = 0.0
        sb = 0.0
        for j in range(d):
            sa += (A[i, j] - p[j]) ** 2
            sb += (B[i, j] - p[j]) ** 2
        La[i] = np.sqrt(sa)
        Lb[i] = np.sqrt(sb)
        for j in range(d):
            Sa[j, i] = (A[i, j] - p[j]) / La[i]
            Sb[j, i] = (B[i, j] - p[j]) / Lb[i]
    return Sa, Sb, La, Lb


@njit(cache=True)
def k_kl_pdot(Sa, Sb, La, Lb, pd):
    """``Kl ṗ = -1/2 (Ṡb - Ṡa)ᵀ ṗ`` with ``ṡ = -(ṗ - s sᵀṗ)/L`` (kinematics.kl_pdot)."""
    d, n = Sa.shape
    out = np.empty(n)
    vv = 0.0
    for j in range(d):
        vv += pd[j] * pd[j]
    for i in range(n):
        pa = 0.0
        pb = 0.0
        for j in range(d):
            pa += Sa[j, i] * pd[j]
            pb += Sb[j, i] * pd[j]
        # ṡᵀṗ = -(|ṗ|² - (sᵀṗ)²)/L
        dsa = -(vv - pa * pa) / La[i]
        dsb = -(vv - pb * pb) / Lb[i]
        out[i] = -0.5 * (dsb - dsa)
    return out


@njit(cache=True)
def k_friction(A, B, p, pd, fr):
    """Carriage friction (n,) at the carriage speeds ``l̇m = Jl ṗ`` (Jl = -½ Sbaᵀ):
    ``fr[0, i] tanh(l̇m_i / FRICTION_SPEED) + fr[1, i] l̇m_i`` (Coulomb, viscous; ``fr`` (2, n)),
    the force actuator ``i`` spends on its carriage's friction."""
    Sa, Sb, _, _ = k_units(A, B, p)
    d, n = Sa.shape
    out = np.empty(n)
    for i in range(n):
        v = 0.0
        for j in range(d):
            v += -0.5 * (Sb[j, i] - Sa[j, i]) * pd[j]
        out[i] = fr[0, i] * np.tanh(v / FRICTION_SPEED) + fr[1, i] * v
    return out


@njit(cache=True)
def k_terms(A, B, la0, lb0, mp, mm, fo, k, p, pd, pdd):
    """(fm Eq. 11, fa fb Eq. 10, Bm = ∂fm/∂p̈, lm, δ) at one pose; ``mm``, ``fo``, ``k`` (n,) per
    actuator/loop (``Mm = diag(mm)``). Element by element: at n = d ≤ 3 each array expression
    would be an allocation of its own, and allocating is most of what a vector op costs here."""
    Sa, Sb, La, Lb = k_units(A, B, p)
    n = La.shape[0]
    d = p.shape[0]
    delta = np.empty(n)
    lm = np.empty(n)
    fs = np.empty(n)
    for i in range(n):
        na = La[i] - la0[i]
        nb = Lb[i] - lb0[i]
        delta[i] = 0.25 * (na + nb)
        lm[i] = 0.5 * (nb - na)
        fs[i] = fo[i] + k[i] * delta[i]
    Sba = np.empty((d, n))
    for j in range(d):
        for i in range(n):
            Sba[j, i] = Sb[j, i] - Sa[j, i]
    inv = k_inv(Sba)
    # Eq. 10: fb = Sba⁻¹ (mp p̈ - Sa fs/2), fa = fs/2 - fb
    u = np.empty(d)
    for j in range(d):
        acc = 0.0
        for i in range(n):
            acc += Sa[j, i] * (0.5 * fs[i])
        u[j] = mp * pdd[j] - acc
    fb = k_mv(inv, u)
    fa = np.empty(n)
    for i in range(n):
        fa[i] = 0.5 * fs[i] - fb[i]
    # Eq. 11: fm = Sba⁻¹ (½(Sa + Sb) fs - 2 mp p̈) + mm (Jl p̈ + Kl ṗ), Jl = -½ Sbaᵀ
    for j in range(d):
        acc = 0.0
        for i in range(n):
            acc += (Sa[j, i] + Sb[j, i]) * fs[i]
        u[j] = 0.5 * acc - 2.0 * mp * pdd[j]
    fm = k_mv(inv, u)
    kl = k_kl_pdot(Sa, Sb, La, Lb, pd)
    Bm = np.empty((n, d))
    for i in range(n):
        jp = 0.0
        for j in range(d):
            jp += (-0.5 * Sba[j, i]) * pdd[j]
        fm[i] = fm[i] + mm[i] * (jp + kl[i])
        for j in range(d):
            Bm[i, j] = -2.0 * mp * inv[i, j] + mm[i] * (-0.5 * Sba[j, i])
    return fm, fa, fb, Bm, lm, delta, n


@njit(cache=True)
def k_forward_accel(A, B, la0, lb0, mp, mm, fo, k, p, pd, fm, fext):
    """Rigid forward dynamics (dynamics.forward_dynamics):
    ``(mp E + Jlᵀ Mm Jl) p̈ = ¼(Sa+Sb) fs + ½ Sba (Mm Kl ṗ - fm) + f_ext``, ``Mm = diag(mm)``,
    ``Jl = -½ Sbaᵀ`` (element by element, as :func:`k_terms`)."""
    Sa, Sb, La, Lb = k_units(A, B, p)
    d = p.shape[0]
    n = La.shape[0]
    kl = k_kl_pdot(Sa, Sb, La, Lb, pd)
    fs = np.empty(n)
    for i in range(n):
        fs[i] = fo[i] + k[i] * (0.25 * ((La[i] - la0[i]) + (Lb[i] - lb0[i])))
    M = np.empty((d, d))
    rhs = np.empty(d)
    for r in range(d):
        for c in range(d):
            acc = 0.0
            for i in range(n):
                acc += (-0.5 * (Sb[r, i] - Sa[r, i])) * mm[i] * (-0.5 * (Sb[c, i] - Sa[c, i]))
            M[r, c] = mp + acc if r == c else 0.0 + acc
        s1 = 0.0
        s2 = 0.0
        for i in range(n):
            s1 += (Sa[r, i] + Sb[r, i]) * fs[i]
            s2 += (Sb[r, i] - Sa[r, i]) * (mm[i] * kl[i] - fm[i])
        rhs[r] = 0.25 * s1 + 0.5 * s2 + fext[r]
    return k_mv(k_inv(M), rhs)


@njit(cache=True)
def k_measure(A, B, la0, lb0, p):
    """z = [lm, δ] (2n) and H = ∂z/∂p (2n, d): Jl = -½ Sbaᵀ, Jδ = -¼ (Sa + Sb)ᵀ."""
    Sa, Sb, La, Lb = k_units(A, B, p)
    n = La.shape[0]
    d = p.shape[0]
    z = np.empty(2 * n)
    H = np.empty((2 * n, d))
    for i in range(n):
        na = La[i] - la0[i]
        nb = Lb[i] - lb0[i]
        z[i] = 0.5 * (nb - na)
        z[n + i] = 0.25 * (na + nb)
        for j in range(d):
            H[i, j] = -0.5 * (Sb[j, i] - Sa[j, i])
            H[n + i, j] = -0.25 * (Sa[j, i] + Sb[j, i])
    return z, H


@dataclass(frozen=True)
class PoseTerms:
    """Model quantities at one pose for a planned (or commanded) motion."""

    fm: np.ndarray  # N, actuator forces of Eq. 11
    fa: np.ndarray  # N, cable forces of Eq. 10
    fb: np.ndarray
    Bm: np.ndarray  # (n, d) ∂fm/∂p̈: how a correction of p̈ maps to forces
    lm: np.ndarray  # m, actuator displacements (Eqs. 1-2)
    delta: np.ndarray  # m, spring deformations


class PointModel:
    """The paper's rigid model at one pose, fast enough for every control cycle."""

    def __init__(self, mech: Mechanism) -> None:
        self.mech = mech
        m = mech
        self.geometry = (np.ascontiguousarray(m.a), np.ascontiguousarray(m.b), m.la0.copy(), m.lb0.copy())
        """``(A, B, la0, lb0)``: the kernels' first four arguments (pulleys, reference lengths)"""
        self.params = (float(m.mp), m.mm_i, m.fo_i, m.k_i)
        """``(mp, mm, fo, k)``: the kernels' next four (end-effector mass; per actuator/loop (n,):
        actuator masses, preloads, stiffnesses)"""
        self._zero = np.zeros(m.d)
        # compile now, not in the first control cycle
        self.terms(m.p_ref, self._zero, self._zero)
        self.forward_accel(m.p_ref, self._zero, np.zeros(m.n))
        self.measure(m.p_ref)

    def terms(self, p: np.ndarray, pd: np.ndarray, pdd: np.ndarray) -> PoseTerms:
        fm, fa, fb, Bm, lm, delta, _ = k_terms(*self.geometry, *self.params, np.asarray(p, float),
                                               np.asarray(pd, float), np.asarray(pdd, float))
        return PoseTerms(fm, fa, fb, Bm, lm, delta)

    def forward_accel(self, p: np.ndarray, pd: np.ndarray, fm: np.ndarray,
                      f_ext: np.ndarray | None = None) -> np.ndarray:
        """``p̈`` (d,) under actuator forces ``fm`` (the inverse of Eq. 11)."""
        return k_forward_accel(*self.geometry, *self.params, np.asarray(p, float), np.asarray(pd, float),
                              np.asarray(fm, float), self._zero if f_ext is None else np.asarray(f_ext, float))

    def friction(self, p: np.ndarray, pd: np.ndarray, fr: np.ndarray) -> np.ndarray:
        """Carriage friction (N, n) at ``p, ṗ`` (:func:`k_friction`; ``fr`` (2, n) = [Coulomb, viscous]
        per carriage)."""
        return k_friction(self.geometry[0], self.geometry[1], np.asarray(p, float), np.asarray(pd, float),
                          np.asarray(fr, float))

    def measure(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sensor model: ``z = [lm, δ]`` and its Jacobian ``H`` (2n, d)."""
        return k_measure(*self.geometry, np.asarray(p, float))
