"""The plant: cable loops as built (Fig. 2), elastic unilateral cables, RK4.

Independent of the controller's model (``mechanism.dynamics`` is not used):
it shares only the pulley geometry. Per loop ``i`` the coordinates are the
carriage position ``x_i`` (the actuator displacement, encoder ``lm``), the
moving-pulley/spring-end position ``h_i`` (spring deformation ``δ``) and the
end-effector ``p``. Geometric path lengths of the two sides, from the
end-effector to the carriage, relative to the reference configuration:

    ℓa_i = |P A_i| - |Po A_i| - 2 h_i + x_i      ℓb_i = |P B_i| - |Po B_i| - 2 h_i - x_i

(both zero for inextensible cables: Eqs. 1-2). A side is a linear elastic
Kelvin-Voigt cable that carries no compression: ``T = max(0, kc·s + kc·τ·ṡ)`` for
stretch ``s = ℓ - ℓ0 > 0``, else 0 (slack), with ``kc = EA / L`` of that side's own
length ``L`` (pulley to end-effector plus the routing to its carriage, ``size``; the loop
fixes a side's material length, so ``kc`` is constant in time but differs between sides
of an asymmetric layout) and ``τ`` the cable's retardation time. The natural length
``ℓ0`` gives tension ``fo_i/4`` at the reference. Equations of motion (generalised
forces ``-T ∂ℓ/∂q``), every parameter per loop/carriage:

    mp p̈    = Σ Ta_i sa_i + Tb_i sb_i + f_ext + mp g
    mh ḧ_i   = 2 Ta_i + 2 Tb_i - (fo_i + k_i h_i)         (pulleys + spring end, mass mh)
    mm_i ẍ_i = fm_i + Tb_i - Ta_i - friction_i - stroke stop   (force mode)
             = stiff PD to the safe-state reference    (safe state: from the carriage's
               position and velocity at entry, decelerating at the node's safe_decel to rest)

Carriage friction: viscous ``b_i ẋ`` plus Coulomb with a Stribeck breakaway,
``(Fc_i + (Fs_i - Fc_i) exp(-(ẋ/vs)²)) tanh(ẋ / 1 mm/s)``.

Integrated with classical RK4 at a fixed step (numba-compiled): explicit but
well inside its stability limit for these stiffnesses (checked at start-up). Strict IEEE
arithmetic (no ``fastmath``: it bought no speed here and let the JIT and the ahead-of-time
module round differently), so a run repeats bit for bit on either.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from cableloop._jit import njit
from cableloop.config import PerActuator, per_actuator
from cableloop.errors import ConfigError
from cableloop.mechanism.geometry import Mechanism

__all__ = ["PlantParams", "Plant", "Truth"]

HOLD_STIFFNESS = 2.0e4  # N/m, brake/position-hold servo of a carriage in safe state
SAFE_EASE = 0.8
"""the safe state's ease towards rest asks for this fraction of its jerk limit (c/cl_node.c: CL_SAFE_EASE):
with the whole limit, a stepped profile lags the curve and drops ~30 jerk steps of acceleration at rest"""
STOP_STIFFNESS = 1.0e5  # N/m, end stops beyond the stroke


@dataclass(frozen=True)
class PlantParams:
    """The plant's own parameters beyond the mechanism (``[sim]``)."""

    cable_ea: float = 2.0e4  # N
    cable_damping: float | None = None  # damping ratio of a segment against the pulley mass (set: used instead)
    pulley_mass: float = 0.01  # kg
    friction: PerActuator = 0.0  # N, Coulomb, in motion
    viscous: PerActuator = 0.0  # N·s/m
    force_max: float = 150.0  # N
    stroke: float = 0.45  # m
    dt: float = 1e-4  # s
    cable_mode_damping: float = 0.03  # damping ratio of the end-effector-on-cable mode
    breakaway: PerActuator | None = None  # N, static friction (None: = friction)
    stribeck_speed: float = 0.01  # m/s


def _no_friction(n: int) -> np.ndarray:
    """A friction table of :func:`_deriv` with none (the Stribeck speed 1, never divided by 0)."""
    return np.array([np.zeros(n), np.zeros(n), np.ones(n)])


@dataclass(frozen=True)
class Truth:
    """Ground truth at time ``t`` (SI)."""

    t: float
    p: np.ndarray
    v: np.ndarray
    lm: np.ndarray
    delta: np.ndarray
    tension_a: np.ndarray
    tension_b: np.ndarray
    min_tension: float  # over the last advance
    slack_events: int  # taut → slack transitions so far


@njit(cache=True, error_model="numpy", inline="always")
def _tensions(y, n, d, A, B, la0, lb0, kc, cc, l0a, l0b, broken, ta, tb, sa, sb):
    """Segment tensions; ``kc``, ``cc`` (2n,): stiffness and damping of sides a1..an, b1..bn."""
    for i in range(n):
        La = 0.0
        Lb = 0.0
        for j in range(d):
            da = A[i, j] - y[j]
            db = B[i, j] - y[j]
            La += da * da
            Lb += db * db
        La = math.sqrt(La)
        Lb = math.sqrt(Lb)
        dLa = 0.0
        dLb = 0.0
        for j in range(d):
            sa[i, j] = (A[i, j] - y[j]) / La
            sb[i, j] = (B[i, j] - y[j]) / Lb
            dLa -= sa[i, j] * y[d + j]
            dLb -= sb[i, j] * y[d + j]
        x = y[2 * d + i]
        xd = y[2 * d + n + i]
        h = y[2 * d + 2 * n + i]
        hd = y[2 * d + 3 * n + i]
        s_a = (La - la0[i] - 2.0 * h + x) - l0a[i]
        s_b = (Lb - lb0[i] - 2.0 * h - x) - l0b[i]
        v_a = dLa - 2.0 * hd + xd
        v_b = dLb - 2.0 * hd - xd
        t_a = kc[i] * s_a + cc[i] * v_a if s_a > 0.0 else 0.0
        t_b = kc[n + i] * s_b + cc[n + i] * v_b if s_b > 0.0 else 0.0
        ta[i] = t_a if (t_a > 0.0 and broken[i] == 0) else 0.0
        tb[i] = t_b if (t_b > 0.0 and broken[n + i] == 0) else 0.0


@njit(cache=True, error_model="numpy", inline="always")
def _rates(y, dy, n, d, geometry, params, inputs, work):
    """:func:`_deriv` with its arguments in four tuples: ``geometry`` = (A, B, la0, lb0), ``params`` =
    (mp, mm, mh, fo, ks, kc, cc, l0a, l0b), ``inputs`` = (broken, fm, hold, xhold, kh, dh, fric, visc,
    stroke, kstop, fext), ``work`` = (ta, tb, sa, sb). A call with more than 30 arguments compiles
    to a star-args call (CPython's stack limit), which numba can neither inline nor pass cheaply:
    the integrator's call sites stay under it."""
    A, B, la0, lb0 = geometry
    mp, mm, mh, fo, ks, kc, cc, l0a, l0b = params
    broken, fm, hold, xhold, kh, dh, fric, visc, stroke, kstop, fext = inputs
    ta, tb, sa, sb = work
    _tensions(y, n, d, A, B, la0, lb0, kc, cc, l0a, l0b, broken, ta, tb, sa, sb)
    for j in range(d):
        f = fext[j]
        for i in range(n):
            f += ta[i] * sa[i, j] + tb[i] * sb[i, j]
        dy[j] = y[d + j]
        dy[d + j] = f / mp
    for i in range(n):
        x = y[2 * d + i]
        xd = y[2 * d + n + i]
        h = y[2 * d + 2 * n + i]
        hd = y[2 * d + 3 * n + i]
        if hold[i] != 0:  # the servo follows the safe-state reference (xhold[0], xhold[1])
            fa = -kh * (x - xhold[0, i]) - dh[i] * (xd - xhold[1, i])
        else:
            fa = fm[i] - visc[i] * xd
            fc, fs = fric[0, i], fric[1, i]
            if fc != 0.0 or fs != 0.0:  # Coulomb + Stribeck breakaway, smoothed over 1 mm/s
                vr = xd / fric[2, i]
                fa -= (fc + (fs - fc) * math.exp(-vr * vr)) * math.tanh(xd / 1e-3)
        if x > stroke:
            fa -= kstop * (x - stroke) + 2.0 * math.sqrt(kstop * mm[i]) * xd
        elif x < -stroke:
            fa -= kstop * (x + stroke) + 2.0 * math.sqrt(kstop * mm[i]) * xd
        dy[2 * d + i] = xd
        dy[2 * d + n + i] = (fa + tb[i] - ta[i]) / mm[i]
        dy[2 * d + 2 * n + i] = hd
        dy[2 * d + 3 * n + i] = (2.0 * ta[i] + 2.0 * tb[i] - (fo[i] + ks[i] * h)) / mh


@njit(cache=True, error_model="numpy")
def _deriv(y, dy, n, d, A, B, la0, lb0, mp, mm, mh, fo, ks, kc, cc, l0a, l0b, broken, fm, hold, xhold,
           kh, dh, fric, visc, stroke, kstop, fext, ta, tb, sa, sb):
    """ẏ; ``mm``, ``fo``, ``ks``, ``dh`` (n,) per carriage/loop; ``fric`` (3, n): Coulomb, breakaway
    and Stribeck speed per carriage; ``visc`` (n,). The flat form of :func:`_rates`, for Python callers."""
    _rates(y, dy, n, d, (A, B, la0, lb0), (mp, mm, mh, fo, ks, kc, cc, l0a, l0b),
           (broken, fm, hold, xhold, kh, dh, fric, visc, stroke, kstop, fext), (ta, tb, sa, sb))


@njit(cache=True, error_model="numpy", inline="always")
def _safe_reference(xh, i, dt):
    """One step of carriage ``i``'s safe-state reference ``xh[0..2, i]`` = (x, v, a): from the
    carriage's position, velocity and acceleration at entry, the acceleration moves at most
    ``xh[4, i]`` (jerk, m/s³) per second towards braking at ``xh[3, i]`` (m/s²), eased so that
    ``v`` and ``a`` reach 0 together (``|a| ≤ √(2·SAFE_EASE·jerk·|v|)``: the ease curve asks for
    less than the jerk limit, so a discrete step can follow it to rest); then rest. No step in the
    carriage's acceleration: that step is what rings the cable mode into slack."""
    v, a, amax, jerk = xh[1, i], xh[2, i], xh[3, i], xh[4, i]
    sgn = 1.0 if v > 0.0 else (-1.0 if v < 0.0 else (-1.0 if a > 0.0 else 1.0))
    target = -sgn * min(amax, math.sqrt(2.0 * SAFE_EASE * jerk * abs(v)))
    da = target - a
    step = jerk * dt
    a_new = a + (step if da > step else (-step if da < -step else da))
    v_new = v + 0.5 * (a + a_new) * dt
    if v_new * v < 0.0 or (v == 0.0 and abs(a_new) <= step):  # at rest
        v_new, a_new = 0.0, 0.0
    xh[0, i] += 0.5 * (v + v_new) * dt
    xh[1, i] = v_new
    xh[2, i] = a_new


@njit(cache=True, error_model="numpy", inline="always")
def _tension_stats(ta, tb, n, broken, taut, stats):
    """Track the minimum tension and count taut → slack transitions (after each step)."""
    for i in range(n):
        for side in range(2):
            t = ta[i] if side == 0 else tb[i]
            if t < stats[0]:
                stats[0] = t
            k = side * n + i
            if t > 0.0:
                taut[k] = 1
            elif taut[k] == 1 and broken[k] == 0:
                taut[k] = 0
                stats[1] += 1


@njit(cache=True, error_model="numpy")
def _advance(y, steps, dt, n, d, A, B, la0, lb0, mp, mm, mh, fo, ks, kc, cc, l0a, l0b, broken, fm, hold,
             xhold, kh, dh, fric, visc, stroke, kstop, fext, taut, stats):
    """RK4 ``steps`` times; stats = [min tension, slack events]; taut: per-segment flags."""
    m = y.shape[0]
    k = np.empty((4, m))
    yt = np.empty(m)
    ta = np.empty(n)
    tb = np.empty(n)
    sa = np.empty((n, d))
    sb = np.empty((n, d))
    geometry = (A, B, la0, lb0)
    params = (mp, mm, mh, fo, ks, kc, cc, l0a, l0b)
    inputs = (broken, fm, hold, xhold, kh, dh, fric, visc, stroke, kstop, fext)
    work = (ta, tb, sa, sb)
    for step in range(steps):
        for stage in range(4):  # k[0..3] of RK4, one call site of the inlined rates
            if stage == 0:
                for q in range(m):
                    yt[q] = y[q]
            else:
                c = dt if stage == 3 else 0.5 * dt
                for q in range(m):
                    yt[q] = y[q] + c * k[stage - 1, q]
            _rates(yt, k[stage], n, d, geometry, params, inputs, work)
            if stage == 0 and step > 0:  # k1's tensions are those at the end of the previous step
                _tension_stats(ta, tb, n, broken, taut, stats)
        for q in range(m):
            y[q] += dt / 6.0 * (k[0, q] + 2.0 * k[1, q] + 2.0 * k[2, q] + k[3, q])
        for i in range(n):
            if hold[i] != 0 and (xhold[1, i] != 0.0 or xhold[2, i] != 0.0):
                _safe_reference(xhold, i, dt)
    _tensions(y, n, d, A, B, la0, lb0, kc, cc, l0a, l0b, broken, ta, tb, sa, sb)
    _tension_stats(ta, tb, n, broken, taut, stats)



def _newton(f: Callable[[np.ndarray], np.ndarray], z0: np.ndarray, tol: float = 1e-13,
            iterations: int = 60) -> np.ndarray | None:
    """A root of ``f`` (scaled to order 1) by Newton's method with a forward-difference
    Jacobian and a halving line search; None when it does not reach ``max|f| ≤ tol`` (the
    caller falls back to MINPACK). The static equilibrium is a smooth 3n-unknown system that
    converges in a few steps from the inextensible guess."""
    z = np.array(z0, dtype=float)
    r = f(z)
    m = z.size
    for _ in range(iterations):
        if float(np.max(np.abs(r))) <= tol:
            return z
        J = np.empty((m, m))
        for k in range(m):
            h = 1e-7 * max(1.0, abs(z[k]))
            dz = np.zeros(m)
            dz[k] = h
            J[:, k] = (f(z + dz) - r) / h
        try:
            step = np.linalg.solve(J, -r)
        except np.linalg.LinAlgError:
            return None
        t, norm = 1.0, float(r @ r)
        while True:
            zn = z + t * step
            rn = f(zn)
            if float(rn @ rn) < norm or t < 1e-6:
                break
            t *= 0.5
        if not float(rn @ rn) < norm:
            return z if float(np.max(np.abs(r))) <= 1e3 * tol else None
        z, r = zn, rn
    return z if float(np.max(np.abs(r))) <= tol else None


class Plant:
    """The physical mechanism; ``advance(duration)`` with the current inputs.

    Inputs: ``fm`` (N, saturated at ``force_max``), ``hold`` flags (safe
    state per carriage), ``f_ext`` (N), ``broken`` (per segment a1..an, b1..bn).
    The input arrays are bound to the compiled kernel once: change them in
    place (``plant.f_ext[:] = …``), never rebind them.
    """

    def __init__(self, mech: Mechanism, params: PlantParams, gravity: np.ndarray | None = None) -> None:
        self.mech, self.params = mech, params
        n, d = mech.n, mech.d
        self.n, self.d = n, d
        self.seg_length = np.concatenate([mech.la0, mech.lb0]) + mech.size
        """(2n,) m, each side's cable length: pulley to end-effector plus the routing to its carriage"""
        self.kc = params.cable_ea / self.seg_length  # N/m, per side (a1..an, b1..bn)
        self.mm = mech.mm_i
        self.fo = mech.fo_i
        self.ks = mech.k_i
        self.kh = HOLD_STIFFNESS
        self.dh = 2.0 * np.sqrt(HOLD_STIFFNESS * self.mm)
        self.visc = np.array(per_actuator(params.viscous, n))
        coulomb = per_actuator(params.friction, n)
        breakaway = coulomb if params.breakaway is None else per_actuator(params.breakaway, n)
        self.fric = np.array([coulomb, breakaway, (params.stribeck_speed,) * n])
        """(3, n) per carriage: Coulomb friction (N), breakaway (N), Stribeck speed (m/s)"""
        self.cc = np.zeros(2 * n)  # N·s/m per side: set from the cable modes once settled
        self.l0a = -self.fo / 4 / self.kc[:n]  # natural lengths: tension fo_i/4 at the reference (h = x = 0)
        self.l0b = -self.fo / 4 / self.kc[n:]
        w_max = math.sqrt(8 * float(np.max(self.kc)) / params.pulley_mass)  # fastest: a pulley between 4 sides
        if w_max * params.dt > 2.0:
            raise ConfigError(f"sim.physics_rate: step {params.dt:g} s is too long for cables of "
                              f"{float(np.max(self.kc)):.3g} N/m and pulley mass {params.pulley_mass:g} kg "
                              f"(RK4 needs ω·dt < 2.8; here ω = {w_max:.4g} rad/s): raise physics_rate")
        self.y = np.zeros(4 * n + 2 * d)
        self.t = 0.0
        self.fm = np.zeros(n)
        self.force_max = np.full(n, params.force_max)
        self.hold = np.ones(n, dtype=np.int64)
        self.xhold = np.zeros((5, n))
        """per carriage in safe state: the reference position (m), velocity (m/s), acceleration
        (m/s²), its braking deceleration (m/s², the node's ``safe_decel``) and jerk (m/s³)"""
        self.broken = np.zeros(2 * n, dtype=np.int64)
        self.f_ext = np.zeros(d) if gravity is None else mech.mp * np.asarray(gravity, dtype=float)
        self._gravity_force = self.f_ext.copy()
        self.taut = np.ones(2 * n, dtype=np.int64)
        self.stats = np.array([np.inf, 0.0])
        self.slack_events = 0
        # The kernel's arguments, bound once: every array is updated in place from here on.
        m, pr = mech, params
        self._kernel_args = (pr.dt, n, d, m.a, m.b, m.la0, m.lb0, m.mp, self.mm, pr.pulley_mass, self.fo, self.ks,
                             self.kc, self.cc, self.l0a, self.l0b, self.broken, self.fm, self.hold, self.xhold,
                             self.kh, self.dh, self.fric, self.visc, pr.stroke, STOP_STIFFNESS, self.f_ext,
                             self.taut, self.stats)
        self.settle()
        if params.cable_damping is not None:  # a damping ratio of each side against the pulley mass
            self.cc[:] = 2.0 * params.cable_damping * np.sqrt(self.kc * params.pulley_mass)
        else:  # Kelvin-Voigt: τ from the damping ratio wanted for the slowest cable mode
            self.cc[:] = self.kc * 2.0 * params.cable_mode_damping / self.cable_mode()
        self.tau = float(np.mean(self.cc / self.kc))
        """s, the cables' retardation time τ (T = kc (s + τ ṡ))"""
        # Compile the kernel now (numba, ~seconds; much longer under emulation), not on the first
        # control cycle where the delay would look like a dead controller to the node watchdogs.
        _advance(self.y.copy(), 0, *self._kernel_args)
        self._carriage_accel()  # and the entry into the safe state (a compile there stalls a real-time plant)
        self.tensions()
        self.stats[:] = (np.inf, 0.0)
        self.taut[:] = 1

    # ------------------------------------------------------------ state views
    @property
    def p(self) -> np.ndarray:
        return self.y[: self.d]

    @property
    def v(self) -> np.ndarray:
        return self.y[self.d: 2 * self.d]

    @property
    def x(self) -> np.ndarray:
        return self.y[2 * self.d: 2 * self.d + self.n]

    @property
    def xd(self) -> np.ndarray:
        return self.y[2 * self.d + self.n: 2 * self.d + 2 * self.n]

    @property
    def h(self) -> np.ndarray:
        return self.y[2 * self.d + 2 * self.n: 2 * self.d + 3 * self.n]

    def tensions(self) -> tuple[np.ndarray, np.ndarray]:
        n, d = self.n, self.d
        ta, tb = np.empty(n), np.empty(n)
        _tensions(self.y, n, d, self.mech.a, self.mech.b, self.mech.la0, self.mech.lb0, self.kc, self.cc,
                  self.l0a, self.l0b, self.broken, ta, tb, np.empty((n, d)), np.empty((n, d)))
        return ta, tb

    def modes(self, cable_scale: float = 1.0) -> np.ndarray:
        """Undamped natural frequencies (rad/s, ascending) of the plant linearised at the current
        pose in force mode (carriages free under the present forces), every side's stiffness
        scaled by ``cable_scale`` at unchanged tensions: central differences of the equations of
        motion, friction off."""
        n, d = self.n, self.d
        m, pr = self.mech, self.params
        kc = self.kc * cable_scale
        y0 = self.y.copy()
        la, lb = self._paths(y0)
        l0a = la - (la - self.l0a) / cable_scale  # natural lengths that keep the present tensions
        l0b = lb - (lb - self.l0b) / cable_scale
        q = np.r_[0:d, 2 * d:2 * d + n, 2 * d + 2 * n:2 * d + 3 * n]  # positions p, x, h
        acc = np.r_[d:2 * d, 2 * d + n:2 * d + 2 * n, 2 * d + 3 * n:4 * n + 2 * d]
        y0[acc] = 0.0
        fric = _no_friction(n)

        def accel(y: np.ndarray) -> np.ndarray:
            dy = np.empty_like(y)
            _deriv(y, dy, n, d, m.a, m.b, m.la0, m.lb0, m.mp, self.mm, pr.pulley_mass, self.fo, self.ks, kc,
                   np.zeros(2 * n), l0a, l0b, self.broken, self.fm, np.zeros(n, dtype=np.int64), self.xhold,
                   0.0, self.dh, fric, np.zeros(n), pr.stroke, STOP_STIFFNESS, self.f_ext, np.empty(n),
                   np.empty(n), np.empty((n, d)), np.empty((n, d)))
            return dy[acc]

        eps = 1e-8 * m.size
        J = np.empty((q.size, q.size))
        for j, k in enumerate(q):
            yp, ym = y0.copy(), y0.copy()
            yp[k] += eps
            ym[k] -= eps
            J[:, j] = (accel(yp) - accel(ym)) / (2 * eps)
        w2 = np.linalg.eigvals(-J).real
        return np.sort(np.sqrt(np.clip(w2, 0.0, None)))

    def _paths(self, y: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Geometric path lengths ℓa, ℓb (n,) of every side at state ``y`` (module docstring)."""
        n, d = self.n, self.d
        p, x, h = y[:d], y[2 * d:2 * d + n], y[2 * d + 2 * n:2 * d + 3 * n]
        la = np.linalg.norm(self.mech.a - p, axis=1) - self.mech.la0 - 2 * h + x
        lb = np.linalg.norm(self.mech.b - p, axis=1) - self.mech.lb0 - 2 * h - x
        return la, lb

    def cable_mode(self) -> float:
        """ω (rad/s) of the slowest mode that stretches the cables (the end-effector on its cables,
        against the carriages and pulleys): the lowest natural frequency that grows with the cables'
        stiffness (×4 stiffness: ×2 frequency), unlike the rigid model's modes (``rigid_modes``)."""
        w1, w4 = self.modes(1.0), self.modes(4.0)
        for a, b in zip(w1, w4, strict=True):
            if a > 0 and b > 1.5 * a:
                return float(a)
        raise ConfigError("plant: no cable mode at the reference (check sim.cable_ea)")

    # ---------------------------------------------------------------- inputs
    def set_forces(self, fm: np.ndarray, hold: np.ndarray, decel: np.ndarray | float = math.inf,
                   ramp: np.ndarray | float = 0.02) -> None:
        """Force setpoints (saturated) and per-carriage hold flags. A carriage that enters hold
        follows a reference that starts at its position, velocity and acceleration of that
        instant and brakes at ``decel`` (m/s², per carriage; inf: held where it is at once),
        built up over ``ramp`` (s), to rest (:func:`_safe_reference`)."""
        entering = (np.asarray(hold, dtype=np.int64) == 1) & (self.hold == 0)
        if entering.any():
            acc = self._carriage_accel()  # under the inputs until now
            dec = np.broadcast_to(np.asarray(decel, dtype=float), (self.n,))
            finite = entering & np.isfinite(dec)
            self.xhold[0, entering] = self.x[entering]
            self.xhold[1:3, entering] = 0.0
            self.xhold[1, finite] = self.xd[finite]
            self.xhold[2, finite] = acc[finite]
            self.xhold[3, finite] = dec[finite]
            self.xhold[4, finite] = dec[finite] / np.broadcast_to(np.asarray(ramp, dtype=float), (self.n,))[finite]
        fm = np.asarray(fm, dtype=float)
        self.fm[:] = np.clip(fm, -self.force_max, self.force_max)
        self.hold[:] = np.asarray(hold, dtype=np.int64)

    def set_inputs(self, fm: list[float], hold: list[int], decel: list[float], ramp: list[float]) -> None:
        """:meth:`set_forces` from the nodes' values as lists (the simulator's per-frame path):
        the same result, in scalar Python unless a carriage enters hold (numpy's per-call cost
        dominates at n = 2-3)."""
        for h, was in zip(hold, self.hold.tolist()):
            if h and not was:
                self.set_forces(np.array(fm, dtype=float), np.array(hold, dtype=np.int64),
                                np.array(decel, dtype=float), np.array(ramp, dtype=float))
                return
        # element by element: a slice assignment from a list converts it first (µs at n = 2-3)
        out, held = self.fm, self.hold
        for i, m in enumerate(self.force_max.tolist()):
            f = fm[i]
            out[i] = min(max(f, -m), m)
            held[i] = hold[i]

    def min_tension(self) -> float:
        """N, the least cable tension over the last :meth:`advance` (now, if none since the
        last reset): :attr:`Truth.min_tension` without the rest of the snapshot."""
        if math.isfinite(self.stats[0]):
            return float(self.stats[0])
        ta, tb = self.tensions()
        return float(min(ta.min(), tb.min()))

    def _carriage_accel(self) -> np.ndarray:
        """ẍ of every carriage now (m/s²)."""
        n, d = self.n, self.d
        dy = np.empty_like(self.y)
        a = self._kernel_args
        _deriv(self.y, dy, n, d, *a[3:27], np.empty(n), np.empty(n), np.empty((n, d)), np.empty((n, d)))
        return dy[2 * d + n: 2 * d + 2 * n].copy()

    def advance(self, duration: float) -> None:
        steps = max(0, int(round(duration / self.params.dt)))
        if steps == 0:
            return
        self.stats[0] = np.inf
        before = self.stats[1]
        _advance(self.y, steps, *self._kernel_args)
        self.slack_events += int(self.stats[1] - before)
        self.t += steps * self.params.dt

    # ---------------------------------------------------------- initialising
    def _residual(self, z: np.ndarray, p: np.ndarray) -> np.ndarray:
        """Static equilibrium at EE position p: unknowns x, h, fm."""
        n, d = self.n, self.d
        y = np.concatenate([p, np.zeros(d), z[:n], np.zeros(n), z[n:2 * n], np.zeros(n)])
        dy = np.empty_like(y)
        m, pr = self.mech, self.params
        fric = _no_friction(n)
        _deriv(y, dy, n, d, m.a, m.b, m.la0, m.lb0, m.mp, self.mm, pr.pulley_mass, self.fo, self.ks, self.kc,
               self.cc, self.l0a, self.l0b, self.broken, z[2 * n:], np.zeros(n, dtype=np.int64), np.zeros((5, n)),
               0.0, self.dh, fric, np.zeros(n), pr.stroke, STOP_STIFFNESS, self.f_ext, np.empty(n), np.empty(n),
               np.empty((n, d)), np.empty((n, d)))
        return np.concatenate([dy[d:2 * d] * m.mp, dy[2 * d + n: 2 * d + 2 * n] * self.mm,
                               dy[2 * d + 3 * n:] * pr.pulley_mass])[: 3 * n]

    def settle(self, p: np.ndarray | None = None) -> np.ndarray:
        """Put the plant at rest in static equilibrium with the end-effector at ``p``
        (default: reference), carriages holding. Returns the actuator forces that hold it."""
        n, d = self.n, self.d
        p = self.mech.p_ref if p is None else np.asarray(p, dtype=float)
        # Initial guess from the inextensible geometry: x = (nb - na)/2, h = (na + nb)/4.
        na = np.linalg.norm(self.mech.a - p, axis=1) - self.mech.la0
        nb = np.linalg.norm(self.mech.b - p, axis=1) - self.mech.lb0
        fo = self.mech.fo_mean
        scale = np.concatenate([np.full(2 * n, self.mech.size), np.full(n, fo)])
        z0 = np.concatenate([(nb - na) / 2, (na + nb) / 4, np.zeros(n)]) / scale
        def scaled(q: np.ndarray) -> np.ndarray:
            return self._residual(q * scale, p) / fo

        zs, msg = _newton(scaled, z0), "Newton did not converge"
        if zs is None:  # MINPACK's hybrid method, the robust (and slower to import) fallback
            from scipy.optimize import fsolve

            zs, _, _, msg = fsolve(scaled, z0, full_output=True, xtol=1e-14)
        z = zs * scale
        if np.max(np.abs(self._residual(z, p))) > 1e-6 * fo:  # judged by the residual itself
            raise ConfigError(f"plant: no static equilibrium at p = {p.tolist()} ({msg})")
        self.y[:] = 0.0
        self.y[:d] = p
        self.y[2 * d: 2 * d + n] = z[:n]
        self.y[2 * d + 2 * n: 2 * d + 3 * n] = z[n:2 * n]
        self.xhold[0] = z[:n]
        self.xhold[1:] = 0.0
        self.hold[:] = 1
        self.fm[:] = z[2 * n:]
        self.taut[:] = 1
        return self.fm.copy()

    def set_state(self, p: np.ndarray, v: np.ndarray, x: np.ndarray, xd: np.ndarray, h: np.ndarray,
                  hd: np.ndarray) -> None:
        n, d = self.n, self.d
        self.y[:d], self.y[d:2 * d] = p, v
        self.y[2 * d: 2 * d + n], self.y[2 * d + n: 2 * d + 2 * n] = x, xd
        self.y[2 * d + 2 * n: 2 * d + 3 * n], self.y[2 * d + 3 * n:] = h, hd
        self.taut[:] = 1

    def truth(self) -> Truth:
        ta, tb = self.tensions()
        mt = float(self.stats[0]) if math.isfinite(self.stats[0]) else float(min(ta.min(), tb.min()))
        return Truth(self.t, self.p.copy(), self.v.copy(), self.x.copy(), self.h.copy(), ta, tb, mt,
                     self.slack_events)

    def energy(self) -> float:
        """Kinetic + spring + cable elastic energy - work potential of constant fm (force mode)."""
        m, pr = self.mech, self.params
        ke = 0.5 * m.mp * self.v @ self.v + 0.5 * self.mm @ (self.xd * self.xd) + 0.5 * pr.pulley_mass * (
            self.y[2 * self.d + 3 * self.n:] @ self.y[2 * self.d + 3 * self.n:])
        h = self.h
        spring = float(np.sum(self.fo * h + 0.5 * self.ks * h * h))
        ta, tb = self.tensions()
        cable = float(np.sum(np.concatenate([ta, tb]) ** 2 / (2 * self.kc)))
        return float(ke + spring + cable - self.fm @ self.x - self.f_ext @ self.p)
