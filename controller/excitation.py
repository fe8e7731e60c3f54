"""The identification experiment's motion: a multi-sine about the reference pose, pre-flighted.

Each axis moves as a sum of sines at frequencies no other axis shares (so every regressor of
``mechanism.identification`` varies on its own), inside a smooth window that starts and ends at
rest. The amplitude is the largest (up to ``amplitude``) whose plan keeps every Eq. 10 cable
force at least ``extra`` above ``tension_margin`` and passes the whole pre-flight: the
experiment never asks the cables for less than the runs it prepares.
"""

from __future__ import annotations

import math

import numpy as np

from cableloop.config import ControlSection
from cableloop.controller.preflight import PreflightReport, preflight
from cableloop.controller.trajectory import Waypoints
from cableloop.errors import InfeasibleError
from cableloop.mechanism.geometry import Mechanism

__all__ = ["excitation", "safe_excitation", "FREQUENCIES", "EXTRA_MARGIN"]

SLOW = (0.45, 0.7, 0.55)
"""rad/s per axis: the slow, large sweep (springs and preloads: positions; friction: speeds
that stay up for a while)"""
FREQUENCIES = ((2.1, 5.3, 9.7), (3.1, 6.7, 11.3), (2.6, 4.3, 8.1))
"""rad/s per axis: between the slow sweeps friction needs and the accelerations the masses need,
below the closed loop's 40 rad/s"""
WEIGHTS = (1.0, 0.55, 0.3)
"""relative amplitude of each axis's sines"""
EXTRA_MARGIN = 1.0
"""N above ``tension_margin``: the plant's preload may be lower than the config's"""
RAMP = 1.5
"""s, the window's rise and fall"""


def excitation(mech: Mechanism, amplitude: float, duration: float, dt: float = 0.005) -> Waypoints:
    """The multi-sine about ``mech.p_ref`` with per-axis peak ``amplitude`` (m), ``duration`` s:
    the fast sines (:data:`FREQUENCIES`) take a third of it, the slow sweep (:data:`SLOW`) the rest."""
    t = np.arange(0.0, duration + dt / 2, dt)
    w = np.ones_like(t)
    rise = t < RAMP
    fall = t > duration - RAMP
    w[rise] = 0.5 - 0.5 * np.cos(math.pi * t[rise] / RAMP)
    w[fall] = 0.5 - 0.5 * np.cos(math.pi * (duration - t[fall]) / RAMP)
    scale = amplitude / 3 / sum(WEIGHTS)
    p = np.tile(mech.p_ref, (len(t), 1)).astype(float)
    for axis in range(mech.d):
        p[:, axis] += w * amplitude * 2 / 3 * np.sin(SLOW[axis] * t + 0.9 * axis)
        for k, (om, a) in enumerate(zip(FREQUENCIES[axis], WEIGHTS)):
            p[:, axis] += w * scale * a * np.sin(om * t + 0.7 * k + 1.3 * axis)
    return Waypoints(t, p)


def safe_excitation(mech: Mechanism, ctl: ControlSection, amplitude: float, duration: float
                    ) -> tuple[Waypoints, PreflightReport, float]:
    """The largest excitation up to ``amplitude`` (m) whose pre-flight passes with the cable
    forces ``EXTRA_MARGIN`` above the margin (bisection over the amplitude); its report and
    amplitude. InfeasibleError (exit 3) if not even 1 mm passes."""
    import dataclasses

    strict = dataclasses.replace(ctl, tension_margin=ctl.tension_margin + EXTRA_MARGIN)

    def ok(a: float) -> tuple[bool, Waypoints, PreflightReport]:
        traj = excitation(mech, a, duration)
        rep = preflight(mech, strict, traj)
        return rep.ok, traj, rep

    good, traj, rep = ok(amplitude)
    if good:
        return traj, rep, amplitude
    lo, hi = 1e-3, amplitude
    good, best, best_rep = ok(lo)
    if not good:
        raise InfeasibleError("identify: even a 1 mm excitation fails the pre-flight:\n  - "
                              + "\n  - ".join(best_rep.problems))
    for _ in range(12):
        mid = 0.5 * (lo + hi)
        g, tr, rp = ok(mid)
        if g:
            lo, best, best_rep = mid, tr, rp
        else:
            hi = mid
    return best, best_rep, lo
