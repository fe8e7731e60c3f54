"""Feasible frequency range and required actuator force (paper section 5).

For the sinusoid ``p(t) = A sin(ωt) e`` the acceleration is ``p̈ = -ω² p``, so
Eq. 10 splits into a static part and a part linear in ``ω²``:
``fa = αa(p) + ω² β(p)``, ``fb = αb(p) - ω² β(p)`` with ``β = Sba⁻¹ mp p``
and ``αa, αb`` the static forces of Eq. 7 with ``fe = 0``. Every cable stays
at or above ``margin`` for all ``t`` iff, at every point of the segment,
``ω² ≤ (α - margin)/(-c)`` for each force whose coefficient ``c`` (``β`` or
``-β``) is negative: ``ω_max`` is the minimum of that ratio along the path,
found on a dense grid and refined within one grid step of its minimum.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cableloop.errors import WorkspaceError
from cableloop.mechanism.dynamics import actuator_force
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import unit_vectors
from cableloop.mechanism.statics import static_cable_forces

__all__ = ["FrequencyLimit", "direction_vector", "default_amplitude", "feasible_frequency",
           "max_actuator_force"]


REFINE_POINTS = 65  # per evaluation of the refinement: the bracket shrinks 32-fold each time


def _bounded_min(f: Callable[[np.ndarray], np.ndarray], lo: float, hi: float, xatol: float = 1e-12,
                 points: int = REFINE_POINTS) -> tuple[float, float]:
    """Minimum of ``f`` on ``[lo, hi]`` (a bracket one grid step either side of the grid's best
    point, where ``f`` is unimodal) to ``xatol``: ``(x, f(x))``, the best point evaluated.
    ``f`` takes an array of ``x``: each step evaluates ``points`` evenly spaced points at once and
    keeps one spacing either side of the best (numpy's cost is per call, not per point; a
    scipy.optimize import costs more start-up than every refinement of a run)."""
    a, b = float(lo), float(hi)
    best_x, best_f = a, math.inf
    while True:
        x = np.linspace(a, b, points)
        fx = np.asarray(f(x), dtype=float)
        i = int(np.argmin(fx))
        if fx[i] < best_f:
            best_x, best_f = float(x[i]), float(fx[i])
        h = (b - a) / (points - 1)
        if h <= xatol:
            return best_x, best_f
        a, b = max(float(lo), float(x[i]) - h), min(float(hi), float(x[i]) + h)


@dataclass(frozen=True)
class FrequencyLimit:
    """Result of the section-5 analysis for one direction and amplitude."""

    omega_max: float  # rad/s; inf if no cable force decreases with ω
    fm_max: float  # N, max |fm_i(t)| over a period at omega_max (Eq. 11)
    amplitude: float  # m
    direction: tuple[float, ...]
    critical_s: float  # sin(ωt) at which the first cable goes slack
    critical_cable: str  # e.g. "fb2"


def direction_vector(mech: Mechanism, name: str) -> np.ndarray:
    """The paper's special directions: ``centre`` (towards the midpoint of a side /
    centre of a face) and ``diagonal`` (towards a pulley)."""
    if mech.kind == "planar":
        if name == "centre":
            return np.array([1.0, 0.0])
        if name == "diagonal":
            return np.array([1.0, 1.0]) / np.sqrt(2.0)
    else:
        if name == "centre":
            return np.ones(3) / np.sqrt(3.0)
        if name == "diagonal":
            return np.array([1.0, 0.0, 0.0])
    raise WorkspaceError(f"--direction: expected 'centre' or 'diagonal', got {name!r}")


def default_amplitude(mech: Mechanism, name: str) -> float:
    """The paper's amplitudes: planar ``r`` (both directions), spatial centre
    line ``a/√3`` (the inscribed sphere); spatial diagonal has none (``λa``)."""
    if mech.kind == "planar":
        return mech.size
    if name == "centre":
        return mech.size / np.sqrt(3.0)
    raise WorkspaceError("--amplitude: required for the spatial diagonal direction "
                         "(the paper's λ·a with 0 < λ < 1/√3)")


def _path_check(mech: Mechanism, e: np.ndarray, amplitude: float, margin: float) -> None:
    if not amplitude > 0:
        raise WorkspaceError(f"--amplitude: expected a positive amplitude (m), got {amplitude}")
    s = np.linspace(-1.0, 1.0, 401)
    pts = amplitude * s[:, None] * e
    if not np.all(mech.contains(pts, margin=-1e-9)):
        raise WorkspaceError(f"--amplitude: {amplitude:g} m along {np.round(e, 4).tolist()} leaves the "
                             "pulleys' hull")
    fa, fb = static_cable_forces(mech, pts)
    worst = float(min(fa.min(), fb.min()))
    if worst < margin - 1e-9:
        bad = float(s[np.argmin(np.minimum(fa.min(axis=1), fb.min(axis=1)))])
        raise WorkspaceError(
            f"--amplitude: {amplitude:g} m along {np.round(e, 4).tolist()} leaves the static workspace "
            f"(a cable force reaches {worst:.4g} N at p = {np.round(amplitude * bad * e, 5).tolist()} m)"
        )


def _ratios(mech: Mechanism, e: np.ndarray, amplitude: float, s: np.ndarray, margin: float
            ) -> np.ndarray:
    """``ω²`` bound per force (..., 2n) at ``p = A s e``; +inf where the force does not decrease."""
    p = amplitude * np.asarray(s, dtype=float)[..., None] * e
    alpha_a, alpha_b = static_cable_forces(mech, p)
    sa, sb, _, _ = unit_vectors(mech, p)
    beta = np.linalg.solve(sb - sa, (mech.mp * p)[..., None])[..., 0]
    alpha = np.concatenate([alpha_a, alpha_b], axis=-1) - margin
    coef = np.concatenate([beta, -beta], axis=-1)
    with np.errstate(divide="ignore", invalid="ignore"):
        r = np.where(coef < -1e-15, np.maximum(alpha, 0.0) / -coef, np.inf)
    return r


def feasible_frequency(mech: Mechanism, direction: np.ndarray, amplitude: float,
                       margin: float = 0.0, grid: int = 2001) -> FrequencyLimit:
    """Maximum ``ω`` (rad/s) of ``p = A sin(ωt) e`` with all cable forces ≥ ``margin``.

    Raises :class:`WorkspaceError` if the path leaves the static workspace.
    """
    e = np.asarray(direction, dtype=float)
    e = e / np.linalg.norm(e)
    _path_check(mech, e, amplitude, margin)
    s = np.linspace(-1.0, 1.0, grid)
    r = _ratios(mech, e, amplitude, s, margin)
    best = np.inf
    best_s, best_j = 0.0, 0
    ds = s[1] - s[0]
    for j in range(r.shape[1]):
        col = r[:, j]
        if not np.isfinite(col).any():
            continue
        i = int(np.argmin(col))
        lo, hi = max(-1.0, s[i] - ds), min(1.0, s[i] + ds)
        x, fx = _bounded_min(lambda x: _ratios(mech, e, amplitude, x, margin)[:, j], lo, hi)
        val, x = (fx, x) if fx < col[i] else (float(col[i]), float(s[i]))
        if val < best:
            best, best_s, best_j = val, x, j
    n = mech.n
    cable = ("fa" if best_j < n else "fb") + str(best_j % n + 1)
    omega = float(np.sqrt(best)) if np.isfinite(best) else float("inf")
    fm = max_actuator_force(mech, e, amplitude, omega) if np.isfinite(omega) else float("nan")
    return FrequencyLimit(omega, fm, float(amplitude), tuple(float(c) for c in e), best_s, cable)


def max_actuator_force(mech: Mechanism, direction: np.ndarray, amplitude: float, omega: float,
                       grid: int = 4001) -> float:
    """``max_t max_i |fm_i(t)|`` (N) of Eq. 11 along ``p = A sin(ωt) e``."""
    e = np.asarray(direction, dtype=float) / np.linalg.norm(direction)

    def fm_abs(theta: np.ndarray) -> np.ndarray:
        theta = np.asarray(theta, dtype=float)
        p = amplitude * np.sin(theta)[..., None] * e
        v = amplitude * omega * np.cos(theta)[..., None] * e
        acc = -omega**2 * p
        return np.abs(actuator_force(mech, p, v, acc))

    th = np.linspace(0.0, 2 * np.pi, grid)
    vals = fm_abs(th)
    best = float(vals.max())
    dth = th[1] - th[0]
    for j in range(vals.shape[1]):
        i = int(np.argmax(vals[:, j]))
        _, fx = _bounded_min(lambda x: -fm_abs(x)[:, j], th[i] - dth, th[i] + dth)
        best = max(best, -fx)
    return best
