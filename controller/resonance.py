"""The closed loop the controller runs, as modes with a frequency and a damping.

Under the law of :mod:`controller.law` the rigid dynamics are cancelled by Eq. 11 (computed
torque), so along each axis of the end-effector the loop is a sampled double integrator:

    x_{k+1} = Φ x_k + Γ u_k,          Φ = [[1, T], [0, 1]],  Γ = [T²/2, T]
    u_{k+1} = -K (Φ x_k + Γ u_k),     K = [kp, kd]

``u_k`` is the acceleration held over period k (zero-order hold between SYNCs); the command
for period k+1 is computed from the state predicted at its start (the law's one-period
prediction ``p1, v1``). The eigenvalues ``z`` of that 3×3 recurrence are the loop's poles;
``s = ln z / T`` gives the equivalent continuous frequency ``|s|`` and damping ``-Re s/|s|``.
At T → 0 they tend to the roots of ``s² + kd s + kp``.

The open-loop force-mode frequencies (:func:`mechanism.modes.rigid_modes`) are not closed-loop
modes: the feedback holds them. A trajectory above them is normal; resonance is expected only
near a lightly damped closed-loop mode.
"""

from __future__ import annotations

import cmath
import math
from dataclasses import dataclass

import numpy as np

__all__ = ["LoopMode", "loop_poles", "loop_modes", "near", "ZETA_LIGHT", "NEAR"]

ZETA_LIGHT = 0.3
"""damping ratio below which a closed-loop mode counts as lightly damped (resonance peak
1/(2ζ) ≥ 1.7× the static gain)"""
NEAR = 2.0
"""a frequency within this factor of a mode's is near it"""


@dataclass(frozen=True, slots=True)
class LoopMode:
    """One closed-loop mode per end-effector axis."""

    name: str
    omega: float
    """rad/s, equivalent continuous frequency |s|"""
    zeta: float
    """damping ratio, -Re s / |s| (negative: unstable)"""
    pole: complex
    """the discrete pole z"""

    def as_dict(self) -> dict[str, object]:
        return {"name": self.name, "omega": self.omega, "zeta": self.zeta, "pole": [self.pole.real, self.pole.imag]}


def loop_poles(kp: float, kd: float, T: float) -> np.ndarray:
    """The discrete poles of the per-axis loop in the module docstring."""
    phi = np.array([[1.0, T], [0.0, 1.0]])
    gam = np.array([[T * T / 2], [T]])
    K = np.array([[kp, kd]])
    M = np.block([[phi, gam], [-K @ phi, -K @ gam]])
    return np.linalg.eigvals(M)


def loop_modes(kp: float, kd: float, T: float) -> list[LoopMode]:
    """The loop's modes, one per complex-conjugate pair or real pole (z = 0 poles, which settle
    in one period, are left out), lowest frequency first."""
    out: list[LoopMode] = []
    for z in loop_poles(kp, kd, T):
        if abs(z) < 1e-9 or z.imag < -1e-12:
            continue
        s = cmath.log(complex(z)) / T
        w = abs(s)
        name = "feedback (kp, kd)" if z.imag > 1e-12 or z.real > 0 else "feedback at the Nyquist frequency"
        out.append(LoopMode(name, w, -s.real / w if w > 0 else 1.0, complex(z)))
    return sorted(out, key=lambda m: m.omega)


def near(omega: float, mode: LoopMode) -> bool:
    """``omega`` within :data:`NEAR` of the mode's frequency."""
    return omega > 0 and mode.omega > 0 and abs(math.log(omega / mode.omega)) <= math.log(NEAR)
