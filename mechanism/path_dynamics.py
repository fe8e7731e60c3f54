"""Eqs. 10-11 along a geometric path ``p(s)``: affine in ``s̈`` and ``ṡ²``.

With ``ṗ = p′ ṡ`` and ``p̈ = p′ s̈ + p″ ṡ²``, the cable forces of Eq. 10 depend on
``p̈`` linearly and not on ``ṗ``; the actuator forces of Eq. 11 are linear in
``p̈`` and quadratic in ``ṗ`` (the ``Kl ṗ`` term). So every force is

    ``v(s) = a(s) s̈ + b(s) ṡ² + c(s)``,  ``v = [fa, fb, fm]`` (3n),

the canonical form of time-optimal path parameterisation (TOPP). The
coefficients are evaluated from the model's own Eq. 10/11 functions, never
re-derived, so they are exactly the forces the pre-flight checks.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import jacobian

__all__ = ["PathCoefficients", "path_coefficients"]


@dataclass(frozen=True)
class PathCoefficients:
    """``v = a s̈ + b ṡ² + c`` at N path points, each (N, 3n) with ``v = [fa, fb, fm]`` (N);
    ``jl`` (N, n): ``Jl p′``, the actuator speed per unit ``ṡ`` (``l̇m = Jl p′ ṡ``, Eq. 1-2)."""

    a: np.ndarray
    b: np.ndarray
    c: np.ndarray
    jl: np.ndarray

    def forces(self, u: np.ndarray | float, x: np.ndarray | float) -> np.ndarray:
        """``v`` (N, 3n) for ``s̈ = u`` and ``ṡ² = x`` (scalars or (N,))."""
        u_ = np.asarray(u, dtype=float)[..., None] if np.ndim(u) else u
        x_ = np.asarray(x, dtype=float)[..., None] if np.ndim(x) else x
        return self.a * u_ + self.b * x_ + self.c


def _forces(mech: Mechanism, p: np.ndarray, pdot: np.ndarray, pddot: np.ndarray) -> np.ndarray:
    fa, fb = dynamic_cable_forces(mech, p, pddot)  # Eq. 10
    return np.concatenate([fa, fb, actuator_force(mech, p, pdot, pddot)], axis=-1)  # Eq. 11


def path_coefficients(mech: Mechanism, p: np.ndarray, dp: np.ndarray, ddp: np.ndarray) -> PathCoefficients:
    """Coefficients at path points ``p`` (N, d) with ``p′ = dp`` and ``p″ = ddp`` (per unit ``s``).

    By linearity in ``p̈`` and homogeneity of degree 2 in ``ṗ``:
    ``c = v(p, 0, 0)``, ``a = v(p, 0, p′) - c``, ``b = v(p, p′, p″) - c``.
    """
    p, dp, ddp = (np.asarray(x, dtype=float) for x in (p, dp, ddp))
    zero = np.zeros_like(p)
    c = _forces(mech, p, zero, zero)
    a = _forces(mech, p, zero, dp) - c
    b = _forces(mech, p, dp, ddp) - c
    jl = np.einsum("...nd,...d->...n", jacobian(mech, p), dp)
    return PathCoefficients(a, b, c, jl)
