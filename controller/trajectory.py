"""Planned motions ``p(t)``, ``ṗ(t)``, ``p̈(t)`` that start and end at rest.

- :class:`Sinusoid`: the paper's ``p = A sin(ωt) e`` (section 5) inside a
  smooth envelope ``w(t)`` (quintic ramps over whole periods) so it starts
  and ends at rest at the reference; the steady part is exactly the paper's.
- :class:`Quintic`: a point-to-point move with zero velocity and acceleration
  at both ends (minimum-jerk profile ``10s³ - 15s⁴ + 6s⁵``).
- :class:`Waypoints`: time-stamped points (CSV ``t,x,y[,z]``) through a
  quintic B-spline clamped with ``ṗ = p̈ = 0`` at both ends.
- :class:`Sequence`: trajectories one after the other (e.g. an approach move
  from the measured pose to the start of the plan).

``sample(t)`` broadcasts over an array of times and clamps outside
``[0, duration]`` (at rest before and after).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from cableloop._jit import njit
from cableloop.errors import ConfigError
from cableloop.textio import read_csv_numbers

MAX_PLAN_DURATION = 86_400.0
"""s: the longest plan accepted (a day; the pre-flight samples it at the control rate)"""
CSV_MAX_BYTES = 64 << 20
"""the largest waypoint file read"""

__all__ = ["Trajectory", "Sinusoid", "Quintic", "Waypoints", "Sequence", "Sample", "smoothstep5", "sample1",
           "load_waypoints", "dominant_frequency"]


@dataclass(frozen=True)
class Sample:
    """``p, ṗ, p̈`` at times ``t``: arrays (..., d)."""

    t: np.ndarray
    p: np.ndarray
    v: np.ndarray
    a: np.ndarray


class Trajectory(Protocol):
    """Anything with a duration (s), a dimension and samples of ``p, ṗ, p̈``."""

    @property
    def duration(self) -> float: ...

    @property
    def dim(self) -> int: ...

    def sample(self, t: np.ndarray | float) -> Sample: ...


def smoothstep5(s: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Minimum-jerk ramp ``w(s) = 10s³ - 15s⁴ + 6s⁵`` on [0, 1] and its first two derivatives."""
    s = np.clip(s, 0.0, 1.0)
    w = s ** 3 * (10 - 15 * s + 6 * s * s)
    dw = 30 * s * s * (1 - s) ** 2
    ddw = 60 * s * (1 - s) * (1 - 2 * s)
    return w, dw, ddw


@njit(cache=True)
def _step5_nb(s):  # type: ignore[no-untyped-def]  # numba types it
    """Scalar :func:`smoothstep5`, for compiled callers (``_step5``: the same, plain Python)."""
    s = min(max(s, 0.0), 1.0)
    return s ** 3 * (10 - 15 * s + 6 * s * s), 30 * s * s * (1 - s) ** 2, 60 * s * (1 - s) * (1 - 2 * s)


_step5: Callable[[float], tuple[float, float, float]] = _step5_nb.py_func  # one source; no compile for Python callers


@njit(cache=True)
def _sinusoid1(e, p0, A, om, tr, duration, t):  # type: ignore[no-untyped-def]  # numba types it
    """:meth:`Sinusoid.sample` at one time, compiled (same formulas as ``_envelope``)."""
    t = min(max(t, 0.0), duration)
    w1, d1, dd1 = _step5_nb(t / tr)
    w2, d2, dd2 = _step5_nb((duration - t) / tr)
    w, dw, ddw = w1 * w2, (d1 * w2 - w1 * d2) / tr, (dd1 * w2 - 2 * d1 * d2 + w1 * dd2) / tr ** 2
    s, c = math.sin(om * t), math.cos(om * t)
    x = A * w * s
    xd = A * (dw * s + w * om * c)
    xdd = A * (ddw * s + 2 * dw * om * c - w * om * om * s)
    n = e.shape[0]
    p, v, a = np.empty(n), np.empty(n), np.empty(n)
    for j in range(n):
        p[j] = p0[j] + x * e[j]
        v[j] = xd * e[j]
        a[j] = xdd * e[j]
    return p, v, a


@njit(cache=True)
def _sinusoid2(e, p0, A, om, tr, duration, t1, t2):  # type: ignore[no-untyped-def]  # numba types it
    """:func:`_sinusoid1` at two times in one call (the cycle samples two: one dispatch less)."""
    return _sinusoid1(e, p0, A, om, tr, duration, t1), _sinusoid1(e, p0, A, om, tr, duration, t2)


Triple = tuple[np.ndarray, np.ndarray, np.ndarray]


def sample2(traj: Trajectory, t1: float, t2: float) -> tuple[Triple, Triple]:
    """:func:`sample1` at two times (one compiled call where the trajectory has one)."""
    f = getattr(traj, "sample2", None)
    if f is not None:
        return f(t1, t2)
    return sample1(traj, t1), sample1(traj, t2)


def sample1(traj: Trajectory, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``p, ṗ, p̈`` of any trajectory at one time (its scalar fast path if it has one)."""
    f = getattr(traj, "sample1", None)
    if f is not None:
        return f(t)
    s = traj.sample(t)
    return s.p, s.v, s.a


@dataclass(frozen=True)
class Sinusoid:
    """``p(t) = w(t) A sin(ωt) e`` (m); ``w`` ramps 0→1 over ``ramp_periods`` periods,
    holds for ``periods`` periods, and ramps back (whole periods: it ends at p = 0)."""

    direction: np.ndarray
    amplitude: float
    omega: float
    periods: int = 5
    ramp_periods: int = 2
    centre: np.ndarray | None = None
    dim: int = field(init=False)
    duration: float = field(init=False)
    _p0: np.ndarray = field(init=False, repr=False, compare=False)
    _kernel_args: tuple[Any, ...] = field(init=False, repr=False, compare=False)

    def __post_init__(self) -> None:
        e = np.asarray(self.direction, dtype=float)
        if not (self.omega > 0 and math.isfinite(self.omega)):
            raise ConfigError(f"--omega: expected a positive frequency (rad/s), got {self.omega}")
        if not (self.amplitude > 0 and math.isfinite(self.amplitude)):
            raise ConfigError(f"--amplitude: expected a positive amplitude (m), got {self.amplitude}")
        if not (0 <= self.periods < math.inf and 1 <= self.ramp_periods < math.inf):
            raise ConfigError("--periods must be >= 0 and --ramp-periods >= 1 (finite)")
        span = (2 * self.ramp_periods + self.periods) * 2 * math.pi / self.omega
        if not span <= MAX_PLAN_DURATION:
            raise ConfigError(f"--periods: {self.periods:g} periods at ω = {self.omega:g} rad/s last {span:.6g} s, "
                              f"longer than a plan may be ({MAX_PLAN_DURATION:g} s)")
        object.__setattr__(self, "direction", e / np.linalg.norm(e))
        object.__setattr__(self, "dim", e.shape[0])
        T = 2 * math.pi / self.omega
        object.__setattr__(self, "duration", (2 * self.ramp_periods + self.periods) * T)
        p0 = np.zeros(e.shape[0]) if self.centre is None else np.asarray(self.centre, dtype=float)
        object.__setattr__(self, "_p0", np.ascontiguousarray(p0, dtype=float))
        object.__setattr__(self, "_kernel_args", (self.direction, self._p0, float(self.amplitude), float(self.omega),
                                                  self.ramp_time, self.duration))

    @property
    def ramp_time(self) -> float:
        return self.ramp_periods * 2 * math.pi / self.omega

    def _envelope(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        tr = self.ramp_time
        w1, d1, dd1 = smoothstep5(t / tr)
        w2, d2, dd2 = smoothstep5((self.duration - t) / tr)
        return (w1 * w2, (d1 * w2 - w1 * d2) / tr,
                (dd1 * w2 - 2 * d1 * d2 + w1 * dd2) / tr ** 2)

    def sample1(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``p, ṗ, p̈`` at one time (the per-cycle path: one compiled call, fresh arrays)."""
        return _sinusoid1(*self._kernel_args, float(t))

    def sample2(self, t1: float, t2: float) -> tuple[Triple, Triple]:
        """:meth:`sample1` at two times, one compiled call."""
        return _sinusoid2(*self._kernel_args, float(t1), float(t2))

    def sample(self, t: np.ndarray | float) -> Sample:
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        w, dw, ddw = self._envelope(tt)
        s, c = np.sin(self.omega * tt), np.cos(self.omega * tt)
        A, om = self.amplitude, self.omega
        x = A * w * s
        xd = A * (dw * s + w * om * c)
        xdd = A * (ddw * s + 2 * dw * om * c - w * om * om * s)
        e = self.direction
        p0 = np.zeros(self.dim) if self.centre is None else np.asarray(self.centre, dtype=float)
        return Sample(tt, p0 + x[..., None] * e, xd[..., None] * e, xdd[..., None] * e)


@dataclass(frozen=True)
class Quintic:
    """Rest-to-rest move from ``start`` to ``end`` in ``duration`` s."""

    start: np.ndarray
    end: np.ndarray
    duration: float
    dim: int = field(init=False)

    def __post_init__(self) -> None:
        if not 0 < self.duration <= MAX_PLAN_DURATION:
            raise ConfigError(f"--move-time: expected a positive duration up to {MAX_PLAN_DURATION:g} s, "
                              f"got {self.duration}")
        object.__setattr__(self, "start", np.asarray(self.start, dtype=float))
        object.__setattr__(self, "end", np.asarray(self.end, dtype=float))
        object.__setattr__(self, "dim", self.start.shape[0])

    def sample1(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        T = self.duration
        w, dw, ddw = _step5(min(max(float(t), 0.0), T) / T)
        dp = self.end - self.start
        return self.start + w * dp, (dw / T) * dp, (ddw / T ** 2) * dp

    def sample(self, t: np.ndarray | float) -> Sample:
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        w, dw, ddw = smoothstep5(tt / self.duration)
        dp = self.end - self.start
        T = self.duration
        return Sample(tt, self.start + w[..., None] * dp, (dw / T)[..., None] * dp, (ddw / T ** 2)[..., None] * dp)


class Waypoints:
    """Quintic B-spline through time-stamped points, at rest at both ends."""

    def __init__(self, t: np.ndarray, points: np.ndarray) -> None:
        t = np.asarray(t, dtype=float)
        pts = np.asarray(points, dtype=float)
        if t.ndim != 1 or pts.ndim != 2 or pts.shape[0] != t.shape[0]:
            raise ConfigError("waypoints: expected times (m,) and points (m, d)")
        if t.shape[0] < 2:
            raise ConfigError("waypoints: need at least two points")
        if np.any(np.diff(t) <= 0):
            i = int(np.argmax(np.diff(t) <= 0)) + 1
            raise ConfigError(f"waypoints: time stamps must increase strictly (row {i + 1}: t = {t[i]})")
        self.t0 = float(t[0])
        self.duration = float(t[-1] - t[0])
        self.dim = pts.shape[1]
        self.points = pts
        tt = t - t[0]
        if t.shape[0] == 2:  # a spline of degree 5 needs more points: the straight quintic move
            self._q: Quintic | None = Quintic(pts[0], pts[1], self.duration)
            return
        self._q = None
        zero = np.zeros(self.dim)
        bc = ([(1, zero), (2, zero)], [(1, zero), (2, zero)])
        from scipy.interpolate import make_interp_spline
        self._spl = make_interp_spline(tt, pts, k=5, bc_type=bc)

    def sample(self, t: np.ndarray | float) -> Sample:
        if self._q is not None:
            return self._q.sample(t)
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        return Sample(tt, self._spl(tt), self._spl(tt, 1), self._spl(tt, 2))


def load_waypoints(path: Path, dim: int) -> Waypoints:
    """CSV with a header ``t,x,y`` (planar) or ``t,x,y,z`` (spatial); SI units."""
    want = ["t", "x", "y", "z"][: dim + 1]
    _, data = read_csv_numbers(path, label=f"--csv {path}", kind="waypoint file", headers=[want],
                               limit=CSV_MAX_BYTES)
    arr = np.array(data, dtype=float).reshape(-1, len(want))
    if arr.shape[0] and not arr[-1, 0] - arr[0, 0] <= MAX_PLAN_DURATION:
        raise ConfigError(f"--csv {path}: the waypoints span {arr[-1, 0] - arr[0, 0]:.6g} s, longer than a plan may "
                          f"be ({MAX_PLAN_DURATION:g} s): split it")
    return Waypoints(arr[:, 0], arr[:, 1:])


class Sequence:
    """Trajectories run one after the other; each must start where the previous ended."""

    def __init__(self, parts: list[Trajectory]) -> None:
        if not parts:
            raise ConfigError("trajectory: empty sequence")
        for a, b in zip(parts, parts[1:]):
            gap = np.linalg.norm(a.sample(a.duration).p - b.sample(0.0).p)
            if gap > 1e-9:
                raise ConfigError(f"trajectory: parts do not join ({gap:.3g} m apart)")
        self.parts = parts
        self.dim = parts[0].dim
        self.starts = np.cumsum([0.0] + [p.duration for p in parts[:-1]])
        self.duration = float(sum(p.duration for p in parts))

    def sample1(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        k, t = self._part(t)
        return sample1(self.parts[k], t - float(self.starts[k]))

    def sample2(self, t1: float, t2: float) -> tuple[Triple, Triple]:
        (k1, t1), (k2, t2) = self._part(t1), self._part(t2)
        if k1 == k2:
            s0 = float(self.starts[k1])
            return sample2(self.parts[k1], t1 - s0, t2 - s0)
        return self.sample1(t1), self.sample1(t2)

    def _part(self, t: float) -> tuple[int, float]:
        """(index of the part ``t`` falls in, ``t`` clamped to the sequence)."""
        t = min(max(float(t), 0.0), self.duration)
        k = len(self.parts) - 1
        while k > 0 and t < self.starts[k]:
            k -= 1
        return k, t

    def sample(self, t: np.ndarray | float) -> Sample:
        tt = np.clip(np.asarray(t, dtype=float), 0.0, self.duration)
        flat = np.atleast_1d(tt)
        idx = np.clip(np.searchsorted(self.starts, flat, side="right") - 1, 0, len(self.parts) - 1)
        p = np.empty(flat.shape + (self.dim,))
        v, a = np.empty_like(p), np.empty_like(p)
        for k, part in enumerate(self.parts):
            m = idx == k
            if np.any(m):
                s = part.sample(flat[m] - self.starts[k])
                p[m], v[m], a[m] = s.p, s.v, s.a
        if tt.ndim == 0:
            return Sample(tt, p[0], v[0], a[0])
        return Sample(tt, p, v, a)


def dominant_frequency(traj: Trajectory, dt: float = 1e-3) -> float:
    """Peak of the acceleration's spectrum (rad/s), zero-padded 8×: the steady
    sinusoid gives its ω; a rest-to-rest move gives ~1/duration. A long plan is judged on its
    first 2¹⁷ samples (131 s at 1 kHz: bounded memory)."""
    t = np.arange(0.0, min(traj.duration, ((1 << 17) - 1) * dt) + dt / 2, dt)
    a = traj.sample(t).a
    nfft = 8 * int(2 ** math.ceil(math.log2(max(t.shape[0], 2))))
    spec = np.sum(np.abs(np.fft.rfft(a, n=nfft, axis=0)) ** 2, axis=1)
    if not np.any(spec > 0):
        return 0.0
    return float(2 * math.pi * np.fft.rfftfreq(nfft, dt)[int(np.argmax(spec))])
