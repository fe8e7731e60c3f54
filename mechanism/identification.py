"""Identification of the prototype's parameters from a run: linear least squares on Eq. 11.

Eq. 11 with Eq. 4 and carriage friction is linear in every parameter:

    fm_i = Σ_j Φ_ij (fo_j + k_j δ_j + mh_j δ̈_j) - 2 mp (Sba⁻¹ p̈)_i + mm_i l̈m_i
           + fc_i tanh(l̇m_i / v_s) + cv_i l̇m_i,         Φ = ½ Sba⁻¹ (Sa + Sb)

(``fs_j = fo_j + k_j δ_j`` the spring of Eq. 4, plus the inertia of its moving pulley ``mh_j``,
which the rigid model leaves out but a prototype has; ``l̈m = Jl p̈ + Kl ṗ``), so one run's
forces and encoder readings give an over-determined linear system in
``θ = [mp, fo_j, k_j, mh_j, mm_i, fc_i, cv_i]`` (per loop and per actuator). Samples where a
carriage moves slower than ``REVERSAL_SPEED`` are left out: there Coulomb friction changes sign
over a speed the encoders cannot resolve, and a Stribeck breakaway the model leaves out fades.
``p`` is the forward kinematics of the encoders (Eqs. 1-2, their cable stretch taken off:
:func:`pose_from_encoders`), its derivatives and the carriages' from a Savitzky-Golay filter,
which is applied to the forces as well (the same zero-phase smoothing on both sides of the
equation). Standard errors from the residual
variance, ``cov θ = σ² (XᵀX)⁻¹``, with σ² from the residuals of the smoothed signals (their
samples are correlated over the filter window: the errors are scaled by √window).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cableloop.mechanism.dynamics import dynamic_cable_forces
from cableloop.mechanism.fast import FRICTION_SPEED
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import forward_batch, inverse, unit_vectors

__all__ = ["Fit", "Design", "SensorFit", "design", "pose_from_encoders", "fit_design", "fit_parameters",
           "fit_deflection_sensors", "regressors", "STRIBECK_SPEED", "REVERSAL_SPEED", "smooth"]

STRIBECK_SPEED = FRICTION_SPEED
"""m/s, the speed over which Coulomb friction changes sign (``tanh(v / v_s)``, as the controller's
friction model)"""
REVERSAL_SPEED = 0.02
"""m/s: samples with a carriage slower than this are not fitted (Coulomb friction changes sign and a
Stribeck breakaway fades there, over ~0.01 m/s on linear guides)"""


@dataclass(frozen=True)
class Fit:
    """Identified parameters (SI) with standard errors, per loop / actuator."""

    end_effector_mass: float
    actuator_mass: np.ndarray
    preload: np.ndarray
    stiffness: np.ndarray
    carriage_friction: np.ndarray
    carriage_viscous: np.ndarray
    pulley_mass: np.ndarray
    std: dict[str, np.ndarray]
    """the standard error of each parameter above (same shapes)"""
    residual_rms: float
    """N, Eq. 11 residual over the samples fitted"""
    samples: int
    condition: float
    """condition number of the scaled regressor matrix (large: parameters hard to separate)"""
    theta: np.ndarray
    """all of the above in :attr:`Design.names` order (Eq. 11's forces: ``Design.X @ theta``)"""


def smooth(x: np.ndarray, dt: float, window: int, deriv: int = 0) -> np.ndarray:
    """Savitzky-Golay (cubic) value or derivative of the rows of ``x`` (m, …) sampled every ``dt``."""
    from scipy.signal import savgol_filter

    return savgol_filter(x, window, 3, deriv=deriv, delta=dt, axis=0)


def regressors(mech: Mechanism, p: np.ndarray, pdd: np.ndarray, lmd: np.ndarray, lmdd: np.ndarray,
               deltadd: np.ndarray) -> tuple[np.ndarray, list[tuple[str, int]]]:
    """X (m·n, 1 + 5n): the columns of θ for every sample (rows sample-major, actuator-minor)
    and each column's (name, index)."""
    m, n = p.shape[0], mech.n
    sa, sb, _, _ = unit_vectors(mech, p)
    sba_inv = np.linalg.inv(sb - sa)  # (m, n, d)
    phi = 0.5 * np.einsum("mij,mjk->mik", sba_inv, sa + sb)  # (m, n, n)
    delta, _ = inverse(mech, p)
    cols: list[np.ndarray] = [(-2.0 * np.einsum("mij,mj->mi", sba_inv, pdd))[..., None]]
    names = [("end_effector_mass", 0)]
    cols.append(phi)
    names += [("preload", j) for j in range(n)]
    cols.append(phi * delta[:, None, :])
    names += [("stiffness", j) for j in range(n)]
    cols.append(phi * deltadd[:, None, :])
    names += [("pulley_mass", j) for j in range(n)]
    eye = np.eye(n)[None]
    cols.append(eye * lmdd[:, :, None])
    names += [("actuator_mass", i) for i in range(n)]
    cols.append(eye * np.tanh(lmd / STRIBECK_SPEED)[:, :, None])
    names += [("carriage_friction", i) for i in range(n)]
    cols.append(eye * lmd[:, :, None])
    names += [("carriage_viscous", i) for i in range(n)]
    X = np.concatenate(cols, axis=2).reshape(m * n, -1)
    return X, names


@dataclass(frozen=True)
class Design:
    """The fit's samples: Eq. 11's regressors and the smoothed forces at every sample, and which
    samples are fitted (the plot shows the same ones)."""

    t: np.ndarray
    """s, (m,)"""
    X: np.ndarray
    """(m, n, k) regressors of θ"""
    names: list[tuple[str, int]]
    """each column's (parameter, loop or actuator index)"""
    y: np.ndarray
    """N, (m, n) the applied forces, smoothed as the regressors"""
    use: np.ndarray
    """(m,) bool: fitted (inside the filter's two-sided part, every carriage moving)"""
    window: int


def pose_from_encoders(mech: Mechanism, lm: np.ndarray, dt: float, kc: float = 0.0, p0: np.ndarray | None = None,
                       window: int = 41) -> np.ndarray:
    """``p`` (m, d) of encoder readings ``lm`` (m, n) sampled every ``dt``: Eqs. 1-2 inverted,
    after taking the cables' stretch off the encoders when their stiffness ``kc`` (N/m per side)
    is known, ``lm - (fa - fb)/(2 kc)`` with the Eq. 10 forces of the smoothed motion (at speed
    the stretch moves ``p`` by a fraction of a millimetre: a per-cent of ``δ``). The correction
    is smooth on purpose: built from the measured forces it would carry their noise, twice
    differentiated, into ``p̈``. The encoders measure the carriages themselves: their inertia and
    friction terms take ``lm`` as read."""
    def fk(readings: np.ndarray) -> np.ndarray:
        guess = np.broadcast_to(mech.p_ref if p0 is None else p0, (len(readings), mech.d))
        p = forward_batch(mech, readings, guess)
        ok = np.isfinite(p).all(axis=1)
        if not ok.all():
            raise ValueError(f"forward kinematics failed on {int((~ok).sum())} samples")
        return p

    p = fk(lm)
    if kc > 0.0:
        fa, fb = dynamic_cable_forces(mech, smooth(p, dt, window), smooth(p, dt, window, 2))
        p = fk(lm - (fa - fb) / (2.0 * kc))
    return p


def _around(fm: np.ndarray) -> np.ndarray:
    """The force around each sample under a zero-order hold: the mean of the two periods."""
    return np.vstack([fm[:1], 0.5 * (fm[1:] + fm[:-1])])


def design(mech: Mechanism, t: np.ndarray, lm: np.ndarray, fm: np.ndarray, window: int = 41,
           p0: np.ndarray | None = None, kc: float = 0.0) -> Design:
    """The samples of encoder readings ``lm`` (m, n) at SYNC times ``t`` (uniform, s) and the
    forces ``fm`` (m, n) applied over the period that starts there (zero-order hold: the force
    at a sample is the mean of the two periods around it); ``kc``: the cables' stiffness
    (:func:`pose_from_encoders`)."""
    t = np.asarray(t, float)
    lm = np.asarray(lm, float)
    fm = np.asarray(fm, float)
    dt = float(np.median(np.diff(t)))
    f_at = _around(fm)
    p = pose_from_encoders(mech, lm, dt, kc, p0, window)
    lmd = smooth(lm, dt, window, 1)
    X, names = regressors(mech, smooth(p, dt, window), smooth(p, dt, window, 2), lmd, smooth(lm, dt, window, 2),
                          smooth(inverse(mech, p)[0], dt, window, 2))
    use = np.zeros(len(t), dtype=bool)
    use[window:len(t) - window] = True  # the filter's ends are one-sided: dropped
    use &= np.all(np.abs(lmd) >= REVERSAL_SPEED, axis=1)
    return Design(t, X.reshape(len(t), mech.n, -1), names, smooth(f_at, dt, window), use, window)


def fit_parameters(mech: Mechanism, t: np.ndarray, lm: np.ndarray, fm: np.ndarray, window: int = 41,
                   p0: np.ndarray | None = None, kc: float = 0.0) -> Fit:
    """Fit θ to a run's readings and forces (:func:`design`)."""
    return fit_design(mech, design(mech, t, lm, fm, window, p0, kc))


def fit_design(mech: Mechanism, d: Design) -> Fit:
    """Least squares of θ on the fitted samples of ``d``."""
    use, window = d.use, d.window
    if use.sum() < 10 * (1 + 6 * mech.n):
        raise ValueError(f"only {int(use.sum())} samples with every carriage moving: the run is too short or slow")
    X = d.X[use].reshape(-1, d.X.shape[-1])
    names = d.names
    y = d.y[use].reshape(-1)
    scale = np.linalg.norm(X, axis=0)
    scale[scale == 0] = 1.0
    Xs = X / scale
    theta_s, *_ = np.linalg.lstsq(Xs, y, rcond=None)
    theta = theta_s / scale
    r = y - X @ theta
    dof = max(len(y) - len(theta), 1)
    sigma2 = float(r @ r) / dof * window  # correlated samples: about one independent one per window
    cov = sigma2 * np.linalg.pinv(Xs.T @ Xs) / np.outer(scale, scale)
    se = np.sqrt(np.maximum(np.diag(cov), 0.0))
    n = mech.n
    out: dict[str, np.ndarray] = {k: np.zeros(n) for k in ("actuator_mass", "preload", "stiffness",
                                                           "carriage_friction", "carriage_viscous", "pulley_mass")}
    std: dict[str, np.ndarray] = {k: np.zeros(n) for k in out}
    mp = mp_se = 0.0
    for (name, i), v, s in zip(names, theta, se):
        if name == "end_effector_mass":
            mp, mp_se = float(v), float(s)
        else:
            out[name][i], std[name][i] = v, s
    std["end_effector_mass"] = np.array(mp_se)
    return Fit(mp, out["actuator_mass"], out["preload"], out["stiffness"], out["carriage_friction"],
               out["carriage_viscous"], out["pulley_mass"], std, float(np.sqrt(np.mean(r * r))), len(y),
               float(np.linalg.cond(Xs)), theta)


@dataclass(frozen=True)
class SensorFit:
    """Each spring sensor's offset (m) and gain: ``reading = gain · δ + offset``, with standard errors."""

    offset: np.ndarray
    gain: np.ndarray
    offset_std: np.ndarray
    gain_std: np.ndarray
    residual_rms: np.ndarray
    """m, per sensor"""


def fit_deflection_sensors(mech: Mechanism, lm: np.ndarray, reading: np.ndarray, dt: float = 1e-3,
                           kc: float = 0.0, p0: np.ndarray | None = None, window: int = 41) -> SensorFit:
    """Offset and gain of every spring sensor from a run: the deflection the encoders imply
    (``δ(p)`` of Eqs. 1-2 at the pose of :func:`pose_from_encoders`, with the cables' stiffness
    ``kc``) against the sensor's readings ``reading`` (m, n), by least squares
    per sensor. The cables' stretch changes ``δ`` itself by only ``(k δ + mh δ̈)/(8 kc)`` (Eq. 5).
    The encoders define the pose: their own zero is the reference (homing) and is not
    identifiable from the mechanism's sensors alone."""
    lm = np.asarray(lm, float)
    reading = np.asarray(reading, float)
    p = pose_from_encoders(mech, lm, dt, kc, p0, window)
    delta = inverse(mech, p)[0]
    n = mech.n
    off, gain, off_se, gain_se, rms = (np.zeros(n) for _ in range(5))
    for i in range(n):
        X = np.column_stack([delta[:, i], np.ones(len(delta))])
        y = reading[:, i]
        (g, o), *_ = np.linalg.lstsq(X, y, rcond=None)
        r = y - X @ np.array([g, o])
        s2 = float(r @ r) / max(len(y) - 2, 1)
        cov = s2 * np.linalg.inv(X.T @ X)
        gain[i], off[i] = g, o
        gain_se[i], off_se[i] = np.sqrt(cov[0, 0]), np.sqrt(cov[1, 1])
        rms[i] = np.sqrt(np.mean(r * r))
    return SensorFit(off, gain, off_se, gain_se, rms)
