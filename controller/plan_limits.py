"""What a plan must respect, and the planner's defaults (no solver imported: the commands'
help texts and the report read these without loading toppra)."""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

from cableloop.config import ControlSection
from cableloop.errors import ConfigError
from cableloop.firmware_iface.frames import signal_range

__all__ = ["PlanLimits", "ACTUATOR_SPEED", "HEADROOM", "SMOOTH"]

ACTUATOR_SPEED = signal_range("STATUS1", "Velocity")[1]
"""m/s: the largest carriage speed the wire can report (STATUS1.Velocity): the default |l̇m| bound"""
HEADROOM = 0.25
"""N above ``[control] tension_margin``: the default margin of ``cableloop plan``, so the controller's
tension guard (which acts on the estimated tension falling below ``tension_margin``) is not tripped by
estimation noise on a plan that touches its margin"""
SMOOTH = 0.03
"""s: default smoothing window of ``s(t)``, about two periods of the configs' slowest cable mode
(~60 Hz): in HIL, moves at the limit go slack with 0.02 s and keep the true tension within 0.45 N
of the margin with 0.025-0.035 s, both configs (docs/planner.md)"""


@dataclass(frozen=True)
class PlanLimits:
    """What a plan must respect (SI units)."""

    margin: float  # N, every cable force (Eq. 10) ≥ margin
    force_limit: float  # N, |fm| (Eq. 11)
    stroke_limit: float  # m, |lm|
    speed_limit: float = math.inf  # m/s, |ṗ|
    actuator_speed: float = ACTUATOR_SPEED  # m/s, |l̇m|
    smooth: float = SMOOTH  # s, averaging window of s(t) (0: the bang-bang optimum)
    jerk: float | None = None  # m/s³: if set, the window is widened until |p⃛| ≤ jerk

    @classmethod
    def from_control(cls, ctl: ControlSection, **over: Any) -> PlanLimits:
        """The config's ``tension_margin``, ``force_limit``, ``stroke_limit``; ``over`` replaces any field
        (``None`` values are ignored)."""
        base = cls(ctl.tension_margin, ctl.force_limit, ctl.stroke_limit)
        return replace(base, **{k: v for k, v in over.items() if v is not None})

    def check(self) -> None:
        """ConfigError naming the first bad value."""
        checks = (("--margin", self.margin, math.isfinite(self.margin) and self.margin >= 0, "N >= 0"),
                  ("--speed-limit", self.speed_limit, self.speed_limit > 0, "m/s > 0"),
                  ("--actuator-speed", self.actuator_speed, self.actuator_speed > 0, "m/s > 0"),
                  ("--smooth", self.smooth, 0 <= self.smooth <= 10, "s in [0, 10]"),
                  ("--jerk", self.jerk, self.jerk is None or (math.isfinite(self.jerk) and self.jerk > 0),
                   "m/s^3 > 0, finite"))
        for name, v, ok, want in checks:
            if not ok:
                raise ConfigError(f"{name}: expected {want}, got {v}")

    def control(self, ctl: ControlSection) -> ControlSection:
        """``ctl`` with this margin and these limits (what the plan is checked against)."""
        return replace(ctl, tension_margin=self.margin, force_limit=self.force_limit,
                       stroke_limit=self.stroke_limit)
