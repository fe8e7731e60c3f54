"""End-effector state estimate from the nodes' feedback: a filterpy EKF.

State ``x = [p, ṗ]`` (2d). Process: the rigid model of the paper driven by the
actuator forces actually commanded over the last period,
``p̈ = f(p, ṗ, fm)`` (inverse of Eq. 11, :meth:`PointModel.forward_accel`; less the
carriages' friction, plus the disturbance estimate b̂ of :func:`ekf_step_kernel`),
integrated over the period to second order; covariance through the constant-velocity
Jacobian with white-noise acceleration ``process_accel``. Measurements
``z = [lm, δ]`` (encoders and spring sensors, 2n values) are nonlinear in
``p`` (Eqs. 1-2): ``lm = (nb - na)/2``, ``δ = (na + nb)/4`` with Jacobian
``[Jl; -¼(Sa + Sb)ᵀ]``. A node whose feedback is missing this cycle simply
contributes no rows (the update uses the rows that arrived).

Cable compliance (``[control] cable_stiffness`` = ``kc`` of one segment,
N/m; 0 = rigid): a segment under tension ``T`` is ``(T - fo/4)/kc`` longer
than at the reference pose (where every cable carries ``fo/4``), so Eqs. 1-2
become ``lm = (nb - na)/2 + (fa - fb)/(2kc)`` and
``δ = (na + nb)/4 - (fa + fb - fo/2)/(4kc)`` with ``fa, fb`` the Eq. 10 forces
for the acceleration the applied forces produce. Plain forward kinematics
ignores this; on stiff cables under load it is the larger error.

Why EKF and not UKF: the measurement model is smooth and its Jacobian is
exact and cheap; a UKF would need 2·2d+1 model evaluations per cycle.

Two backends of the same filter (``[control] estimator``):
- ``filterpy``: filterpy's ``ExtendedKalmanFilter`` (the process model through
  its ``predict_x`` extension point). The reference.
- ``compiled`` (default): the same equations in filterpy's order and forms
  (Joseph-form covariance update) as one numba kernel per cycle
  (:func:`ekf_step_kernel`). filterpy costs 40-170 µs per cycle here,
  most of it numpy call overhead on 6×6 matrices, more than the 150 µs compute
  budget of the 1 kHz loop allows; the kernel takes a few µs.
  ``tests/controller/test_estimator.py`` runs both on the same data and
  requires the same estimate and covariance (to rounding).
"""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

from cableloop._jit import njit
from cableloop.mechanism.fast import PointModel, k_forward_accel, k_friction, k_inv, k_mat, k_measure, k_mv, k_terms
from cableloop.mechanism.geometry import Mechanism

__all__ = ["CableEKF", "EkfStep", "ekf_step_kernel", "measure_elastic", "measure_elastic_kernel"]


@njit(cache=True)
def measure_elastic_kernel(A, B, la0, lb0, mp, mm, fo, k, p, pd, fm, kc, fr):
    """z = [lm, δ] with cable compliance: a segment under T is (T - fo/4)/kc longer
    than at the reference, so lm += (fa - fb)/(2kc), δ -= (fa + fb - fo/2)/(4kc),
    with fa, fb of Eq. 10 for the acceleration that ``fm`` produces less the carriages'
    friction ``fr`` (2, n) spends (the force friction takes never reaches the cables)."""
    z, _ = k_measure(A, B, la0, lb0, p)
    acc = k_forward_accel(A, B, la0, lb0, mp, mm, fo, k, p, pd, fm - k_friction(A, B, p, pd, fr),
                          np.zeros(p.shape[0]))
    _, fa, fb, _, _, _, n = k_terms(A, B, la0, lb0, mp, mm, fo, k, p, pd, acc)
    for i in range(n):
        z[i] += (fa[i] - fb[i]) / (2.0 * kc)
        z[n + i] -= (fa[i] + fb[i] - 0.5 * fo[i]) / (4.0 * kc)
    return z


BIAS_FILTER = 4.0
"""the disturbance estimate's output filter, in multiples of its bandwidth ω_b: with the
integrator it makes a critically damped second-order estimate (natural frequency 2 ω_b), rolling
off at -40 dB/decade above it, so the lightly damped cable mode (600 rad/s on the shipped
configs) is not fed back"""


@njit(cache=True)
def ekf_step_kernel(A, B, la0, lb0, mp, mm, fo, k, x, P, predict, dt, q, fm, z, valid, r, kc, gate, out, bias,
                    bias_gain, fr):
    """One EKF cycle in place, in filterpy's ``ExtendedKalmanFilter`` order and forms:

    predict (if ``predict``): second order, ``x = [p + ṗ dt + (2a₁ + a₂) dt²/6, ṗ + (a₁ + a₂) dt/2]``
    with ``a₁`` the rigid forward dynamics under ``fm`` at the start and ``a₂`` at the first-order
    end state (a first-order step's error, ``½ dt (∂f/∂p ṗ + ∂f/∂ṗ p̈)``, would pass for a
    disturbance); ``P = F P Fᵀ + Q`` (constant-velocity ``F``, white-noise
    acceleration ``Q = q [[dt⁴/4, dt³/2], [dt³/2, dt²]] ⊗ I``);
    update with the rows of ``z = [lm, δ]`` whose node is ``valid``:
    ``S = H P Hᵀ + R``, ``K = P Hᵀ S⁻¹``, ``x += K (z - h(x))``,
    ``P = (I - K H) P (I - K H)ᵀ + K R Kᵀ`` (Joseph form). ``h`` is the elastic
    sensor model when ``kc > 0`` (``measure_elastic_kernel``, with the same ``fm`` and ``fr``), else
    Eqs. 1-2; ``H = [∂z/∂p, 0]``. ``r``: the 2n measurement variances.

    Innovation gate: before the update, each valid node's pair ``y_i = [lm_i, δ_i] - h_i(x)``
    is tested on its own, ``d²_i = y_iᵀ S_i⁻¹ y_i`` with ``S_i`` its 2×2 block of ``S``
    (chi-square, 2 degrees of freedom under the model). A node with ``d²_i > gate`` is not
    fused this cycle: one implausible frame moves nothing, and an encoder that disagrees with
    its spring sensor (a frozen or jumping encoder, a slipping carriage, a broken cable) shows
    as a node that keeps failing. ``out`` (n + 1): ``out[i] = d²_i`` (NaN: no feedback),
    ``out[n]`` the normalised innovation ``yᵀ S⁻¹ y`` of the rows fused (0: none).

    Disturbance estimate ``bias`` (3d, in place: the estimate b̂ in m/s², its integrator, the last
    velocity correction): an acceleration the model does not explain (mass, preload, friction of
    the prototype against the config), added to the predicted acceleration. After an update that
    followed a predict the integrator takes ``bias_gain`` (= ω_b·dt; 0: frozen) times the mean of
    this and the last velocity correction over dt (the mean: nothing at the Nyquist frequency), and
    b̂ follows it through a first-order filter at ``BIAS_FILTER``·ω_b. The carriages' friction
    ``fr`` (2, n) = [Coulomb N, viscous N·s/m] per carriage (``[control] carriage_friction``, ``carriage_viscous``) is
    taken off the applied forces at the carriage speeds of the state (``mechanism.fast.k_friction``).
    """
    d = x.shape[0] // 2
    n = la0.shape[0]
    m2 = 2 * d
    if predict:
        p = x[:d].copy()
        v = x[d:].copy()
        a1 = k_forward_accel(A, B, la0, lb0, mp, mm, fo, k, p, v, fm - k_friction(A, B, p, v, fr),
                             np.zeros(d)) + bias[:d]
        p2, v2 = p + v * dt + 0.5 * a1 * dt * dt, v + a1 * dt
        a2 = k_forward_accel(A, B, la0, lb0, mp, mm, fo, k, p2, v2, fm - k_friction(A, B, p2, v2, fr),
                             np.zeros(d)) + bias[:d]
        for j in range(d):
            x[j] = p[j] + v[j] * dt + (2.0 * a1[j] + a2[j]) * dt * dt / 6.0
            x[d + j] = v[j] + 0.5 * (a1[j] + a2[j]) * dt
        F = np.eye(m2)
        Q = np.zeros((m2, m2))
        for j in range(d):
            F[j, d + j] = dt
            Q[j, j] = q * dt ** 4 / 4.0
            Q[j, d + j] = q * dt ** 3 / 2.0
            Q[d + j, j] = q * dt ** 3 / 2.0
            Q[d + j, d + j] = q * dt * dt
        FPF = k_mat(k_mat(F, P), F.T)
        for a_ in range(m2):  # element by element: numba's slice assignment compiles its shape-error message
            for b_ in range(m2):
                P[a_, b_] = FPF[a_, b_] + Q[a_, b_]
    out[n] = 0.0
    rows = 0
    for i in range(n):
        out[i] = np.nan
        if valid[i]:
            rows += 2
    if rows == 0:
        return
    p = x[:d].copy()
    zf, Hp = k_measure(A, B, la0, lb0, p)
    if kc > 0.0:
        zf = measure_elastic_kernel(A, B, la0, lb0, mp, mm, fo, k, p, x[d:].copy(), fm, kc, fr)
    Pp = P[:d, :d]
    use = np.zeros(n, dtype=np.bool_)
    rows = 0
    for i in range(n):  # the per-node gate on the 2×2 blocks of S = H P Hᵀ + R
        if not valid[i]:
            continue
        hl = Hp[i]
        hd = Hp[n + i]
        s11 = r[i]
        s22 = r[n + i]
        s12 = 0.0
        for a_ in range(d):
            for b_ in range(d):
                s11 += hl[a_] * Pp[a_, b_] * hl[b_]
                s22 += hd[a_] * Pp[a_, b_] * hd[b_]
                s12 += hl[a_] * Pp[a_, b_] * hd[b_]
        y1 = z[i] - zf[i]
        y2 = z[n + i] - zf[n + i]
        det = s11 * s22 - s12 * s12
        d2 = (s22 * y1 * y1 - 2.0 * s12 * y1 * y2 + s11 * y2 * y2) / det
        out[i] = d2
        if d2 <= gate:  # also False for NaN: a non-finite reading is never fused
            use[i] = True
            rows += 2
    if rows == 0:
        return
    idx = np.empty(rows, dtype=np.int64)
    c = 0
    for i in range(n):  # rows in z's order: the lm rows, then the δ rows
        if use[i]:
            idx[c] = i
            c += 1
    for i in range(n):
        if use[i]:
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
    PHT = k_mat(P, H.T)
    S = k_mat(H, PHT) + R
    Si = k_inv(S)
    K = k_mat(PHT, Si)
    Siy = k_mv(Si, y)
    nis = 0.0
    for a_ in range(rows):
        nis += y[a_] * Siy[a_]
    out[n] = nis
    dx = k_mv(K, y)
    for j in range(m2):
        x[j] += dx[j]
    if predict and bias_gain > 0.0:
        for j in range(d):
            step = dx[d + j] / dt
            bias[d + j] += bias_gain * 0.5 * (step + bias[2 * d + j])
            bias[2 * d + j] = step
            bias[j] += BIAS_FILTER * bias_gain * (bias[d + j] - bias[j])
    I_KH = np.eye(m2) - k_mat(K, H)
    J1, J2 = k_mat(k_mat(I_KH, P), I_KH.T), k_mat(k_mat(K, R), K.T)
    for a_ in range(m2):
        for b_ in range(m2):
            P[a_, b_] = J1[a_, b_] + J2[a_, b_]


def measure_elastic(model: PointModel, p: np.ndarray, pd: np.ndarray, fm: np.ndarray, kc: float,
                    friction: np.ndarray | None = None) -> np.ndarray:
    """Sensor model ``z = [lm, δ]`` with cable compliance ``kc`` (N/m per segment) and the carriages'
    friction (2, n) (default none)."""
    fr = np.zeros((2, model.mech.n)) if friction is None else np.asarray(friction, float)
    return measure_elastic_kernel(*model.geometry, *model.params, np.asarray(p, float), np.asarray(pd, float),
                                  np.asarray(fm, float), float(kc), fr)


class EkfStep(NamedTuple):
    """One pending EKF step: the arguments :func:`ekf_step_kernel` takes after the model's
    (state and covariance are the filter's own arrays, updated in place)."""

    x: np.ndarray
    """(2d,) state [p, ṗ]"""
    P: np.ndarray
    """(2d, 2d) covariance"""
    predict: bool
    """predict over ``dt`` first"""
    dt: float
    """s"""
    q: float
    """white-noise acceleration spectral density, (m/s²)²"""
    fm: np.ndarray
    """N, the forces applied over the interval"""
    z: np.ndarray
    """(2n,) [lm, δ] measured"""
    valid: np.ndarray
    """(n,) bool, the nodes whose feedback arrived"""
    r: np.ndarray
    """(2n,) measurement variances"""
    kc: float
    """N/m, cable compliance of one segment (0: rigid)"""
    gate: float
    """chi-square bound (2 dof) of one node's innovation: above it the node is not fused"""
    out: np.ndarray
    """(n + 1,) written by the step: per-node d², then the normalised innovation fused"""
    bias: np.ndarray
    """(3d,) the disturbance estimate's state, b̂ (m/s², in the predict) first; updated in place"""
    bias_gain: float
    """ω_b·dt of the disturbance estimate (0: frozen)"""
    friction: np.ndarray
    """(2, n) the carriages' Coulomb (N) and viscous (N·s/m) friction the model takes off ``fm``"""


class _KernelState:
    """The compiled backend's filter state: the attributes of filterpy's ``ExtendedKalmanFilter``
    that :func:`ekf_step_kernel` reads and writes, without importing filterpy (whose package
    import pulls in scipy.stats and scipy.ndimage: ~0.8 s of every start-up)."""

    def __init__(self, dim_x: int, dim_z: int, model: PointModel, dt: float) -> None:
        self.dim_x, self.dim_z = dim_x, dim_z
        self.model, self.dt = model, dt
        self.x = np.zeros(dim_x)
        self.P = np.eye(dim_x)
        self.R = np.eye(dim_z)
        self.F = np.eye(dim_x)
        self.Q = np.eye(dim_x)
        self.bias = np.zeros(3 * (dim_x // 2))
        self.friction = np.zeros((2, dim_z // 2))


def _filterpy_ekf(dim_x: int, dim_z: int, model: PointModel, dt: float) -> Any:
    """filterpy's EKF with the nonlinear process model (its documented extension point); filterpy
    is imported here, for the ``filterpy`` backend only."""
    from filterpy.kalman import ExtendedKalmanFilter

    class _EKF(ExtendedKalmanFilter):
        x: np.ndarray

        def __init__(self) -> None:
            super().__init__(dim_x, dim_z)
            self.model, self.dt = model, dt
            self.bias = np.zeros(3 * (dim_x // 2))
            self.friction = np.zeros((2, dim_z // 2))

        def predict_x(self, u: np.ndarray | int = 0) -> None:
            d = self.dim_x // 2
            p, v = self.x[:d], self.x[d:]
            fm = np.zeros(d) if isinstance(u, int) else u
            dt, b, fr, m = self.dt, self.bias[:d], self.friction, self.model
            a1 = m.forward_accel(p, v, fm - m.friction(p, v, fr)) + b
            p2, v2 = p + v * dt + 0.5 * a1 * dt ** 2, v + a1 * dt
            a2 = m.forward_accel(p2, v2, fm - m.friction(p2, v2, fr)) + b
            self.x = np.concatenate([p + v * dt + (2 * a1 + a2) * dt ** 2 / 6, v + 0.5 * (a1 + a2) * dt])

    return _EKF()


BACKENDS = ("compiled", "filterpy")

DROPPED_VARIANCE = 1.0
"""m², the variance given to a spring sensor no longer fused (σ = 1 m against readings of mm)"""


class CableEKF:
    """Estimate ``p, ṗ`` (m, m/s) once per control period ``dt``."""

    def __init__(self, mech: Mechanism, dt: float, sigma_lm: float, sigma_delta: float,
                 process_accel: float, model: PointModel | None = None, cable_stiffness: float = 0.0,
                 backend: str = "compiled", gate: float = float("inf"),
                 friction: np.ndarray | tuple[float, float] = (0.0, 0.0)) -> None:
        """``gate``: the innovation gate, a chi-square bound with 2 degrees of freedom on each
        node's ``[lm, δ]`` innovation (``inf``: every reading fused); ``friction``: the carriages'
        Coulomb (N) and viscous (N·s/m) friction in the process model ((2,) common to every carriage,
        or (2, n) per carriage)."""
        if backend not in BACKENDS:
            raise ValueError(f"estimator backend {backend!r}: expected one of {BACKENDS}")
        self.backend = backend
        self.mech, self.dt = mech, dt
        self.kc = cable_stiffness
        self._u = np.zeros(mech.n)
        self.model = model or PointModel(mech)
        d, n = mech.d, mech.n
        self.d, self.n = d, n
        self.kf: Any = (_KernelState if backend == "compiled" else _filterpy_ekf)(2 * d, 2 * n, self.model, dt)
        fr = np.asarray(friction, dtype=float)
        self.kf.friction[:] = fr[:, None] if fr.ndim == 1 else fr
        self.friction = self.kf.friction
        self.kf.x = np.zeros(2 * d)
        self._q = process_accel ** 2
        self._set_dt(dt)
        self._r = np.concatenate([np.full(n, sigma_lm ** 2), np.full(n, sigma_delta ** 2)])
        self.kf.R = np.diag(self._r)
        self._H = np.zeros((2 * n, 2 * d))
        self.initialised = False
        self._pending = False  # compiled: a predict waiting for its update (one kernel call for both)
        self._all = np.ones(n, dtype=bool)
        self._none = np.zeros(n, dtype=bool)
        self._z = np.zeros(2 * n)
        self.gate = float(gate)
        self.innovation = np.full(n + 1, np.nan)
        """after each update: per node ``d²`` (NaN: no feedback), then ``yᵀ S⁻¹ y`` of the rows fused"""
        self._bias = self.kf.bias
        self.bias = self._bias[:d]
        """(d,) m/s², the disturbance estimate (see :func:`ekf_step_kernel`)"""
        self.bias_bandwidth = 0.0
        """rad/s, ω_b of the disturbance estimate (0: frozen)"""
        self._predicted = False
        if backend == "compiled":  # compile (or load) the kernel now, not in the first control cycle
            ekf_step_kernel(*self.model.geometry, *self.model.params, np.concatenate([mech.p_ref, np.zeros(d)]),
                            np.eye(2 * d) * 1e-6, True, dt, self._q, self._u, np.zeros(2 * n), self._all,
                            self._r.copy(), float(self.kc), self.gate, np.zeros(n + 1), np.zeros(3 * d), 0.0,
                            self.friction)

    def reset(self, p: np.ndarray, v: np.ndarray | None = None, sigma_p: float = 1e-3,
              sigma_v: float = 1e-2) -> None:
        d = self.d
        self._pending = False
        self.kf.x = np.concatenate([np.asarray(p, float), np.zeros(d) if v is None else np.asarray(v, float)])
        self.kf.P = np.diag(np.concatenate([np.full(d, sigma_p ** 2), np.full(d, sigma_v ** 2)]))
        self._bias[:] = 0.0
        self.initialised = True

    def reset_bias(self) -> None:
        """Forget the disturbance estimate."""
        self._bias[:] = 0.0

    @property
    def x(self) -> np.ndarray:
        """State ``[p, ṗ]`` (2d)."""
        self._flush()
        return self.kf.x

    @property
    def P(self) -> np.ndarray:
        """State covariance (2d, 2d)."""
        self._flush()
        return self.kf.P

    @property
    def p(self) -> np.ndarray:
        return self.x[: self.d]

    @property
    def v(self) -> np.ndarray:
        return self.x[self.d:]

    def _flush(self) -> None:
        """Run a pending compiled predict on its own (its state is being read before an update)."""
        if self._pending:
            self._pending = False
            ekf_step_kernel(*self.model.geometry, *self.model.params, self.kf.x, self.kf.P, True, self._dt, self._q,
                            self._u, self._z, self._none, self._r, self.kc, self.gate, np.zeros(self.n + 1),
                            self._bias, 0.0, self.friction)

    def _set_dt(self, dt: float) -> None:
        """Constant-velocity Jacobian and white-noise-acceleration Q for a step of ``dt``
        (the compiled kernel builds both from ``dt`` itself)."""
        d = self.d
        self.kf.dt = self._dt = dt
        if self.backend == "compiled":
            return
        self.kf.F = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
        self.kf.Q = self._q * np.block([[dt ** 4 / 4 * np.eye(d), dt ** 3 / 2 * np.eye(d)],
                                        [dt ** 3 / 2 * np.eye(d), dt ** 2 * np.eye(d)]])

    def predict(self, fm: np.ndarray, dt: float | None = None) -> None:
        """Propagate under the forces ``fm`` (N) applied since the last sample, over ``dt``
        (s; default the nominal period). On a real bus ``dt`` is the measured time between
        SYNCs: a late cycle must not be integrated as a short one."""
        self._flush()
        self._u = np.array(fm, dtype=float)  # a copy: the caller may reuse its array
        dt = self.dt if dt is None else dt
        if dt != self._dt:  # exactly: a SYNC interval 1.5 % long, integrated as T, is a 15 µm step at 1 m/s
            self._set_dt(dt)
        if self.backend == "compiled":
            self._pending = True  # done with the update, in one kernel call
            return
        self.kf.predict(u=self._u)
        self._predicted = True

    def update(self, lm: np.ndarray, delta: np.ndarray, valid: np.ndarray | None = None) -> None:
        """Fuse ``lm``, ``δ`` (m, per node); ``valid`` masks nodes whose feedback arrived."""
        if self.backend == "compiled":
            ekf_step_kernel(*self.model.geometry, *self.model.params, *self.kernel_update(lm, delta, valid))
            return
        predicted, self._predicted = self._predicted, False
        z = np.concatenate((lm, delta))
        use = self._gate(z, np.ones(self.n, dtype=bool) if valid is None else np.asarray(valid, dtype=bool))
        if not use.any():
            return
        rows = np.concatenate([use, use])
        r = np.diag(self._r[rows])
        v_prior = self.kf.x[self.d:].copy()
        self.kf.update(z[rows], lambda x: self._jac(x)[rows], lambda x: self._hx(x)[rows], R=r)
        self.innovation[self.n] = float(self.kf.y @ self.kf.SI @ self.kf.y)
        if predicted and self.bias_bandwidth > 0:
            d, g, b = self.d, self.bias_bandwidth * self._dt, self._bias
            step = (self.kf.x[d:] - v_prior) / self._dt
            b[d:2 * d] += g * 0.5 * (step + b[2 * d:])
            b[2 * d:] = step
            b[:d] += BIAS_FILTER * g * (b[d:2 * d] - b[:d])

    def _gate(self, z: np.ndarray, valid: np.ndarray) -> np.ndarray:
        """filterpy backend: the kernel's per-node gate in numpy (which nodes to fuse)."""
        n, x, P = self.n, self.kf.x, self.kf.P
        y = z - self._hx(x)
        H = self._jac(x)
        S = H @ P @ H.T + self.kf.R
        use = np.zeros(n, dtype=bool)
        self.innovation[:] = np.nan
        self.innovation[n] = 0.0
        for i in np.flatnonzero(valid):
            k = [i, n + i]
            d2 = float(y[k] @ np.linalg.solve(S[np.ix_(k, k)], y[k]))
            self.innovation[i] = d2
            use[i] = d2 <= self.gate
        return use

    def reading_d2(self, i: int, lm: float, delta: float) -> tuple[float, float]:
        """Node ``i``'s encoder and spring-sensor readings against the current estimate, each on its
        own (1-dof ``y²/s``, ``s = h P hᵀ + r``): which of the two a failed gate is about. Fair when
        the node's readings were not fused into the estimate (it failed the gate)."""
        x, P, n = self.x, self.P, self.n
        y = np.array([lm, delta]) - self._hx(x)[[i, n + i]]
        H = self._jac(x)[[i, n + i]]
        s = np.einsum("ij,jk,ik->i", H, P, H) + self._r[[i, n + i]]
        return float(y[0] ** 2 / s[0]), float(y[1] ** 2 / s[1])

    def drop_deflection(self, i: int) -> None:
        """Stop fusing node ``i``'s spring sensor (its encoder stays): its variance is set to
        ``DROPPED_VARIANCE``, which leaves it no weight (and no say in the node's gate)."""
        self._flush()
        self._r[self.n + i] = DROPPED_VARIANCE
        self.kf.R = np.diag(self._r)

    @property
    def gated(self) -> np.ndarray:
        """(n,) bool: the nodes whose feedback arrived in the last update but was not fused."""
        d2 = self.innovation[: self.n]
        return ~np.isnan(d2) & ~(d2 <= self.gate)

    def kernel_update(self, lm: np.ndarray, delta: np.ndarray, valid: np.ndarray | None = None) -> EkfStep:
        """Compiled backend: the pending predict and this update as an :class:`EkfStep`, for a
        caller that runs :func:`ekf_step_kernel` inside a larger kernel (``controller.law.
        ekf_and_law``). The filter counts the step as done: the caller must run it."""
        if self.backend != "compiled":
            raise RuntimeError("kernel_update needs the compiled backend")
        z = self._z
        z[: self.n], z[self.n:] = lm, delta
        predict, self._pending = self._pending, False
        mask = self._all if valid is None else np.asarray(valid, dtype=bool)
        return EkfStep(self.kf.x, self.kf.P, predict, self._dt, self._q, self._u, z, mask, self._r, self.kc,
                       self.gate, self.innovation, self._bias, self.bias_bandwidth * self._dt, self.friction)

    def _hx(self, x: np.ndarray) -> np.ndarray:
        if self.kc > 0:
            return measure_elastic(self.model, x[: self.d], x[self.d:], self._u, self.kc, self.friction)
        return self.model.measure(x[: self.d])[0]

    def _jac(self, x: np.ndarray) -> np.ndarray:
        _, H = self.model.measure(x[: self.d])
        self._H[:, : self.d] = H  # ∂z/∂ṗ = 0
        return self._H

