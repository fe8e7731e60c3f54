"""The end-effector-on-cable mode: the slowest natural frequency that stretches the cables.

The paper's model takes the cables as inextensible (Eqs. 1-2). With segments of stiffness
``kc`` (N/m, ``[control] cable_stiffness``) the end-effector also rings on its cables, lightly
damped and far above the rigid modes (500-600 rad/s on the shipped configs); a step in the
plan's jerk excites it, and the cable forces then swing about their Eq. 10 values.

Linearised about pose ``p`` with coordinates ``q = (p, x, h)`` (end-effector, carriages under
force control, spring-loaded moving pulleys), each side's stretch is

    s_a,i = -u_a,i·δp + δx_i - 2 δh_i        s_b,i = -u_b,i·δp - δx_i - 2 δh_i

(``u``: unit vector from the end-effector to the pulley; the path lengths of Eqs. 1-2), so
``K = Σ kc ∇s ∇sᵀ + diag(0, 0, k_i)`` and ``M = diag(mp, mm_i, 0)``: the pulleys are taken as
massless (statically condensed; their own mode lies far above). The preload's geometric
stiffness (``T/L`` against ``kc``: ~10 N/m against 10⁴) is left out, and with it most of the
rigid model's modes (:func:`mechanism.modes.rigid_modes`, the motions that stretch no cable,
near 0 here); the cable modes are the others, and grow as ``√kc``.
"""

from __future__ import annotations

import math

import numpy as np

from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import unit_vectors

__all__ = ["cable_mode"]


def _omegas(mech: Mechanism, kc: float, p: np.ndarray) -> np.ndarray:
    """All natural frequencies (rad/s, ascending) of the linear model at ``p``."""
    n, d = mech.n, mech.d
    sa, sb, _, _ = unit_vectors(mech, p)  # (d, n): end-effector → pulley
    m = d + 2 * n
    grads = []
    for i in range(n):
        for u, sx in ((sa[:, i], 1.0), (sb[:, i], -1.0)):
            g = np.zeros(m)
            g[:d] = -u
            g[d + i] = sx
            g[d + n + i] = -2.0
            grads.append(g)
    G = np.array(grads)
    K = kc * G.T @ G
    K[d + n:, d + n:] += np.diag(mech.k_i)
    a, b = slice(0, d + n), slice(d + n, m)  # masses, massless pulleys
    Kr = K[a, a] - K[a, b] @ np.linalg.solve(K[b, b], K[b, a])
    minv = 1.0 / np.sqrt(np.concatenate([np.full(d, mech.mp), mech.mm_i]))
    w2 = np.linalg.eigvalsh(minv[:, None] * Kr * minv[None, :])
    return np.sqrt(np.clip(w2, 0.0, None))


def cable_mode(mech: Mechanism, kc: float, p: np.ndarray | None = None) -> float:
    """ω (rad/s) of the slowest cable mode at pose ``p`` (default the reference) for segments of
    stiffness ``kc`` (N/m); ``inf`` for rigid cables (``kc = 0``, the config's default)."""
    if not kc > 0:
        return math.inf
    q = mech.p_ref if p is None else np.asarray(p, dtype=float)
    # Motions that stretch no cable: 2n conditions on d + 2n coordinates leave d, the rigid modes
    # (the lowest d); the cable modes are the other n.
    return float(_omegas(mech, kc, q)[mech.d])
