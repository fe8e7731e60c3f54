"""The compiled control law against the vectorised reference model (mechanism.dynamics)."""

import numpy as np
import pytest

from cableloop.controller.law import control_law
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces, forward_dynamics
from cableloop.mechanism.fast import PointModel
from cableloop.mechanism.fast import k_inv as _inv
from tests.mechanism.helpers import workspace_points


def _friction_ref(mech, p, v, fr):
    """Carriage friction at the carriage speeds Jl ṗ (numpy Jacobian, kinematics.jacobian)."""
    from cableloop.mechanism.kinematics import jacobian

    lmd = jacobian(mech, p) @ v
    return fr[0] * np.tanh(lmd / 1e-3) + fr[1] * lmd


@pytest.mark.parametrize("with_bias", [False, True])
def test_law_is_eq11_plus_feedback_through_the_reference(mech, with_bias):
    """And the disturbance estimate b̂: in the prediction of the next state, and cancelled in the
    commanded acceleration (corr - b̂); and the carriage friction: taken off the applied forces in
    the prediction, added to the command at the plan's carriage speeds (mid-interval)."""
    pm = PointModel(mech)
    rng = np.random.default_rng(11)
    T, kp, kd = 1e-3, 400.0, 40.0
    for p_hat in workspace_points(mech, rng, 15):
        b = rng.normal(0, 2.0, mech.d) if with_bias else np.zeros(mech.d)
        fr = np.array([0.7, 1.3]) if with_bias else np.zeros(2)
        v_hat = rng.normal(0, 0.3, mech.d)
        fm_now = actuator_force(mech, p_hat, v_hat, np.zeros(mech.d)) + rng.normal(0, 1.0, mech.n)
        ref = (p_hat + rng.normal(0, 1e-4, mech.d), rng.normal(0, 0.3, mech.d), rng.normal(0, 3.0, mech.d))
        mid = (p_hat + rng.normal(0, 1e-4, mech.d), rng.normal(0, 0.3, mech.d), rng.normal(0, 3.0, mech.d))
        s, sdot = 0.8, -0.5  # time-scaled by the guard
        fm, fa, fb = control_law(pm, p_hat, v_hat, fm_now, T, ref, mid, s, sdot, kp, kd, b if with_bias else None,
                                 fr if with_bias else None)
        # the reference, written out from the law's definition with the numpy model
        a_now = forward_dynamics(mech, p_hat, v_hat, fm_now - _friction_ref(mech, p_hat, v_hat, fr)) + b
        p1, v1 = p_hat + v_hat * T + 0.5 * a_now * T * T, v_hat + a_now * T
        corr = kp * (ref[0] - p1) + kd * (ref[1] * s - v1) - b
        m_v, m_a = mid[1] * s, mid[2] * s * s + mid[1] * sdot
        fm_ff = actuator_force(mech, mid[0], m_v, m_a)
        # Eq. 11 is affine in p̈: Bm corr = fm(p̈ + corr) - fm(p̈), exactly
        fm_ref = fm_ff + actuator_force(mech, mid[0], m_v, m_a + corr) - fm_ff + _friction_ref(mech, mid[0], m_v, fr)
        np.testing.assert_allclose(fm, fm_ref, rtol=1e-8, atol=1e-8)
        fa_ref, fb_ref = dynamic_cable_forces(mech, p1, ref[2] * s * s + ref[1] * sdot + corr)
        np.testing.assert_allclose(fa, fa_ref, rtol=1e-9, atol=1e-9)
        np.testing.assert_allclose(fb, fb_ref, rtol=1e-9, atol=1e-9)


def test_small_inverse_against_numpy_and_singular_gives_nan():
    rng = np.random.default_rng(2)
    for n in (2, 3, 6):
        for _ in range(20):
            M = rng.normal(size=(n, n)) + n * np.eye(n) * rng.random()
            np.testing.assert_allclose(_inv(M) @ M, np.eye(n), atol=1e-9)
            np.testing.assert_allclose(_inv(M), np.linalg.inv(M), rtol=1e-9, atol=1e-9)
    assert np.isnan(_inv(np.array([[1.0, 2.0], [2.0, 4.0]]) * 0.0)).all()
    P = np.array([[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 2.0]])  # needs pivoting
    np.testing.assert_allclose(_inv(P), np.linalg.inv(P))


def test_no_kernel_compiles_during_the_cycles():
    """A first-call numba compile takes seconds (13 s under emulation, and in a fresh clone
    without the numba cache): inside a cycle it trips the nodes' watchdogs. In a fresh process,
    a whole HIL run (HOLD, approach, FORCE, stop): every kernel of these modules that the run
    uses has its signature (compiled or loaded from the cache) before the first cycle ends,
    and none is added afterwards."""
    import os
    import subprocess
    import sys

    code = """
import numpy as np, numba
import cableloop.controller.law, cableloop.controller.trajectory, cableloop.mechanism.fast
from cableloop.config import load_config
from cableloop.app.hil import run_hil
from cableloop.controller.trajectory import Sinusoid
mods = (cableloop.controller.law, cableloop.controller.trajectory, cableloop.mechanism.fast)
disp = [f for m in mods for f in vars(m).values() if isinstance(f, numba.core.registry.CPUDispatcher)]
count = lambda: sum(len(f.signatures) for f in disp)
seen = []
cfg = load_config("configs/planar.toml")
run_hil(cfg, Sinusoid(np.array([1.0, 0.0]), 0.01, 5.0, periods=1, ramp_periods=1),
        on_cycle=lambda ctrl, tr: seen.append(count()))
print(len(disp), seen[0], seen[-1])
"""
    from tests.conftest import ROOT

    env = {**os.environ, "CABLELOOP_AOT": "0"}  # numba's dispatchers (the AOT module: tests/cableloop/test_aot.py)
    out = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600, env=env)
    assert out.returncode == 0, out.stderr[-3000:]
    n, first, last = map(int, out.stdout.split())
    assert n >= 10 and first == last, out.stdout


def test_fused_ekf_and_law_is_update_then_law(mech):
    """The compiled backend's one-call cycle against the two calls it replaces."""
    from cableloop.controller.estimator import CableEKF
    from cableloop.controller.law import ekf_and_law
    from cableloop.mechanism.kinematics import inverse

    pm = PointModel(mech)
    rng = np.random.default_rng(4)
    a = CableEKF(mech, 1e-3, 2e-6, 2e-5, 5.0, model=pm, cable_stiffness=2e4)
    b = CableEKF(mech, 1e-3, 2e-6, 2e-5, 5.0, model=pm, cable_stiffness=2e4)
    p0 = 0.01 * rng.standard_normal(mech.d)
    a.reset(p0)
    b.reset(p0)
    for k in range(50):
        p = p0 + 0.001 * np.sin(0.1 * k + np.arange(mech.d))
        delta, lm = inverse(mech, p)
        fm_prev = actuator_force(mech, p, np.zeros(mech.d), np.zeros(mech.d)) + rng.normal(0, 1, mech.n)
        fm_now = fm_prev + rng.normal(0, 1, mech.n)
        valid = rng.random(mech.n) > 0.2
        ref = (p, rng.normal(0, 0.1, mech.d), rng.normal(0, 1, mech.d))
        mid = (p, rng.normal(0, 0.1, mech.d), rng.normal(0, 1, mech.d))
        a.predict(fm_prev, 1e-3)
        a.update(lm, delta, valid)
        want = control_law(pm, a.p.copy(), a.v.copy(), fm_now, 1e-3, ref, mid, 0.9, -0.1, 400.0, 40.0)
        b.predict(fm_prev, 1e-3)
        got = ekf_and_law(pm, b.kernel_update(lm, delta, valid), fm_now, 1e-3, ref, mid, 0.9, -0.1, 400.0, 40.0)
        np.testing.assert_allclose(b.x, a.x, rtol=0, atol=1e-15)
        np.testing.assert_allclose(b.P, a.P, rtol=1e-13, atol=0)
        assert len(got) == 5
        for g_, w_ in zip(got[:3], want):
            np.testing.assert_allclose(g_, w_, rtol=1e-12, atol=1e-12)
        np.testing.assert_array_equal(got[3], b.x[: mech.d])  # the estimate the law used, as copies
        np.testing.assert_array_equal(got[4], b.x[mech.d:])
        assert not np.shares_memory(got[3], b.x) and not np.shares_memory(got[4], b.x)
