"""Time-optimal timing of a geometric path under the model's force limits (TOPP-RA).

A path ``p(s)`` (straight line or a spline through waypoints, ``s`` its length in
m) is given the fastest timing ``s(t)``, at rest at both ends, with

- every cable force of Eq. 10 ≥ ``margin`` (N) and every actuator force of Eq. 11
  within ``force_limit`` (both affine in ``s̈`` and ``ṡ²``:
  :mod:`cableloop.mechanism.path_dynamics`);
- the end-effector speed ``|ṗ|`` and the actuator speeds ``|l̇m|`` bounded;
- the path inside the hull, the static workspace and the stroke (geometric:
  checked before any timing).

The solver is ``toppra`` (reachability analysis; Pham & Pham, IEEE T-RO 2018),
with the constraints in its interpolation discretisation so they hold between
grid points as well. The time-optimal profile is bang-bang in ``s̈``: a step of
acceleration rings the elastic cables (slack comes 1-2 % below the rigid limit
after an abrupt start), so ``s(t)`` is filtered by two moving averages spanning
``smooth`` (s): the forces change at a bounded rate, the jerk is bounded.
The result is then checked as :func:`cableloop.controller.preflight.preflight`
checks a waypoint file (the spline ``hil --csv`` fits through the samples) and,
where the averaging cost margin, stretched in time by the least factor that
passes: the plan written is the plan the pre-flight accepts, and tight.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint
from toppra.interpolator import AbstractGeometricPath

from cableloop.config import ControlSection
from cableloop.controller.plan_limits import ACTUATOR_SPEED, HEADROOM, PlanLimits
from cableloop.controller.preflight import PreflightReport, elastic_accel, preflight
from cableloop.controller.trajectory import CSV_MAX_BYTES, MAX_PLAN_DURATION, Quintic, Trajectory, Waypoints
from cableloop.errors import ConfigError, InfeasibleError
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import inverse, jacobian
from cableloop.mechanism.path_dynamics import path_coefficients
from cableloop.mechanism.statics import in_workspace
from cableloop.textio import read_csv_numbers

__all__ = ["PlanLimits", "GeometricPath", "Plan", "plan", "load_path", "write_csv", "shortest_quintic",
           "constant_speed", "offer_fix", "optimal_duration", "ACTUATOR_SPEED", "HEADROOM"]

OUT_DT = 0.002
"""s: spacing of the written samples"""
GRID_STEP = 0.002
"""m of path per TOPP-RA grid stage (100 to 1000 stages)"""
PASSES = 2
"""boxes in the smoothing kernel: two make the forces' rate of change bounded and piecewise linear
(a triangular kernel), with no step of force rate at the binding cable's minimum"""
FINE = 4
"""the time law and the smoothing run at dt / FINE"""
MAX_PATH_LENGTH = 100.0
"""m: the longest path planned"""


class GeometricPath(AbstractGeometricPath):
    """``p(s)``, ``s`` ∈ [0, L] the length along the waypoints (m): a straight line through two
    points, else a cubic spline through them (periodic when the first and last coincide)."""

    def __init__(self, points: np.ndarray) -> None:
        pts = np.asarray(points, dtype=float)
        if pts.ndim != 2 or pts.shape[0] < 2 or not np.all(np.isfinite(pts)):
            raise ConfigError("path: expected at least two finite points")
        keep = np.concatenate([[True], np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9])
        pts = pts[keep]
        if pts.shape[0] < 2:
            raise ConfigError("path: all points coincide (nothing to move)")
        seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
        self.points = pts
        self.knots = np.concatenate([[0.0], np.cumsum(seg)])
        self.length = float(self.knots[-1])
        if not self.length <= MAX_PATH_LENGTH:
            raise ConfigError(f"path: {self.length:.4g} m long, longer than a path may be ({MAX_PATH_LENGTH:g} m)")
        self._line = pts.shape[0] == 2
        if not self._line:
            closed = pts.shape[0] >= 4 and np.linalg.norm(pts[0] - pts[-1]) < 1e-9
            if closed:
                pts = pts.copy()
                pts[-1] = pts[0]
            from scipy.interpolate import CubicSpline
            self._spl = CubicSpline(self.knots, pts, bc_type="periodic" if closed else "not-a-knot")

    @property
    def dof(self) -> int:
        return int(self.points.shape[1])

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, self.length])

    def __call__(self, s: np.ndarray | float, order: int = 0) -> np.ndarray:
        sa: np.ndarray = np.clip(np.asarray(s, dtype=float), 0.0, self.length)
        if not self._line:
            return np.asarray(self._spl(sa, order))
        e = (self.points[1] - self.points[0]) / self.length
        if order == 0:
            return self.points[0] + sa[..., None] * e
        return np.broadcast_to(e if order == 1 else np.zeros_like(e), sa.shape + e.shape).copy()


class _ModelConstraint(toppra.constraint.LinearConstraint):
    """Eq. 10 cable forces ≥ margin, Eq. 11 |fm| ≤ limit, speeds bounded; toppra's canonical form
    ``a u + b x + c = v``, ``F v ≤ g``, ``x ∈ xbound`` (u = s̈, x = ṡ²)."""

    def __init__(self, mech: Mechanism, lim: PlanLimits) -> None:
        super().__init__()
        self.mech, self.lim = mech, lim
        self.discretization_type = toppra.constraint.DiscretizationType.Interpolation
        n = mech.n
        eye = np.eye(n)
        z = np.zeros((n, n))
        self.F = np.block([[-eye, z, z], [z, -eye, z], [z, z, eye], [z, z, -eye]])
        self.g = np.concatenate([np.full(2 * n, -lim.margin), np.full(2 * n, lim.force_limit)])
        self.identical = True

    def compute_constraint_params(self, path: GeometricPath, gridpoints: np.ndarray, *args: Any, **kwargs: Any
                                  ) -> tuple[Any, ...]:
        co = path_coefficients(self.mech, path(gridpoints), path(gridpoints, 1), path(gridpoints, 2))
        xmax = _speed_bound(co.jl, path(gridpoints, 1), self.lim)
        xbound = np.stack([np.zeros_like(xmax), xmax], axis=1)
        return toppra.constraint.canlinear_colloc_to_interpolate(co.a, co.b, co.c, self.F, self.g, None, xbound,
                                                                 gridpoints, identical=True)


def _speed_bound(jl: np.ndarray, dp: np.ndarray, lim: PlanLimits) -> np.ndarray:
    """Largest ``ṡ²`` per point: ``|p′| ṡ ≤ speed_limit``, ``|Jl p′| ṡ ≤ actuator_speed``."""
    with np.errstate(divide="ignore"):
        x1 = lim.speed_limit ** 2 / np.sum(dp * dp, axis=-1)
        x2 = lim.actuator_speed ** 2 / np.max(jl * jl, axis=-1)
    return np.minimum(np.minimum(x1, x2), 1e12)


@dataclass
class Plan:
    """A timed path: samples ``t`` (M,), ``p`` (M, d) every :data:`OUT_DT`, and what bounds it."""

    t: np.ndarray
    p: np.ndarray
    length: float  # m
    duration: float  # s
    rigid_duration: float  # s, the bang-bang optimum before smoothing
    smooth: float  # s, the averaging window used
    stretch: float  # time scale applied after smoothing so the pre-flight passes (≥ 1)
    min_cable_force: float  # N, Eq. 10 along the written plan
    min_cable: str
    max_actuator_force: float  # N, Eq. 11
    max_speed: float  # m/s, |ṗ|
    max_actuator_speed: float  # m/s, |l̇m|
    max_jerk: float  # m/s³, |p⃛|
    binding: list[dict[str, Any]] = field(default_factory=list)
    """consecutive parts of the plan and the constraint that limits each: ``cable fa1``, ``actuator 2``,
    ``speed``, ``actuator speed 1`` or ``jerk`` (the smoothing window, nothing at its limit)"""
    preflight: PreflightReport | None = None

    def trajectory(self) -> Waypoints:
        """The plan as ``hil --csv`` reads it."""
        return Waypoints(self.t, self.p)

    def as_dict(self) -> dict[str, Any]:
        out = {k: getattr(self, k) for k in ("length", "duration", "rigid_duration", "smooth", "stretch",
                                              "min_cable_force", "min_cable", "max_actuator_force", "max_speed",
                                              "max_actuator_speed", "max_jerk", "binding")}
        out["min_cable_force_elastic"] = None if self.preflight is None else self.preflight.min_cable_force_elastic
        out["samples"] = int(self.t.shape[0])
        out["start"] = self.p[0].tolist()
        out["end"] = self.p[-1].tolist()
        return out


def _geometry(mech: Mechanism, path: GeometricPath, lim: PlanLimits) -> None:
    """InfeasibleError at the first path point outside the hull, the static workspace or the stroke."""
    s = np.linspace(0.0, path.length, max(200, int(path.length / 0.001) + 1))
    p = path(s)
    for ok, what in ((mech.contains(p, margin=-1e-9), "leaves the pulleys' hull"),
                     (in_workspace(mech, p, margin=lim.margin), f"leaves the static workspace with cable forces "
                                                                 f"≥ {lim.margin:g} N")):
        if not np.all(ok):
            i = int(np.argmin(ok))
            raise InfeasibleError(f"path {what} at {s[i]:.4f} m along it, p = {np.round(p[i], 5).tolist()} m")
    _, lm = inverse(mech, p)
    st = np.max(np.abs(lm), axis=-1)
    if np.max(st) > lim.stroke_limit:
        i = int(np.argmax(st))
        raise InfeasibleError(f"path needs actuator displacement {st[i]:.4g} m > stroke_limit {lim.stroke_limit:g} m "
                              f"at {s[i]:.4f} m along it, p = {np.round(p[i], 5).tolist()} m")


def _toppra(mech: Mechanism, path: GeometricPath, lim: PlanLimits, stages: int | None = None
            ) -> tuple[np.ndarray, np.ndarray]:
    """Grid ``s`` (N+1,) and ``ṡ`` there, at rest at both ends (``stages``: default by length)."""
    if stages is None:
        stages = int(min(1000, max(100, math.ceil(path.length / GRID_STEP))))
    grid = np.linspace(0.0, path.length, stages + 1)
    algo = toppra.algorithm.TOPPRA([_ModelConstraint(mech, lim)], path, gridpoints=grid,
                                   parametrizer="ParametrizeConstAccel")
    _, sd, _ = algo.compute_parameterization(0.0, 0.0)
    if sd is None or not np.all(np.isfinite(sd)):
        raise InfeasibleError("no timing of this path keeps every limit: at rest on it every force is within "
                              "limits, but no motion along it is (the controllable set is empty)")
    return grid, np.maximum(np.asarray(sd, dtype=float), 0.0)


def optimal_duration(mech: Mechanism, path: GeometricPath, lim: PlanLimits) -> float:
    """The rigid time-optimal duration (s) of ``path`` (TOPP-RA alone: no smoothing, no pre-flight);
    InfeasibleError where no timing exists."""
    _geometry(mech, path, lim)
    grid, sd = _toppra(mech, path, lim, stages=100)
    return _time_law(grid, sd, 1e-3)[1]


def _time_law(grid: np.ndarray, sd: np.ndarray, dt: float) -> tuple[np.ndarray, float]:
    """``s`` every ``dt`` from the grid's ``ṡ``: constant ``s̈`` per stage (exact for the solver's
    discretisation); returns the samples and the duration."""
    ds = np.diff(grid)
    dts = 2.0 * ds / (sd[:-1] + sd[1:])
    t_grid = np.concatenate([[0.0], np.cumsum(dts)])
    duration = float(t_grid[-1])
    if not duration <= MAX_PLAN_DURATION:
        raise InfeasibleError(f"the fastest timing takes {duration:.6g} s, longer than a plan may be "
                              f"({MAX_PLAN_DURATION:g} s)")
    u = (sd[1:] ** 2 - sd[:-1] ** 2) / (2.0 * ds)
    t = np.arange(0.0, duration + 0.5 * dt, dt)
    i = np.clip(np.searchsorted(t_grid, t, side="right") - 1, 0, len(ds) - 1)
    tau = t - t_grid[i]
    s = np.minimum(grid[i] + sd[i] * tau + 0.5 * u[i] * tau * tau, grid[-1])
    s[-1] = grid[-1]
    return np.maximum.accumulate(s), duration


def _average(s: np.ndarray, m: int) -> np.ndarray:
    """Moving average of width ``m`` samples, the ends held (rest before and after)."""
    if m <= 1:
        return s
    pad = np.concatenate([np.full(m - 1, s[0]), s, np.full(m - 1, s[-1])])
    c = np.concatenate([[0.0], np.cumsum(pad)])
    return (c[m:] - c[:-m]) / m


def _jerk(p: np.ndarray, dt: float) -> float:
    return float(np.max(np.linalg.norm(np.diff(p, 3, axis=0), axis=-1)) / dt ** 3) if len(p) > 3 else 0.0


def _round(t: np.ndarray, p: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The values as :func:`write_csv` writes them (so what is checked is what is run)."""
    return np.round(t, 9), np.round(p, 10)


def _speeds(mech: Mechanism, p: np.ndarray, v: np.ndarray) -> tuple[float, float]:
    lmd = np.einsum("...nd,...d->...n", jacobian(mech, p), v)
    return float(np.max(np.linalg.norm(v, axis=-1))), float(np.max(np.abs(lmd)))


def _passes(mech: Mechanism, ctl: ControlSection, lim: PlanLimits, traj: Trajectory
            ) -> tuple[bool, PreflightReport]:
    rep = preflight(mech, ctl, traj)
    s = traj.sample(np.arange(0.0, traj.duration + 0.5 * ctl.period, ctl.period))
    vmax, lmd = _speeds(mech, s.p, s.v)
    elastic = rep.min_cable_force if rep.min_cable_force_elastic is None else rep.min_cable_force_elastic
    ok = (not rep.hard_problems and min(rep.min_cable_force, elastic) >= lim.margin
          and rep.max_actuator_force <= lim.force_limit
          and vmax <= lim.speed_limit * (1 + 1e-9) and lmd <= lim.actuator_speed * (1 + 1e-9))
    return ok, rep


def _binding(mech: Mechanism, lim: PlanLimits, traj: Waypoints, dt: float, omega: float = math.inf
             ) -> list[dict[str, Any]]:
    """Per sample, the constraint with the least relative slack (below 3 %; else ``jerk``), as parts;
    a cable's force is the lower of Eq. 10's and the elastic one (cable mode ``omega``, rad/s)."""
    t = np.arange(0.0, traj.duration + 0.5 * dt, dt)
    s = traj.sample(t)
    n = mech.n
    fa, fb = dynamic_cable_forces(mech, s.p, s.a)
    ea, eb = dynamic_cable_forces(mech, s.p, elastic_accel(s.a, omega, dt))
    fa0, fb0 = dynamic_cable_forces(mech, s.p, np.zeros_like(s.a))
    f = np.minimum(np.concatenate([fa, fb], -1), np.concatenate([ea, eb], -1))
    f0 = np.concatenate([fa0, fb0], -1)
    cable = (f - lim.margin) / np.maximum(f0 - lim.margin, 1e-9)
    act = 1.0 - np.abs(actuator_force(mech, s.p, s.v, s.a)) / lim.force_limit
    speed = 1.0 - np.linalg.norm(s.v, axis=-1, keepdims=True) / lim.speed_limit
    lmd = np.abs(np.einsum("...nd,...d->...n", jacobian(mech, s.p), s.v))
    aspeed = 1.0 - lmd / lim.actuator_speed
    names = ([f"cable fa{i + 1}" for i in range(n)] + [f"cable fb{i + 1}" for i in range(n)]
             + [f"actuator {i + 1}" for i in range(n)] + ["speed"] + [f"actuator speed {i + 1}" for i in range(n)])
    r = np.concatenate([cable, act, speed, aspeed], axis=-1)
    k = np.argmin(r, axis=-1)
    label = np.where(r[np.arange(len(t)), k] < 0.03, k, -1)
    moving = np.linalg.norm(s.v, axis=-1) > 1e-6
    label = np.where(moving, label, -2)
    parts: list[dict[str, Any]] = []
    start = 0
    for i in range(1, len(t) + 1):
        if i == len(t) or label[i] != label[start]:
            if label[start] != -2:
                name = "jerk" if label[start] == -1 else names[label[start]]
                if parts and parts[-1]["constraint"] == name:
                    parts[-1]["to_t"] = float(t[i - 1])
                elif i - start >= 3 or not parts:
                    parts.append({"from_t": float(t[start]), "to_t": float(t[i - 1]), "constraint": name})
                else:
                    parts[-1]["to_t"] = float(t[i - 1])
            start = i
    return parts


def plan(mech: Mechanism, ctl: ControlSection, path: GeometricPath, lim: PlanLimits,
         dt: float = OUT_DT, progress: Callable[[str], None] | None = None) -> Plan:
    """The fastest timing of ``path`` within ``lim`` that the pre-flight accepts (see the module doc).
    Raises InfeasibleError (exit 3) naming the first point or limit that cannot be met."""
    lim.check()
    if path.dof != mech.d:
        raise ConfigError(f"path: expected points of {mech.d} coordinates for a {mech.kind} mechanism, "
                          f"got {path.dof}")
    note = progress or (lambda _m: None)
    _geometry(mech, path, lim)
    note("time-optimal parameterisation (TOPP-RA)")
    grid, sd = _toppra(mech, path, lim)
    fine = dt / FINE
    s, rigid = _time_law(grid, sd, fine)
    chk = lim.control(ctl)
    window = lim.smooth
    while True:
        sf = s
        if window > 0:
            for _ in range(PASSES):  # each pass: a box of window/PASSES; the kernel spans `window`
                sf = _average(sf, int(round(window / (PASSES * fine))) + 1)
        sf = np.concatenate([sf, np.full((-(len(sf) - 1)) % FINE, sf[-1])])[::FINE]  # every dt, the end kept
        p = path(sf)
        if lim.jerk is None or _jerk(p, dt) <= lim.jerk or window > 10.0:
            break
        window = max(2 * dt, window * 1.25)
    if lim.jerk is not None and _jerk(p, dt) > lim.jerk:
        raise InfeasibleError(f"--jerk {lim.jerk:g} m/s^3: not met with a smoothing window up to 10 s")
    t, p = _round(np.arange(len(sf)) * dt, p)
    note("checking against the pre-flight")
    ok, rep = _passes(mech, chk, lim, Waypoints(t, p))
    stretch = 1.0
    if not ok:
        lo, hi = 1.0, 1.05
        while not (ok := _passes(mech, chk, lim, Waypoints(t * hi, p))[0]):
            lo, hi = hi, hi * 1.25
            if hi > 4.0:
                raise InfeasibleError(f"the smoothed timing cannot be made feasible by slowing it down 4x "
                                      f"(pre-flight: {'; '.join(rep.problems) or 'speed limit'})")
        while hi / lo > 1.0005:
            mid = math.sqrt(lo * hi)
            if _passes(mech, chk, lim, Waypoints(t * mid, p))[0]:
                hi = mid
            else:
                lo = mid
        stretch = hi
        t = np.round(t * stretch, 9)
        ok, rep = _passes(mech, chk, lim, Waypoints(t, p))
    traj = Waypoints(t, p)
    omega = math.inf if rep.cable_mode_omega is None else rep.cable_mode_omega  # the pre-flight's, of this traj
    smp = traj.sample(np.arange(0.0, traj.duration + 0.5 * ctl.period, ctl.period))
    vmax, lmd = _speeds(mech, smp.p, smp.v)
    note("done")
    return Plan(t, p, path.length, float(t[-1]), rigid, window, stretch, rep.min_cable_force, rep.min_cable,
                rep.max_actuator_force, vmax, lmd, _jerk(smp.p, ctl.period),
                _binding(mech, lim, traj, ctl.period, omega), rep)


def load_path(path: Path, dim: int) -> GeometricPath:
    """Waypoints without time: CSV with the header ``x,y`` (planar) or ``x,y,z`` (spatial), m; a ``t``
    column first (a ``--csv`` waypoint file) is accepted and ignored."""
    want = ["x", "y", "z"][:dim]
    head, rows = read_csv_numbers(path, label=f"--path {path}", kind="path file", headers=[want, ["t", *want]],
                                  limit=CSV_MAX_BYTES)
    data = [r[len(head) - dim:] for r in rows]
    if len(data) < 2:
        raise ConfigError(f"--path {path}: expected at least two points")
    return GeometricPath(np.array(data))


def write_csv(pl: Plan, out: Path) -> None:
    """``t,x,y[,z]`` (s, m): the waypoint file ``hil --csv`` / ``run --csv`` read."""
    head = ["t", "x", "y", "z"][: pl.p.shape[1] + 1]
    with open(out, "w", newline="") as f:
        f.write(",".join(head) + "\n")
        for ti, pi in zip(pl.t, pl.p):
            f.write(f"{ti:.9f}," + ",".join(f"{x:.10f}" for x in pi) + "\n")


def shortest_quintic(mech: Mechanism, ctl: ControlSection, lim: PlanLimits, start: np.ndarray, end: np.ndarray,
                     rel: float = 1e-4) -> float:
    """The shortest duration (s) of the minimum-jerk move ``start → end`` (:class:`Quintic`) that passes
    the same checks as a plan, by bisection (every force's dynamic part scales with 1/T²)."""
    chk = lim.control(ctl)
    hi = 0.05
    while not _passes(mech, chk, lim, Quintic(start, end, hi))[0]:
        hi *= 2.0
        if hi > 1000.0:
            raise InfeasibleError("no quintic move this long is feasible")
    lo = hi / 2.0
    while hi / lo > 1 + rel:
        mid = math.sqrt(lo * hi)
        if _passes(mech, chk, lim, Quintic(start, end, mid))[0]:
            hi = mid
        else:
            lo = mid
    return hi


def constant_speed(mech: Mechanism, path: GeometricPath, lim: PlanLimits, points: int = 4000) -> float:
    """The highest constant speed ``ṡ`` (m/s along the path) at which every limit holds everywhere on it
    (``s̈ = 0``: the forces are ``b ṡ² + c``)."""
    s = np.linspace(0.0, path.length, points)
    co = path_coefficients(mech, path(s), path(s, 1), path(s, 2))
    n = mech.n
    x = float(np.min(_speed_bound(co.jl, path(s, 1), lim)))
    b, c = co.b, co.c
    with np.errstate(divide="ignore", invalid="ignore"):
        cab_b, cab_c = b[:, : 2 * n], c[:, : 2 * n]
        falling = cab_b < 0
        if np.any(falling):
            x = min(x, float(np.min((cab_c[falling] - lim.margin) / -cab_b[falling])))
        fb_, fc_ = b[:, 2 * n:], c[:, 2 * n:]
        up = np.where(fb_ > 0, (lim.force_limit - fc_) / fb_, np.inf)
        dn = np.where(fb_ < 0, (-lim.force_limit - fc_) / fb_, np.inf)
        x = min(x, float(np.min(up)), float(np.min(dn)))
    return math.sqrt(max(x, 0.0))


def offer_fix(mech: Mechanism, ctl: ControlSection, traj: Trajectory, rep: PreflightReport) -> PreflightReport:
    """For a refused point-to-point move (a cable-force or actuator-force limit): the shortest feasible
    ``--move-time`` of its quintic profile and the time-optimal duration (``cableloop plan``), in the
    report (``min_move_time``, ``optimal_move_time``) and its first problem. Others: ``rep`` unchanged."""
    if rep.ok or not isinstance(traj, Quintic) or any("hull" in p or "workspace" in p or "stroke" in p
                                                      or "finite" in p for p in rep.problems):
        return rep
    lim = PlanLimits.from_control(ctl)
    try:
        rep.min_move_time = shortest_quintic(mech, ctl, lim, traj.start, traj.end)
        rep.optimal_move_time = plan(mech, ctl, GeometricPath(np.stack([traj.start, traj.end])), lim).duration
    except (InfeasibleError, ConfigError):
        return rep
    rep.problems.insert(0, f"move time {traj.duration:g} s is too short: the shortest feasible --move-time of this "
                           f"quintic move is {rep.min_move_time:.3f} s; the time-optimal timing takes "
                           f"{rep.optimal_move_time:.3f} s at the same margin (cableloop plan --to "
                           f"{','.join(f'{x:g}' for x in traj.end)} --margin {ctl.tension_margin:g})")
    return rep
