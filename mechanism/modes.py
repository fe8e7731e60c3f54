"""Natural frequencies and amplitude ratios (paper section 6).

The paper linearises ``g(p) = Sa fa + Sb fb`` (Eq. 12) about a static pose
with the static cable forces ``fa, fb`` (Eq. 7, ``fe = 0``) held constant:
``Mp δp̈ = G δp`` with ``G = ∂g/∂p = -Σ f_i (I - s_i s_iᵀ)/L_i`` (from
``∂s/∂p = -(I - s sᵀ)/L``). ``-G`` is symmetric positive definite inside the
workspace, and the natural frequencies are ``ω_i = sqrt(eig(-G)/mp)`` (rad/s),
the mode shapes (amplitude ratios) its unit eigenvectors.

(The printed Eq. 13 reads ``Mp p̈ + G ṗ = 0`` and "``sMp + G = 0``"; read as
``Mp p̈ - G p = 0`` with ``s = ω²`` it is what is coded here.)

:func:`rigid_modes` gives the modes of the complete rigid model instead
(actuator force held at its static value, actuator mass ``mm`` and spring
stiffness ``k`` included), which is what a physical prototype under constant
force commands shows; it equals the paper's model when ``mm → 0`` and ``k = 0``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cableloop.errors import WorkspaceError
from cableloop.mechanism.dynamics import forward_dynamics
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import unit_vectors
from cableloop.mechanism.statics import in_workspace, static_actuator_force, static_cable_forces

__all__ = ["Modes", "g_matrix", "natural_modes", "rigid_modes", "force_frequencies", "frequency_map"]


@dataclass(frozen=True)
class Modes:
    position: tuple[float, ...]
    omega: tuple[float, ...]  # ascending, rad/s
    shapes: tuple[tuple[float, ...], ...]  # unit vector per mode


def g_matrix(mech: Mechanism, p: np.ndarray) -> np.ndarray:
    """``G = ∂g/∂p`` (..., d, d) with the static cable forces held constant (Eq. 13)."""
    p = np.asarray(p, dtype=float)
    fa, fb = static_cable_forces(mech, p)
    sa, sb, la, lb = unit_vectors(mech, p)
    eye = np.eye(mech.d)

    def part(s: np.ndarray, length: np.ndarray, f: np.ndarray) -> np.ndarray:
        # Σ_i f_i (I - s_i s_iᵀ) / L_i
        ss = np.einsum("...in,...jn->...nij", s, s)
        return np.einsum("...n,...nij->...ij", f / length, eye - ss)

    return -(part(sa, la, fa) + part(sb, lb, fb))


def _check(mech: Mechanism, p: np.ndarray) -> None:
    if not bool(in_workspace(mech, p)):
        fa, fb = static_cable_forces(mech, p) if mech.contains(p) else (np.array([np.nan]),) * 2
        raise WorkspaceError(
            f"--at: position {np.round(p, 6).tolist()} m is outside the static workspace "
            f"(min static cable force {float(np.nanmin(np.concatenate([fa, fb]))):.4g} N)"
            if mech.contains(p) else f"--at: position {np.round(p, 6).tolist()} m is outside the pulleys' hull"
        )


def _eig_modes(p: np.ndarray, k_over_m: np.ndarray) -> Modes:
    w, v = np.linalg.eig(k_over_m)
    order = np.argsort(w.real)
    w, v = w.real[order], v.real[:, order]
    if np.any(w <= 0):
        raise WorkspaceError(f"position {np.round(p, 6).tolist()} is not a stable static pose")
    shapes = []
    for j in range(v.shape[1]):
        u = v[:, j] / np.linalg.norm(v[:, j])
        u = u if u[np.argmax(np.abs(u))] > 0 else -u  # sign convention: largest component positive
        shapes.append(tuple(float(c) for c in u))
    return Modes(tuple(float(c) for c in p), tuple(float(c) for c in np.sqrt(w)), tuple(shapes))


def natural_modes(mech: Mechanism, p: np.ndarray) -> Modes:
    """Section 6 natural frequencies and amplitude ratios at ``p``."""
    p = np.asarray(p, dtype=float)
    _check(mech, p)
    return _eig_modes(p, -g_matrix(mech, p) / mech.mp)


def rigid_modes(mech: Mechanism, p: np.ndarray, h: float = 1e-7) -> Modes:
    """Small-oscillation modes of the full rigid model (Eqs. 4, 5, 8, 9) at ``p``
    with the actuator forces held at their static values."""
    p = np.asarray(p, dtype=float)
    _check(mech, p)
    return _eig_modes(p, _force_stiffness(mech, p, h))


def _force_stiffness(mech: Mechanism, pts: np.ndarray, h: float = 1e-7) -> np.ndarray:
    """``-∂p̈/∂p`` (m, d, d) of the full rigid model with the actuator forces held at their static
    values (what :func:`rigid_modes` linearises), at many poses at once."""
    fm0 = static_actuator_force(mech, pts)
    d = mech.d
    jac = np.zeros(pts.shape[:-1] + (d, d))
    zero = np.zeros_like(pts)
    for j in range(d):
        dp = np.zeros(d)
        dp[j] = h
        jac[..., :, j] = (forward_dynamics(mech, pts + dp, zero, fm0) - forward_dynamics(mech, pts - dp, zero, fm0)) / (
            2 * h)
    return -jac


def force_frequencies(mech: Mechanism, pts: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`rigid_modes` at many static poses ``pts`` (m, d) at once: ω (m, d) ascending
    (rad/s) and unit mode shapes (m, d, d), one per column."""
    w, v = np.linalg.eig(_force_stiffness(mech, pts))
    order = np.argsort(w.real, axis=-1)
    w = np.take_along_axis(w.real, order, -1)
    v = np.take_along_axis(v.real, order[..., None, :], -1)
    return np.sqrt(np.maximum(w, 0.0)), v / np.linalg.norm(v, axis=-2, keepdims=True)


def frequency_map(mech: Mechanism, n: int = 41, z: float = 0.0, extent: float = 1.0, model: str = "paper"
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Natural frequencies on a grid slice: X, Y (n, n), omega (n, n, d) (NaN outside
    the workspace) and shapes (n, n, d, d); ``model`` "paper" (section 6) or "force" (the
    carriages moving with the end-effector, :func:`rigid_modes`)."""
    if model not in ("paper", "force"):
        raise ValueError(f"model {model!r}: expected 'paper' or 'force'")
    xs = np.linspace(-extent, extent, n) * mech.size
    X, Y = np.meshgrid(xs, xs, indexing="xy")
    pts = np.stack([X, Y], -1) if mech.d == 2 else np.stack([X, Y, np.full_like(X, z)], -1)
    ok = in_workspace(mech, pts, margin=1e-9)
    om = np.full(X.shape + (mech.d,), np.nan)
    sh = np.full(X.shape + (mech.d, mech.d), np.nan)
    if np.any(ok) and model == "paper":
        g = -g_matrix(mech, pts[ok]) / mech.mp
        w, v = np.linalg.eigh(0.5 * (g + np.swapaxes(g, -1, -2)))
        om[ok] = np.sqrt(np.maximum(w, 0.0))
        sh[ok] = v
    elif np.any(ok):
        om[ok], sh[ok] = force_frequencies(mech, pts[ok])
    return X, Y, om, sh
