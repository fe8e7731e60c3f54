"""Single-pose model for the real-time loop: Eqs. 1-2, 10, 11 and the rigid
forward dynamics at one point, numba-compiled.

The vectorised functions of :mod:`mechanism.kinematics` and
:mod:`mechanism.dynamics` are the reference (tested against finite
differences and the paper's equations); their numpy overhead is tens of µs
per call at a single pose, too much for a 1 kHz cycle. These kernels compute
the same quantities in a few µs; ``tests/mechanism/test_fast.py`` checks them
against the reference at random poses.

Conventions as in :mod:`mechanism.kinematics`: ``Sa, Sb`` (d, n) have the unit
vectors ``sa_i = (a_i - p)/|a_i - p|`` as columns; ``Sba = Sb - Sa``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numba import njit

from cableloop.mechanism.geometry import Mechanism

__all__ = ["PointModel", "PoseTerms"]


# Small dense linear algebra by hand: numba's ``@``/``np.linalg`` call BLAS/LAPACK,
# whose per-call overhead and code footprint dominate at d ≤ 3 and 2d ≤ 6 (and grow
# when the caches are cold, as they are in a control loop sharing the core).


@njit(cache=True)
def _mat(A, B):
    """A @ B (either may be a transposed view: ``_mat(A, B.T)`` is A Bᵀ)."""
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
def _mv(A, v):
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
def _inv(M):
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
def _units(A, B, p):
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
def _kl_pdot(Sa, Sb, La, Lb, pd):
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
def _terms(A, B, la0, lb0, mp, mm, fo, k, p, pd, pdd):
    """(fm Eq. 11, fa fb Eq. 10, Bm = ∂fm/∂p̈, lm, δ) at one pose."""
    Sa, Sb, La, Lb = _units(A, B, p)
    n = La.shape[0]
    delta = 0.25 * ((La - la0) + (Lb - lb0))
    lm = 0.5 * ((Lb - lb0) - (La - la0))
    fs = fo + k * delta
    Sba = Sb - Sa
    inv = _inv(Sba)
    # Eq. 10: fb = Sba⁻¹ (mp p̈ - Sa fs/2), fa = fs/2 - fb
    fb = _mv(inv, mp * pdd - _mv(Sa, 0.5 * fs))
    fa = 0.5 * fs - fb
    # Eq. 11: fm = Sba⁻¹ (½(Sa + Sb) fs - 2 mp p̈) + mm (Jl p̈ + Kl ṗ), Jl = -½ Sbaᵀ
    Jl = -0.5 * Sba.T
    fm = _mv(inv, 0.5 * _mv(Sa + Sb, fs) - 2.0 * mp * pdd) + mm * (_mv(Jl, pdd) + _kl_pdot(Sa, Sb, La, Lb, pd))
    Bm = -2.0 * mp * inv + mm * Jl
    return fm, fa, fb, Bm, lm, delta, n


@njit(cache=True)
def _forward_accel(A, B, la0, lb0, mp, mm, fo, k, p, pd, fm, fext):
    """Rigid forward dynamics (dynamics.forward_dynamics):
    ``(mp E + mm JlᵀJl) p̈ = ¼(Sa+Sb) fs + ½ Sba (mm Kl ṗ - fm) + f_ext``."""
    Sa, Sb, La, Lb = _units(A, B, p)
    d = p.shape[0]
    delta = 0.25 * ((La - la0) + (Lb - lb0))
    fs = fo + k * delta
    Sba = Sb - Sa
    Jl = -0.5 * Sba.T
    M = mp * np.eye(d) + mm * _mat(Jl.T, Jl)
    rhs = 0.25 * _mv(Sa + Sb, fs) + 0.5 * _mv(Sba, mm * _kl_pdot(Sa, Sb, La, Lb, pd) - fm) + fext
    return _mv(_inv(M), rhs)


@njit(cache=True)
def _measure(A, B, la0, lb0, p):
    """z = [lm, δ] (2n) and H = ∂z/∂p (2n, d): Jl = -½ Sbaᵀ, Jδ = -¼ (Sa + Sb)ᵀ."""
    Sa, Sb, La, Lb = _units(A, B, p)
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


@njit(cache=True)
def _measure_elastic(A, B, la0, lb0, mp, mm, fo, k, p, pd, fm, kc):
    """z = [lm, δ] with cable compliance: a segment under T is (T - fo/4)/kc longer
    than at the reference, so lm += (fa - fb)/(2kc), δ -= (fa + fb - fo/2)/(4kc),
    with fa, fb of Eq. 10 for the acceleration that ``fm`` produces."""
    z, _ = _measure(A, B, la0, lb0, p)
    acc = _forward_accel(A, B, la0, lb0, mp, mm, fo, k, p, pd, fm, np.zeros(p.shape[0]))
    _, fa, fb, _, _, _, n = _terms(A, B, la0, lb0, mp, mm, fo, k, p, pd, acc)
    for i in range(n):
        z[i] += (fa[i] - fb[i]) / (2.0 * kc)
        z[n + i] -= (fa[i] + fb[i] - 0.5 * fo) / (4.0 * kc)
    return z


@njit(cache=True)
def _ekf_step(A, B, la0, lb0, mp, mm, fo, k, x, P, predict, dt, q, fm, z, valid, r, kc):
    """One EKF cycle in place, in filterpy's ``ExtendedKalmanFilter`` order and forms:

    predict (if ``predict``): ``x = [p + ṗ dt + ½ a dt², ṗ + a dt]`` with ``a`` the rigid forward
    dynamics under ``fm``; ``P = F P Fᵀ + Q`` (constant-velocity ``F``, white-noise
    acceleration ``Q = q [[dt⁴/4, dt³/2], [dt³/2, dt²]] ⊗ I``);
    update with the rows of ``z = [lm, δ]`` whose node is ``valid``:
    ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹``, ``x += K (z - h(x))``,
    ``P = (I - K H) P (I - K H)ᵀ + K R Kᵀ`` (Joseph form). ``h`` is the elastic
    sensor model when ``kc > 0`` (``_measure_elastic``, with the same ``fm``), else
    Eqs. 1-2; ``H = [∂z/∂p, 0]``. ``r``: the 2n measurement variances."""
    d = x.shape[0] // 2
    n = la0.shape[0]
    m2 = 2 * d
    if predict:
        p = x[:d].copy()
        v = x[d:].copy()
        a = _forward_accel(A, B, la0, lb0, mp, mm, fo, k, p, v, fm, np.zeros(d))
        for j in range(d):
            x[j] = p[j] + v[j] * dt + 0.5 * a[j] * dt * dt
            x[d + j] = v[j] + a[j] * dt
        F = np.eye(m2)
        Q = np.zeros((m2, m2))
        for j in range(d):
            F[j, d + j] = dt
            Q[j, j] = q * dt ** 4 / 4.0
            Q[j, d + j] = q * dt ** 3 / 2.0
            Q[d + j, j] = q * dt ** 3 / 2.0
            Q[d + j, d + j] = q * dt * dt
        P[:, :] = _mat(_mat(F, P), F.T) + Q
    rows = 0
    for i in range(n):
        if valid[i]:
            rows += 2
    if rows == 0:
        return
    p = x[:d].copy()
    zf, Hp = _measure(A, B, la0, lb0, p)
    if kc > 0.0:
        zf = _measure_elastic(A, B, la0, lb0, mp, mm, fo, k, p, x[d:].copy(), fm, kc)
    idx = np.empty(rows, dtype=np.int64)
    c = 0
    for i in range(n):  # rows in z's order: the lm rows, then the δ rows
        if valid[i]:
            idx[c] = i
            c += 1
    for i in range(n):
        if valid[i]:
            idx[c] = n + i
            c += 1
    H = np.zeros((rows, m2))
    y = np.empty(rows)
    R = np.zeros((rows, rows))
    for a_ in range(rows):
        q_ = idx[a_]
        for j in range(d):
            H[a_, j] = Hp[q_, j]
        y[a_] = z[q_] - zf[q_]
        R[a_, a_] = r[q_]
    PHT = _mat(P, H.T)
    S = _mat(H, PHT) + R
    K = _mat(PHT, _inv(S))
    x[:] = x + _mv(K, y)
    I_KH = np.eye(m2) - _mat(K, H)
    P[:, :] = _mat(_mat(I_KH, P), I_KH.T) + _mat(_mat(K, R), K.T)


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
        self._g = (np.ascontiguousarray(m.a), np.ascontiguousarray(m.b), m.la0.copy(), m.lb0.copy())
        self._c = (float(m.mp), float(m.mm), float(m.fo), float(m.k))
        self._zero = np.zeros(m.d)
        # compile now, not in the first control cycle
        self.terms(m.p_ref, self._zero, self._zero)
        self.forward_accel(m.p_ref, self._zero, np.zeros(m.n))
        self.measure(m.p_ref)
        self.measure_elastic(m.p_ref, self._zero, np.zeros(m.n), 1.0)
        for kc in (0.0, 1e5):
            self.ekf_step(np.concatenate([m.p_ref, self._zero]), np.eye(2 * m.d) * 1e-6, True, 1e-3, 1.0,
                          np.zeros(m.n), np.zeros(2 * m.n), np.ones(m.n, dtype=np.bool_), np.ones(2 * m.n), kc)

    def terms(self, p: np.ndarray, pd: np.ndarray, pdd: np.ndarray) -> PoseTerms:
        fm, fa, fb, Bm, lm, delta, _ = _terms(*self._g, *self._c, np.asarray(p, float), np.asarray(pd, float),
                                              np.asarray(pdd, float))
        return PoseTerms(fm, fa, fb, Bm, lm, delta)

    def forward_accel(self, p: np.ndarray, pd: np.ndarray, fm: np.ndarray,
                      f_ext: np.ndarray | None = None) -> np.ndarray:
        """``p̈`` (d,) under actuator forces ``fm`` (the inverse of Eq. 11)."""
        return _forward_accel(*self._g, *self._c, np.asarray(p, float), np.asarray(pd, float),
                              np.asarray(fm, float), self._zero if f_ext is None else np.asarray(f_ext, float))

    def measure_elastic(self, p: np.ndarray, pd: np.ndarray, fm: np.ndarray, kc: float) -> np.ndarray:
        """Sensor model with cable compliance ``kc`` (N/m per segment); see ``_measure_elastic``."""
        return _measure_elastic(*self._g, *self._c, np.asarray(p, float), np.asarray(pd, float),
                                np.asarray(fm, float), float(kc))

    def ekf_step(self, x: np.ndarray, P: np.ndarray, predict: bool, dt: float, q: float, fm: np.ndarray,
                 z: np.ndarray, valid: np.ndarray, r: np.ndarray, kc: float) -> None:
        """(Predict +) update of the end-effector EKF in place (see ``_ekf_step``); arrays
        float64 of the right sizes, ``valid`` a bool array (n,) (all False: predict only)."""
        _ekf_step(*self._g, *self._c, x, P, predict, dt, q, fm, z, valid, r, kc)

    def measure(self, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Sensor model: ``z = [lm, δ]`` and its Jacobian ``H`` (2n, d)."""
        return _measure(*self._g, np.asarray(p, float))
