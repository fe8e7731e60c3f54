"""End-effector state estimate from the nodes' feedback: a filterpy EKF.

State ``x = [p, ṗ]`` (2d). Process: the rigid model of the paper driven by the
actuator forces actually commanded over the last period,
``p̈ = f(p, ṗ, fm)`` (inverse of Eq. 11, :meth:`PointModel.forward_accel`),
integrated over the period; covariance through the constant-velocity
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
"""

from __future__ import annotations

import numpy as np
from filterpy.kalman import ExtendedKalmanFilter

from mechanism.fast import PointModel
from mechanism.geometry import Mechanism

__all__ = ["CableEKF"]


class _EKF(ExtendedKalmanFilter):
    """filterpy's EKF with the nonlinear process model (its documented extension point)."""

    def __init__(self, dim_x: int, dim_z: int, model: PointModel, dt: float) -> None:
        super().__init__(dim_x, dim_z)
        self.model, self.dt = model, dt

    def predict_x(self, u: np.ndarray | int = 0) -> None:
        d = self.dim_x // 2
        p, v = self.x[:d], self.x[d:]
        fm = np.zeros(d) if np.isscalar(u) else u
        a = self.model.forward_accel(p, v, fm)
        self.x = np.concatenate([p + v * self.dt + 0.5 * a * self.dt ** 2, v + a * self.dt])


class CableEKF:
    """Estimate ``p, ṗ`` (m, m/s) once per control period ``dt``."""

    def __init__(self, mech: Mechanism, dt: float, sigma_lm: float, sigma_delta: float,
                 process_accel: float, model: PointModel | None = None, cable_stiffness: float = 0.0) -> None:
        self.mech, self.dt = mech, dt
        self.kc = cable_stiffness
        self._u = np.zeros(mech.n)
        self.model = model or PointModel(mech)
        d, n = mech.d, mech.n
        self.d, self.n = d, n
        self.kf = _EKF(2 * d, 2 * n, self.model, dt)
        self.kf.x = np.zeros(2 * d)
        self._q = process_accel ** 2
        self._set_dt(dt)
        self._r = np.concatenate([np.full(n, sigma_lm ** 2), np.full(n, sigma_delta ** 2)])
        self.kf.R = np.diag(self._r)
        self._H = np.zeros((2 * n, 2 * d))
        self.initialised = False

    def reset(self, p: np.ndarray, v: np.ndarray | None = None, sigma_p: float = 1e-3,
              sigma_v: float = 1e-2) -> None:
        d = self.d
        self.kf.x = np.concatenate([np.asarray(p, float), np.zeros(d) if v is None else np.asarray(v, float)])
        self.kf.P = np.diag(np.concatenate([np.full(d, sigma_p ** 2), np.full(d, sigma_v ** 2)]))
        self.initialised = True

    @property
    def p(self) -> np.ndarray:
        return self.kf.x[: self.d]

    @property
    def v(self) -> np.ndarray:
        return self.kf.x[self.d:]

    def _set_dt(self, dt: float) -> None:
        """Constant-velocity Jacobian and white-noise-acceleration Q for a step of ``dt``."""
        d = self.d
        self.kf.dt = self._dt = dt
        self.kf.F = np.block([[np.eye(d), dt * np.eye(d)], [np.zeros((d, d)), np.eye(d)]])
        self.kf.Q = self._q * np.block([[dt ** 4 / 4 * np.eye(d), dt ** 3 / 2 * np.eye(d)],
                                        [dt ** 3 / 2 * np.eye(d), dt ** 2 * np.eye(d)]])

    def predict(self, fm: np.ndarray, dt: float | None = None) -> None:
        """Propagate under the forces ``fm`` (N) applied since the last sample, over ``dt``
        (s; default the nominal period). On a real bus ``dt`` is the measured time between
        SYNCs: a late cycle must not be integrated as a short one."""
        self._u = np.asarray(fm, dtype=float)
        if dt is not None and abs(dt - self._dt) > 0.02 * self.dt:
            self._set_dt(dt)
        elif dt is None and self._dt != self.dt:
            self._set_dt(self.dt)
        self.kf.predict(u=self._u)

    def update(self, lm: np.ndarray, delta: np.ndarray, valid: np.ndarray | None = None) -> None:
        """Fuse ``lm``, ``δ`` (m, per node); ``valid`` masks nodes whose feedback arrived."""
        z = np.concatenate((lm, delta))
        if valid is None or valid.all():
            self.kf.update(z, self._jac, self._hx, R=self.kf.R)
            return
        if not valid.any():
            return
        rows = np.concatenate([valid, valid])
        r = np.diag(self._r[rows])
        self.kf.update(z[rows], lambda x: self._jac(x)[rows], lambda x: self._hx(x)[rows], R=r)

    def _hx(self, x: np.ndarray) -> np.ndarray:
        if self.kc > 0:
            return self.model.measure_elastic(x[: self.d], x[self.d:], self._u, self.kc)
        return self.model.measure(x[: self.d])[0]

    def _jac(self, x: np.ndarray) -> np.ndarray:
        _, H = self.model.measure(x[: self.d])
        self._H[:, : self.d] = H  # ∂z/∂ṗ = 0
        return self._H

