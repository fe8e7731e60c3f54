"""The path coefficients reproduce Eqs. 10-11 of the motion they describe: the forces of
``a s̈ + b ṡ² + c`` against the forces of ``p(s(t))`` differentiated numerically in time."""

from __future__ import annotations

import numpy as np
import pytest

from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces
from cableloop.mechanism.kinematics import inverse
from cableloop.mechanism.path_dynamics import path_coefficients


def _curve(mech, s):
    """A curved path through the reference (m), ``s`` in [0, 1]."""
    r = 0.3 * mech.size
    p = np.zeros(np.shape(s) + (mech.d,))
    p[..., 0] = r * np.sin(2.0 * s)
    p[..., 1] = r * (1.0 - np.cos(3.0 * s))
    if mech.d == 3:
        p[..., 2] = 0.5 * r * np.sin(s)
    return p


def test_coefficients_match_the_forces_of_the_timed_motion(mech):
    rng = np.random.default_rng(3)
    h = 1e-4
    for _ in range(20):
        s0, sd, sdd = rng.uniform(0.1, 0.9), rng.uniform(0.2, 3.0), rng.uniform(-20.0, 20.0)
        tt = np.array([-2 * h, -h, 0.0, h, 2 * h])
        p = _curve(mech, s0 + sd * tt + 0.5 * sdd * tt ** 2)  # p(s(t)) around t = 0
        v = (p[3] - p[1]) / (2 * h)
        a = (p[3] - 2 * p[2] + p[1]) / h ** 2
        fa, fb = dynamic_cable_forces(mech, p[2], a)
        want = np.concatenate([fa, fb, actuator_force(mech, p[2], v, a)])
        ds = 1e-5  # the path's own derivatives, numerically, for the coefficients
        q = _curve(mech, np.array([s0 - ds, s0, s0 + ds]))
        co = path_coefficients(mech, q[1][None], ((q[2] - q[0]) / (2 * ds))[None],
                               ((q[2] - 2 * q[1] + q[0]) / ds ** 2)[None])
        got = co.forces(np.array([sdd]), np.array([sd * sd]))[0]
        assert got == pytest.approx(want, abs=2e-4 * max(1.0, np.max(np.abs(want))))
        # l̇m = Jl p′ ṡ: against the displacement of Eqs. 1-2 differentiated in time
        lm = inverse(mech, p[[1, 3]])[1]
        assert co.jl[0] * sd == pytest.approx((lm[1] - lm[0]) / (2 * h), abs=1e-6)


def test_at_rest_the_coefficients_give_the_static_forces(mech):
    from cableloop.mechanism.statics import static_cable_forces

    p = _curve(mech, np.linspace(0.1, 0.9, 7))
    co = path_coefficients(mech, p, np.ones_like(p), np.zeros_like(p))
    fa, fb = static_cable_forces(mech, p)
    n = mech.n
    assert co.c[:, :n] == pytest.approx(fa) and co.c[:, n:2 * n] == pytest.approx(fb)
    assert co.c[:, 2 * n:] == pytest.approx(fa - fb)
