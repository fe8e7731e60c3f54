"""The law's feedback correction between cycles (:mod:`controller.law`): the notch at the cable
mode and the step limit's state, kept here without the compiled kernels so that a config can be
checked (``cableloop.app.compose``) without loading them."""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from cableloop.errors import ConfigError

__all__ = ["CorrectionShaping", "cable_notch", "NYQUIST_SHARE"]

NYQUIST_SHARE = 0.9
"""a notch's centre, and the upper edge of its band, stay below this share of the Nyquist frequency"""


def cable_notch(omega: float, T: float, width: float) -> tuple[float, float, float, float, float] | None:
    """The notch's biquad ``(b0, b1, b2, a1, a2)`` at the cable mode ``omega`` (rad/s) sampled every
    ``T``, of relative −3 dB width ``width``: the bilinear transform of (s² + ω²)/(s² + (width·ω) s + ω²),
    its centre prewarped (the form of scipy.signal.iirnotch, not imported: 1 s of every start-up).
    None for width 0, rigid cables (``omega`` inf) or a mode above :data:`NYQUIST_SHARE` of the
    Nyquist frequency (the loop cannot act there); ConfigError where the band would reach beyond
    it (the biquad would not be stable)."""
    w0 = omega * T
    if not (width > 0 and math.isfinite(omega) and w0 < NYQUIST_SHARE * math.pi):
        return None
    if width * w0 >= NYQUIST_SHARE * math.pi:
        raise ConfigError(f"control.cable_notch_width: {width:g} around the cable mode at {omega:.0f} rad/s reaches "
                          f"beyond the Nyquist frequency at control.rate {1.0 / T:g} Hz: at most "
                          f"{NYQUIST_SHARE * math.pi / w0:.3g}")
    beta = math.tan(0.5 * width * w0)
    g = 1.0 / (1.0 + beta)
    return g, -2.0 * g * math.cos(w0), g, -2.0 * g * math.cos(w0), 2.0 * g - 1.0


@dataclass
class CorrectionShaping:
    """The correction's shaping between cycles (:mod:`controller.law`): ``shape`` = the notch's biquad
    [b0, b1, b2, a1, a2] and the step limit (N per cycle on any actuator; inf: none); ``hist`` the
    state a law call reads, ``out`` where it writes this cycle's; the caller :meth:`commit` s once
    per cycle (a run-down evaluates the law twice)."""

    shape: np.ndarray
    hist: np.ndarray
    out: np.ndarray

    @classmethod
    def make(cls, d: int, step: float = math.inf, notch: tuple[float, float, float, float, float] | None = None
             ) -> CorrectionShaping:
        """For ``d`` axes; ``notch`` None: none (``[1, 0, 0, 0, 0]``)."""
        b = (1.0, 0.0, 0.0, 0.0, 0.0) if notch is None else notch
        return cls(np.array([*b, step], dtype=float), np.full((5, d), np.nan), np.full((5, d), np.nan))

    @classmethod
    def from_control(cls, d: int, T: float, slew: float, omega: float, width: float) -> CorrectionShaping:
        """From ``correction_slew`` (N/s; 0: no limit) at period ``T``, and :func:`cable_notch` at
        ``omega`` (rad/s) of relative −3 dB width ``width``."""
        return cls.make(d, slew * T if slew > 0 else math.inf, cable_notch(omega, T, width))

    def commit(self) -> None:
        self.hist, self.out = self.out, self.hist
