"""Pre-flight check of a whole trajectory before anything moves.

Sampled at the control rate, with the paper's rigid model:
- every point inside the pulleys' hull and the static workspace (Eq. 7);
- every cable force of Eq. 10 along the planned motion ≥ ``[control]
  tension_margin``;
- every actuator force of Eq. 11 within ``force_limit``, every actuator
  displacement (Eqs. 1-2) within ``stroke_limit``;
- the trajectory's dominant frequency below the smallest section-6 natural
  frequency along the path (a warning: flagged, not refused).

For the paper's sinusoids the refusal names the section-5 limit: the maximum
feasible ``ω`` for that direction and amplitude.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cableloop.config import ControlSection
from cableloop.errors import InfeasibleError, WorkspaceError
from controller.trajectory import Sinusoid, Trajectory, dominant_frequency
from mechanism.dynamics import actuator_force, dynamic_cable_forces
from mechanism.frequency import feasible_frequency
from mechanism.geometry import Mechanism
from mechanism.kinematics import inverse
from mechanism.modes import g_matrix
from mechanism.statics import in_workspace

__all__ = ["PreflightReport", "preflight", "require_feasible"]


@dataclass
class PreflightReport:
    """Limits met (or not) by a trajectory; ``problems`` empty means feasible."""

    samples: int
    duration: float
    min_cable_force: float  # N, Eq. 10 along the plan
    min_cable_force_t: float  # s
    min_cable: str  # e.g. "fb2"
    max_actuator_force: float  # N, Eq. 11
    max_stroke: float  # m, |lm|
    dominant_omega: float  # rad/s
    min_natural_omega: float  # rad/s, section 6, along the path
    omega_max: float | None = None  # rad/s, section 5 (sinusoids only)
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ok"] = self.ok
        return d


def preflight(mech: Mechanism, ctl: ControlSection, traj: Trajectory, dt: float | None = None) -> PreflightReport:
    """Check ``traj`` against the limits of ``[control]``; never raises for a limit."""
    dt = 1.0 / ctl.rate if dt is None else dt
    t = np.arange(0.0, traj.duration + 0.5 * dt, dt)
    s = traj.sample(t)
    problems: list[str] = []
    warnings: list[str] = []
    inside = mech.contains(s.p, margin=-1e-9)
    if not np.all(inside):
        i = int(np.argmin(inside))
        problems.append(f"leaves the pulleys' hull at t = {t[i]:.4f} s, p = {np.round(s.p[i], 5).tolist()} m")
        return PreflightReport(len(t), traj.duration, float("nan"), float(t[i]), "", float("nan"), float("nan"),
                               float("nan"), float("nan"), problems=problems)
    static_ok = in_workspace(mech, s.p)
    if not np.all(static_ok):
        i = int(np.argmin(static_ok))
        problems.append(f"leaves the static workspace at t = {t[i]:.4f} s, p = {np.round(s.p[i], 5).tolist()} m")
    fa, fb = dynamic_cable_forces(mech, s.p, s.a)
    f = np.concatenate([fa, fb], axis=-1)
    k = int(np.argmin(f.min(axis=-1)))
    j = int(np.argmin(f[k]))
    n = mech.n
    cable = ("fa" if j < n else "fb") + str(j % n + 1)
    fmin = float(f[k, j])
    if fmin < ctl.tension_margin:
        problems.append(f"cable {cable} force {fmin:.4g} N < tension_margin {ctl.tension_margin:g} N "
                        f"(Eq. 10) at t = {t[k]:.4f} s, p = {np.round(s.p[k], 5).tolist()} m")
    fm = actuator_force(mech, s.p, s.v, s.a)
    fm_max = float(np.max(np.abs(fm)))
    if fm_max > ctl.force_limit:
        i = int(np.argmax(np.max(np.abs(fm), axis=-1)))
        problems.append(f"actuator force {fm_max:.4g} N > force_limit {ctl.force_limit:g} N (Eq. 11) "
                        f"at t = {t[i]:.4f} s")
    _, lm = inverse(mech, s.p)
    stroke = float(np.max(np.abs(lm)))
    if stroke > ctl.stroke_limit:
        i = int(np.argmax(np.max(np.abs(lm), axis=-1)))
        problems.append(f"actuator displacement {stroke:.4g} m > stroke_limit {ctl.stroke_limit:g} m "
                        f"at t = {t[i]:.4f} s")
    # Section 6 along the path (static poses only; outside, the problem above is reported).
    idx = np.unique(np.linspace(0, len(t) - 1, min(len(t), 200)).astype(int))
    pts = s.p[idx][static_ok[idx]]
    w_nat = float("nan")
    if len(pts):
        g = -g_matrix(mech, pts) / mech.mp
        w_nat = float(np.sqrt(max(np.min(np.linalg.eigvalsh(0.5 * (g + np.swapaxes(g, -1, -2)))), 0.0)))
    w_dom = dominant_frequency(traj, dt)
    if math.isfinite(w_nat) and w_dom >= w_nat:
        warnings.append(f"dominant frequency {w_dom:.4g} rad/s is at or above the smallest natural frequency "
                        f"{w_nat:.4g} rad/s along the path (section 6): expect resonance")
    rep = PreflightReport(len(t), traj.duration, fmin, float(t[k]), cable, fm_max, stroke, w_dom, w_nat,
                          problems=problems, warnings=warnings)
    if isinstance(traj, Sinusoid):
        try:
            lim = feasible_frequency(mech, traj.direction, traj.amplitude, margin=ctl.tension_margin)
            rep.omega_max = lim.omega_max
            if traj.omega > lim.omega_max:
                problems.insert(0, f"omega {traj.omega:.4g} rad/s exceeds the maximum feasible "
                                   f"omega_max = {lim.omega_max:.4g} rad/s for amplitude {traj.amplitude:g} m "
                                   f"along {np.round(traj.direction, 4).tolist()} (section 5, cable "
                                   f"{lim.critical_cable} first below {ctl.tension_margin:g} N)")
        except WorkspaceError as e:
            problems.append(str(e))
    return rep


def require_feasible(rep: PreflightReport, force: bool = False) -> None:
    """Raise InfeasibleError (exit 3) naming the limits unless ``force``."""
    if rep.problems and not force:
        raise InfeasibleError("pre-flight refused the trajectory (use --force to run it anyway):\n  - "
                              + "\n  - ".join(rep.problems))
