"""Pre-flight check of a whole trajectory before anything moves.

Sampled at the control rate, with the paper's rigid model:
- every point inside the pulleys' hull and the static workspace (Eq. 7);
- every cable force of Eq. 10 along the planned motion ≥ ``[control]
  tension_margin``;
- every actuator force of Eq. 11 within ``force_limit``, every actuator
  displacement (Eqs. 1-2) within ``stroke_limit``;
- the cable forces again with the cables' elasticity (``[control] cable_stiffness``; a soft
  limit): Eq. 10 at the acceleration the end-effector follows on its elastic cables, the plan's
  acceleration through the undamped cable mode (:mod:`mechanism.cable_mode`). A step in the
  plan's jerk (the start and end of a quintic move) rings that mode, and the cable forces swing
  about their rigid values by ~``mp·Δjerk/ω`` (module :func:`_elastic_filter`);
- the plan resolved by the sampling (refused otherwise, whatever ``--force``):
  the checks above and the controller see the plan only at its samples, so
  between two samples it must not accelerate beyond what they show
  (:func:`unresolved_accel`; a 1 ms move sampled at 1 kHz is a step the
  samples hide);
- resonance (a warning: flagged, not refused): the trajectory's dominant
  frequency near a lightly damped mode of the closed loop the controller runs
  (its gains at its rate, :mod:`controller.resonance`). The open-loop
  natural frequencies along the path, force mode (carriages moving with the
  end-effector, what a force-controlled prototype shows) and section 6, are
  reported; a trajectory above the lowest force-mode one gets a note (the
  feedback holds that mode);
- the derivative gain against the control period: ``kd·T ≤ KD_T_MAX``
  (refused). The EKF's velocity channel has a lightly damped mode at the
  Nyquist frequency when the rate is low (at 50 Hz with the default noise
  settings its steady-state gain is almost deadbeat: pole -0.99 in the
  one-axis model below), and derivative feedback drives it: in the lockstep
  HIL (planar, 50 Hz) a force oscillation
  at the Nyquist frequency grows for kd·T ≥ 0.6 and stays bounded for
  kd·T ≤ 0.5 (``tests/controller/test_preflight.py``). The 1 kHz defaults
  give 0.04.
- the disturbance estimate's bandwidth against the period, ``ω_b·T ≤
  DOB_T_MAX`` (refused, a soft limit);
- the estimator's Nyquist pole (a warning): the steady state of the EKF's
  per-axis model (white-noise acceleration ``process_accel``, position noise
  ``sigma_lm``, period T) is an α-β filter; its pole on the negative real
  axis near -1 means a velocity estimate that rings at the Nyquist
  frequency. Timing jitter of the samples (not in the model) excites it: at
  50 Hz over a real-time bus the default 2 µm gives a pole of -0.99 and a
  slowly growing force oscillation even at kd·T = 0.4; with ``sigma_lm`` set
  to the timing jitter times the speed (50 µm there) the pole is -0.82 and
  the run is clean. Flagged below ``NYQUIST_POLE_MIN``.

For the paper's sinusoids the refusal names the section-5 limit: the maximum
feasible ``ω`` for that direction and amplitude.
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from cableloop._jit import njit
from cableloop.config import ControlSection
from cableloop.controller.resonance import ZETA_LIGHT, loop_modes, near
from cableloop.controller.trajectory import MAX_PLAN_DURATION, Sinusoid, Trajectory, dominant_frequency
from cableloop.errors import InfeasibleError, WorkspaceError
from cableloop.mechanism.cable_mode import cable_mode
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces
from cableloop.mechanism.frequency import feasible_frequency
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import inverse
from cableloop.mechanism.modes import force_frequencies, g_matrix
from cableloop.mechanism.statics import in_workspace

__all__ = ["PreflightReport", "preflight", "require_feasible", "KD_T_MAX", "DOB_T_MAX", "NYQUIST_POLE_MIN",
           "estimator_gain", "estimator_poles",
           "unresolved_accel", "elastic_accel", "path_cable_mode"]

DOB_T_MAX = 0.05
"""largest ω_b·T of the disturbance estimate (``[control] disturbance_bandwidth`` × the period): an
estimate that moves more than 5 % of its error a cycle is no longer slow against the sampling
(at 1 kHz: 50 rad/s; the shipped 30 rad/s is 0.03)"""
KD_T_MAX = 0.5  # largest kd·T (derivative gain × control period) found stable; see the module docstring
NYQUIST_POLE_MIN = -0.9  # estimator poles below this (towards -1) are flagged


def estimator_gain(T: float, process_accel: float, sigma: float) -> np.ndarray:
    """Steady-state Kalman gain ``[α, β/T]`` of the EKF's per-axis model: constant
    velocity with white-noise acceleration (Q = q [[T⁴/4, T³/2], [T³/2, T²]],
    q = process_accel²) and position measurements of noise ``sigma``.

    The discrete Riccati equation of this model has a closed form in the tracking index
    ``λ = process_accel·T²/sigma`` (Kalata 1984; Bar-Shalom, Li & Kirubarajan, *Estimation
    with Applications to Tracking and Navigation*, §6.5): ``α = -(λ² + 8λ - (λ + 4)√(λ² + 8λ))/8``,
    ``β = (λ² + 4λ - λ√(λ² + 8λ))/4``. ``tests/controller/test_preflight.py`` checks it against
    scipy's ``solve_discrete_are``."""
    lam = process_accel * T * T / sigma
    r = math.sqrt(lam * lam + 8.0 * lam)
    alpha = -(lam * lam + 8.0 * lam - (lam + 4.0) * r) / 8.0
    beta = (lam * lam + 4.0 * lam - lam * r) / 4.0
    return np.array([alpha, beta / T])


def estimator_poles(T: float, process_accel: float, sigma: float) -> np.ndarray:
    """Poles of the steady-state estimator error, eig((I - L H) A)."""
    L = estimator_gain(T, process_accel, sigma)[:, None]
    A = np.array([[1.0, T], [0.0, 1.0]])
    return np.linalg.eigvals((np.eye(2) - L @ np.array([[1.0, 0.0]])) @ A)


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
    min_move_time: float | None = None  # s, shortest feasible duration of a refused quintic move
    optimal_move_time: float | None = None  # s, the time-optimal duration of that move (cableloop plan)
    min_force_omega: float | None = None  # rad/s, force mode (rigid_modes) along the path
    min_cable_force_elastic: float | None = None
    """N, Eq. 10 at the acceleration through the cable mode (None: rigid cables, ``cable_stiffness`` 0)"""
    cable_mode_omega: float | None = None
    """rad/s, the slowest cable mode along the path (:func:`mechanism.cable_mode.cable_mode`)"""
    unresolved_accel: float = 0.0
    """m/s², the most the plan's acceleration between two samples lies outside theirs
    (:func:`unresolved_accel`); refused above ``tension_margin / mp``"""
    loop_modes: list[dict[str, Any]] = field(default_factory=list)
    """the closed loop's modes (controller.resonance): name, omega (rad/s), zeta, pole"""
    notes: list[str] = field(default_factory=list)
    """information that needs no action"""
    problems: list[str] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    hard_problems: list[str] = field(default_factory=list)
    """the problems ``--force`` cannot override: hull and static workspace, stroke, actuator
    force, a non-finite plan, one the sampling does not resolve (each is also in ``problems``)"""

    @property
    def ok(self) -> bool:
        return not self.problems

    def as_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["ok"] = self.ok
        return d


CHUNK = 65_536
"""samples evaluated at once: the pre-flight of a day-long plan runs in bounded memory"""


@dataclass
class _Extremes:
    """The running extremes of the sampled checks over the chunks: (value, time, detail)."""

    nonfinite: float | None = None
    outside_hull: tuple[float, list[float]] | None = None
    outside_static: tuple[float, list[float]] | None = None
    fmin: tuple[float, float, int, list[float]] = (math.inf, 0.0, 0, [])
    fmin_elastic: tuple[float, float, int, list[float]] = (math.inf, 0.0, 0, [])
    """as ``fmin``, with the elastic cables (:func:`_elastic_filter`)"""
    unresolved: tuple[float, float, float] = (0.0, 0.0, 0.0)
    """(m/s², from, to s): the largest :func:`unresolved_accel` and its interval"""
    fm_max: tuple[float, float] = (0.0, 0.0)
    stroke: tuple[float, float] = (0.0, 0.0)
    path: list[np.ndarray] = field(default_factory=list)
    """static poses for section 6 (≤ 200 over the plan)"""


def unresolved_accel(t: np.ndarray, p: np.ndarray, v: np.ndarray, a: np.ndarray) -> np.ndarray:
    """m/s², per interval between consecutive samples ``t`` (M,) of ``p, ṗ, p̈`` (M, d): how far
    the plan's acceleration between them must lie outside the range of the two sampled ones.

    Over an interval of length h, three weighted means of ``p̈`` follow from the samples alone:
    ``Δṗ/h`` (uniform weight), ``2(Δp − ṗ₀h)/h²`` (weight 2(1 − s)) and ``2(ṗ₁h − Δp)/h²``
    (weight 2s). A mean lies within the range of what it averages, so each one's distance
    outside ``[min(p̈₀, p̈₁), max(p̈₀, p̈₁)]`` is a lower bound on how far the acceleration
    between the samples leaves what the samples show (per axis; the norm over the axes). It is
    zero for an acceleration that is linear or steps between the samples, ``~|p⁗|h²/8`` at
    a smooth extremum, and ``2|Δp|/h²`` for a move the samples do not see at all. Intervals of
    zero length (samples clipped to the plan's end) give 0."""
    h = np.diff(t)
    live = h > 0
    hh = np.where(live, h, 1.0)[:, None]
    dp, dv = np.diff(p, axis=0), np.diff(v, axis=0)
    lo, hi = np.minimum(a[:-1], a[1:]), np.maximum(a[:-1], a[1:])
    out = np.zeros_like(dp)
    for m in (dv / hh, 2.0 * (dp - v[:-1] * hh) / (hh * hh), 2.0 * (v[1:] * hh - dp) / (hh * hh)):
        out = np.maximum(out, np.maximum(m - hi, lo - m))
    return np.where(live, np.linalg.norm(out, axis=-1), 0.0)


def _elastic_filter(omega: float, dt: float) -> tuple[np.ndarray, np.ndarray]:
    """``(b, a)`` of ``H(s) = ω²/(s² + ω²)`` sampled every ``dt`` with a first-order hold (exact for
    an acceleration linear between samples, as a quintic's is at its jerk steps): the end-effector
    on its cables driven by the plan's acceleration, undamped (the cables' own damping is the
    plant's, not in the config; without it a ringing never decays, which errs on the safe side).

    ``H(z) = (z-1)²/(T z) · Z{H(s)/s²}`` with ``H(s)/s² = 1/s² - 1/(s² + ω²)``:
    ``H(z) = 1 - σ (z-1)²/(z² - 2cz + 1)``, ``c = cos ωT``, ``σ = sin(ωT)/(ωT)``."""
    c = math.cos(omega * dt)
    sig = math.sin(omega * dt) / (omega * dt)
    return np.array([1.0 - sig, 2.0 * (sig - c), 1.0 - sig]), np.array([1.0, -2.0 * c, 1.0])


@njit(cache=True)
def _biquad(b: np.ndarray, a: np.ndarray, x: np.ndarray, state: np.ndarray, y: np.ndarray) -> None:
    """``y`` (M, d) = the biquad ``(b, a)`` (a[0] = 1) over ``x`` (M, d) per column, from ``state``
    (4, d): the last two inputs and outputs, updated in place (a chunk continues the last)."""
    for j in range(x.shape[1]):
        x1, x2, y1, y2 = state[0, j], state[1, j], state[2, j], state[3, j]
        for i in range(x.shape[0]):
            v = b[0] * x[i, j] + b[1] * x1 + b[2] * x2 - a[1] * y1 - a[2] * y2
            x2, x1, y2, y1 = x1, x[i, j], y1, v
            y[i, j] = v
        state[0, j], state[1, j], state[2, j], state[3, j] = x1, x2, y1, y2


def _filter(filt: tuple[np.ndarray, np.ndarray], a: np.ndarray, state: np.ndarray) -> np.ndarray:
    out = np.empty_like(a)
    _biquad(filt[0], filt[1], np.ascontiguousarray(a, dtype=float), state, out)
    return out


def elastic_accel(a: np.ndarray, omega: float, dt: float) -> np.ndarray:
    """The acceleration the end-effector follows on elastic cables (:func:`_elastic_filter`) for
    plan accelerations ``a`` (M, d) every ``dt``, at rest at the first; ``a`` itself for rigid
    cables (``omega`` inf)."""
    if not math.isfinite(omega):
        return a
    return _filter(_elastic_filter(omega, dt), a, np.repeat(a[:1], 4, axis=0))


def _fmin_update(ex_f: tuple[float, float, int, list[float]], mech: Mechanism, t: np.ndarray, p: np.ndarray,
                 a: np.ndarray) -> tuple[float, float, int, list[float]]:
    """The running minimum of Eq. 10's cable forces over samples ``t`` at ``p``, ``a``."""
    fa, fb = dynamic_cable_forces(mech, p, a)
    f = np.concatenate([fa, fb], axis=-1)
    k = int(np.argmin(f.min(axis=-1)))
    j = int(np.argmin(f[k]))
    if f[k, j] < ex_f[0]:
        return float(f[k, j]), float(t[k]), j, np.round(p[k], 5).tolist()
    return ex_f


def _scan(mech: Mechanism, traj: Trajectory, dt: float, count: int, omega: float = math.inf) -> _Extremes:
    """The sampled checks over ``count`` samples every ``dt``; with a finite cable mode ``omega``
    (rad/s) also the elastic cable forces, on to one period of that mode after the plan's end
    (a jerk step at the end rings on while the end-effector holds)."""
    ex = _Extremes()
    filt = _elastic_filter(omega, dt) if math.isfinite(omega) else None
    zi: np.ndarray | None = None
    pick = set(np.unique(np.linspace(0, count - 1, min(count, 200)).astype(int)).tolist())
    last: tuple[np.ndarray, ...] | None = None  # the previous chunk's last sample (t, p, ṗ, p̈): intervals span chunks
    for i0 in range(0, count, CHUNK):
        t = np.arange(i0, min(count, i0 + CHUNK)) * dt
        s = traj.sample(t)
        bad = ~(np.isfinite(s.p).all(axis=-1) & np.isfinite(s.v).all(axis=-1) & np.isfinite(s.a).all(axis=-1))
        if bad.any():
            ex.nonfinite = float(t[int(np.argmax(bad))])
            return ex
        inside = mech.contains(s.p, margin=-1e-9)
        if not np.all(inside):
            i = int(np.argmin(inside))
            ex.outside_hull = (float(t[i]), np.round(s.p[i], 5).tolist())
            return ex
        cur = (np.broadcast_to(s.t, t.shape), s.p, s.v, s.a)
        joined = cur if last is None else tuple(np.concatenate([x, y]) for x, y in zip(last, cur))
        u = unresolved_accel(*joined)
        if len(u):
            i = int(np.argmax(u))
            if u[i] > ex.unresolved[0]:
                ex.unresolved = (float(u[i]), float(joined[0][i]), float(joined[0][i + 1]))
        last = tuple(x[-1:] for x in cur)
        static_ok = in_workspace(mech, s.p)
        if ex.outside_static is None and not np.all(static_ok):
            i = int(np.argmin(static_ok))
            ex.outside_static = (float(t[i]), np.round(s.p[i], 5).tolist())
        ex.fmin = _fmin_update(ex.fmin, mech, t, s.p, s.a)
        if filt is not None:
            if zi is None:  # at rest at the first sample's acceleration
                zi = np.repeat(np.atleast_2d(s.a[:1]), 4, axis=0).astype(float)
            ex.fmin_elastic = _fmin_update(ex.fmin_elastic, mech, t, s.p, _filter(filt, s.a, zi))
        fm = np.max(np.abs(actuator_force(mech, s.p, s.v, s.a)), axis=-1)
        i = int(np.argmax(fm))
        if fm[i] > ex.fm_max[0]:
            ex.fm_max = (float(fm[i]), float(t[i]))
        _, lm = inverse(mech, s.p)
        st = np.max(np.abs(lm), axis=-1)
        i = int(np.argmax(st))
        if st[i] > ex.stroke[0]:
            ex.stroke = (float(st[i]), float(t[i]))
        for g in sorted(pick.intersection(range(i0, i0 + len(t)))):
            if static_ok[g - i0]:
                ex.path.append(s.p[g - i0].copy())  # a copy: a view would keep the chunk alive
    if filt is not None and zi is not None and last is not None:
        tail = int(math.ceil(2.0 * math.pi / omega / dt)) + 1
        t_end = float(last[0][0]) + dt * np.arange(1, tail + 1)
        a_end = np.repeat(last[3], tail, axis=0)
        ex.fmin_elastic = _fmin_update(ex.fmin_elastic, mech, t_end, np.repeat(last[1], tail, axis=0),
                                       _filter(filt, a_end, zi))
    return ex


FORCE_MODE_POSES = 25
"""static poses of the path where the force-mode frequencies are evaluated"""


def _min_force_omega(mech: Mechanism, pts: np.ndarray) -> float | None:
    """The smallest force-mode natural frequency (rad/s) over up to :data:`FORCE_MODE_POSES`
    of the path's static poses ``pts``; None without any."""
    if not len(pts):
        return None
    pick = np.unique(np.linspace(0, len(pts) - 1, min(len(pts), FORCE_MODE_POSES)).astype(int))
    return float(force_frequencies(mech, pts[pick])[0].min())


CABLE_MODE_POSES = 25
"""poses of the plan (evenly in time) where the cable mode is evaluated; the slowest is used"""


def path_cable_mode(mech: Mechanism, kc: float, traj: Trajectory) -> float:
    """rad/s: the slowest cable mode over :data:`CABLE_MODE_POSES` poses of the plan inside the hull
    (inf for rigid cables; a plan leaving the hull is refused by the scan)."""
    if not kc > 0:
        return math.inf
    pts = traj.sample(np.linspace(0.0, traj.duration, CABLE_MODE_POSES)).p
    pts = pts[np.isfinite(pts).all(axis=-1) & mech.contains(pts, margin=1e-6)]
    return min((cable_mode(mech, kc, q) for q in pts), default=cable_mode(mech, kc))


def preflight(mech: Mechanism, ctl: ControlSection, traj: Trajectory, dt: float | None = None) -> PreflightReport:
    """Check ``traj`` against the limits of ``[control]``; never raises for a limit. The plan is
    sampled every ``dt`` (default T) as the loop samples it, up to the first sample at or past its
    end, in chunks of :data:`CHUNK` samples (bounded memory)."""
    dt = ctl.period if dt is None else dt
    problems: list[str] = []
    hard: list[str] = []
    nan = float("nan")

    def refuse(msg: str) -> None:
        problems.append(msg)
        hard.append(msg)

    if not 0 <= traj.duration <= MAX_PLAN_DURATION:
        refuse(f"the plan lasts {traj.duration:.6g} s, longer than a plan may be ({MAX_PLAN_DURATION:g} s)")
        return PreflightReport(0, traj.duration, nan, 0.0, "", nan, nan, nan, nan, problems=problems,
                               hard_problems=hard)
    count = int(math.ceil(traj.duration / dt - 1e-9)) + 1  # up to the first sample at or past the end
    omega = path_cable_mode(mech, ctl.cable_stiffness, traj)
    ex = _scan(mech, traj, dt, count, omega)
    if ex.nonfinite is not None:
        refuse(f"the plan is not finite (NaN or inf) at t = {ex.nonfinite:.4f} s")
        return PreflightReport(count, traj.duration, nan, ex.nonfinite, "", nan, nan, nan, nan,
                               problems=problems, hard_problems=hard)
    warnings: list[str] = []
    if ex.outside_hull is not None:
        refuse(f"leaves the pulleys' hull at t = {ex.outside_hull[0]:.4f} s, p = {ex.outside_hull[1]} m")
        return PreflightReport(count, traj.duration, nan, ex.outside_hull[0], "", nan, nan, nan, nan,
                               problems=problems, hard_problems=hard)
    if ex.outside_static is not None:
        refuse(f"leaves the static workspace at t = {ex.outside_static[0]:.4f} s, p = {ex.outside_static[1]} m")
    fmin, t_fmin, j, p_fmin = ex.fmin
    n = mech.n
    cable = ("fa" if j < n else "fb") + str(j % n + 1)
    if fmin < ctl.tension_margin:
        problems.append(f"cable {cable} force {fmin:.4g} N < tension_margin {ctl.tension_margin:g} N "
                        f"(Eq. 10) at t = {t_fmin:.4f} s, p = {p_fmin} m")
    fe, t_fe, je, p_fe = ex.fmin_elastic
    if math.isfinite(omega) and fmin >= ctl.tension_margin and fe < ctl.tension_margin:
        problems.append(f"cable {('fa' if je < n else 'fb') + str(je % n + 1)} force {fe:.4g} N < tension_margin "
                        f"{ctl.tension_margin:g} N at t = {t_fe:.4f} s, p = {p_fe} m on elastic cables: the "
                        f"plan's jerk steps ring the cable mode ({omega:.0f} rad/s at cable_stiffness "
                        f"{ctl.cable_stiffness:g} N/m), which Eq. 10 ({fmin:.4g} N) does not see; give the "
                        "move more time or a smoother start and end")
    fm_max = ex.fm_max[0]
    if fm_max > ctl.force_limit:
        refuse(f"actuator force {fm_max:.4g} N > force_limit {ctl.force_limit:g} N (Eq. 11) "
               f"at t = {ex.fm_max[1]:.4f} s")
    z, z0, z1 = ex.unresolved
    if mech.mp * z > ctl.tension_margin:
        refuse(f"the plan is not resolved at the control period {dt:g} s: between t = {z0:.6g} and {z1:.6g} s "
               f"its acceleration leaves what the samples show by at least {z:.4g} m/s² (mp × that = "
               f"{mech.mp * z:.3g} N > tension_margin {ctl.tension_margin:g} N), a motion the force checks and "
               "the controller do not see: give it more time")
    stroke = ex.stroke[0]
    if stroke > ctl.stroke_limit:
        refuse(f"actuator displacement {stroke:.4g} m > stroke_limit {ctl.stroke_limit:g} m "
               f"at t = {ex.stroke[1]:.4f} s")
    # Section 6 along the path (static poses only; outside, the problem above is reported).
    pts = np.array(ex.path)
    w_nat = float("nan")
    if len(pts):
        g = -g_matrix(mech, pts) / mech.mp
        w_nat = float(np.sqrt(max(np.min(np.linalg.eigvalsh(0.5 * (g + np.swapaxes(g, -1, -2)))), 0.0)))
    w_force = _min_force_omega(mech, pts)
    w_dom = dominant_frequency(traj, dt)
    modes = loop_modes(ctl.kp, ctl.kd, ctl.period)
    notes: list[str] = []
    for m in modes:
        if m.zeta < ZETA_LIGHT and near(w_dom, m):
            warnings.append(f"dominant frequency {w_dom:.4g} rad/s is near the closed-loop {m.name} mode at "
                            f"{m.omega:.4g} rad/s with damping {m.zeta:.3g} (kp = {ctl.kp:g} 1/s^2, kd = {ctl.kd:g} "
                            f"1/s at {ctl.rate:g} Hz): expect resonance; kd near 2*sqrt(kp) = "
                            f"{2 * math.sqrt(ctl.kp):.4g} 1/s damps it")
    if w_force is not None and w_dom >= w_force:
        loop = ", ".join(f"{m.omega:.3g} rad/s (damping {m.zeta:.2g})" for m in modes)
        notes.append(f"dominant frequency {w_dom:.4g} rad/s is above the lowest open-loop natural frequency "
                     f"along the path, {w_force:.4g} rad/s in force mode ({w_nat:.4g} rad/s in section 6): "
                     f"the feedback holds that mode (closed loop: {loop})")
    if ctl.kd / ctl.rate > KD_T_MAX:
        problems.append(f"control.kd = {ctl.kd:g} 1/s at control.rate = {ctl.rate:g} Hz gives kd·T = "
                        f"{ctl.kd / ctl.rate:.3g} > {KD_T_MAX:g}: the derivative feedback would drive the "
                        f"estimator's velocity mode at the Nyquist frequency (a growing force oscillation); "
                        f"use kd <= {KD_T_MAX * ctl.rate:g} 1/s or raise the rate")
    T = ctl.period
    if ctl.disturbance_bandwidth * T > DOB_T_MAX:
        problems.append(f"control.disturbance_bandwidth = {ctl.disturbance_bandwidth:g} rad/s at control.rate = "
                        f"{ctl.rate:g} Hz gives ω_b·T = {ctl.disturbance_bandwidth * T:.3g} > {DOB_T_MAX:g}: the "
                        f"disturbance estimate would not be slow against the sampling; use disturbance_bandwidth "
                        f"<= {DOB_T_MAX * ctl.rate:g} rad/s (0: off) or raise the rate")
    poles = estimator_poles(T, ctl.process_accel, ctl.sigma_lm)
    worst = float(min(poles.real[np.abs(poles.imag) < 1e-12], default=0.0))
    if worst < NYQUIST_POLE_MIN:
        warnings.append(f"estimator: the steady-state velocity estimate has a pole at {worst:.3f} (rings at the "
                        f"Nyquist frequency {ctl.rate / 2:g} Hz) with sigma_lm = {ctl.sigma_lm:g} m, "
                        f"process_accel = {ctl.process_accel:g} m/s^2 at {ctl.rate:g} Hz; sample timing jitter "
                        f"excites it: set sigma_lm to include jitter x speed, lower process_accel, or raise the rate")
    rep = PreflightReport(count, traj.duration, fmin, t_fmin, cable, fm_max, stroke, w_dom, w_nat,
                          min_force_omega=w_force, unresolved_accel=z,
                          min_cable_force_elastic=fe if math.isfinite(omega) else None,
                          cable_mode_omega=omega if math.isfinite(omega) else None,
                          loop_modes=[m.as_dict() for m in modes],
                          notes=notes, problems=problems, warnings=warnings, hard_problems=hard)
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
    """Raise InfeasibleError (exit 3) naming the limits; ``force`` overrides only the soft ones
    (feasible frequency, cable-force margin), never a hard one (``hard_problems``)."""
    if rep.hard_problems:
        soft = [p for p in rep.problems if p not in rep.hard_problems]
        raise InfeasibleError("pre-flight refused the trajectory (hard limits, --force does not override them):"
                              "\n  - " + "\n  - ".join(rep.hard_problems)
                              + ("\n  and (soft):\n  - " + "\n  - ".join(soft) if soft else ""))
    if rep.problems and not force:
        raise InfeasibleError("pre-flight refused the trajectory (use --force to run it anyway):\n  - "
                              + "\n  - ".join(rep.problems))
