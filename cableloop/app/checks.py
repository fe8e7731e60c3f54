"""The pre-flight as the commands run it: refused point-to-point moves come with their fix."""

from __future__ import annotations

from cableloop.config import ControlSection
from cableloop.controller.preflight import PreflightReport, preflight
from cableloop.controller.trajectory import Trajectory
from cableloop.mechanism.geometry import Mechanism

__all__ = ["checked_preflight"]


def checked_preflight(mech: Mechanism, ctl: ControlSection, traj: Trajectory) -> PreflightReport:
    """:func:`preflight`; when it refuses a quintic move for a force limit, the report also names the
    shortest feasible ``--move-time`` and the time-optimal duration (the planner is imported only then)."""
    rep = preflight(mech, ctl, traj)
    if not rep.ok:
        from cableloop.controller.planner import offer_fix

        rep = offer_fix(mech, ctl, traj, rep)
    return rep
