"""The EKF on data from an independent simulation of the rigid model (scipy ODE solver)."""

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from cableloop.controller.estimator import CableEKF, measure_elastic
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces, forward_dynamics
from cableloop.mechanism.fast import PointModel
from cableloop.mechanism.kinematics import forward, inverse
from tests.conftest import MECHS
from tests.mechanism.helpers import workspace_points


def _simulate(mech, T=1e-3, n=1500):
    """Forces from Eq. 11 for a sinusoid, applied zero-order-hold to the rigid dynamics (RK45)."""
    e = np.ones(mech.d) / np.sqrt(mech.d)
    ts = np.arange(n) * T
    p_ref = 0.05 * np.sin(8 * ts)[:, None] * e
    v_ref = 0.4 * np.cos(8 * ts)[:, None] * e
    a_ref = -64 * p_ref
    fm = actuator_force(mech, p_ref, v_ref, a_ref)
    x = np.concatenate([p_ref[0], v_ref[0]])
    states, d = [x], mech.d
    for k in range(n - 1):
        sol = solve_ivp(lambda t, y: np.concatenate([y[d:], forward_dynamics(mech, y[:d], y[d:], fm[k])]),
                        (0, T), x, rtol=1e-10, atol=1e-12)
        x = sol.y[:, -1]
        states.append(x)
    return np.array(states), fm


def test_ekf_beats_forward_kinematics_and_tracks_velocity():
    mech = MECHS["spatial"]
    X, fm = _simulate(mech)
    d = mech.d
    rng = np.random.default_rng(1)
    s_lm, s_d = 5e-6, 5e-5
    ekf = CableEKF(mech, 1e-3, s_lm, s_d, process_accel=0.5)  # the model is exact here: small Q
    ekf.reset(X[0, :d])
    err_ekf, err_fk, err_v = [], [], []
    for k in range(1, len(X)):
        ekf.predict(fm[k - 1])
        delta, lm = inverse(mech, X[k, :d])
        lm_m = lm + rng.normal(0, s_lm, lm.shape)
        ekf.update(lm_m, delta + rng.normal(0, s_d, delta.shape))
        if k > 200:
            err_ekf.append(np.linalg.norm(ekf.p - X[k, :d]))
            err_fk.append(np.linalg.norm(forward(mech, lm_m, X[k, :d]) - X[k, :d]))
            err_v.append(np.linalg.norm(ekf.v - X[k, d:]))
    rms = lambda a: float(np.sqrt(np.mean(np.square(a))))  # noqa: E731
    assert rms(err_ekf) < 0.7 * rms(err_fk)
    assert rms(err_v) < 0.01 * 0.4  # velocity to 1 % of its amplitude (FK gives none)


def test_missing_node_rows_are_skipped_not_zeroed():
    mech = MECHS["planar"]
    ekf = CableEKF(mech, 1e-3, 2e-6, 2e-5, 5.0)
    p = np.array([0.02, -0.01])
    ekf.reset(p + 1e-4)
    delta, lm = inverse(mech, p)
    for _ in range(200):
        ekf.predict(actuator_force(mech, ekf.p, np.zeros(2), np.zeros(2)))
        ekf.update(lm, delta, valid=np.array([True, False]))
    # one node's lm and δ (2 equations) still pin the 2-D position
    assert np.linalg.norm(ekf.p - p) < 1e-6


@pytest.mark.parametrize("name", ["planar", "spatial"])
@pytest.mark.parametrize(("kc", "bw"), [(0.0, 0.0), (2.0e4, 0.0), (2.0e4, 30.0)])
def test_compiled_backend_is_filterpys_filter(name, kc, bw):
    """The compiled kernel against filterpy's ExtendedKalmanFilter on the same inputs:
    varying period, nodes missing, elastic and rigid sensor models, the disturbance estimate
    and the carriage friction on and off."""
    mech = MECHS[name]
    rng = np.random.default_rng(7)
    fr = (0.5, 1.0) if bw > 0 else (0.0, 0.0)  # with the carriage friction in the process model
    f = CableEKF(mech, 1e-3, 2e-6, 2e-5, 5.0, cable_stiffness=kc, backend="filterpy", friction=fr)
    c = CableEKF(mech, 1e-3, 2e-6, 2e-5, 5.0, cable_stiffness=kc, backend="compiled", friction=fr)
    f.bias_bandwidth = c.bias_bandwidth = bw
    p0 = 0.01 * rng.standard_normal(mech.d)
    f.reset(p0)
    c.reset(p0)
    for k in range(300):
        p = 0.02 * np.sin(0.01 * k + np.arange(mech.d))
        delta, lm = inverse(mech, p)
        fm = actuator_force(mech, p, np.zeros(mech.d), np.zeros(mech.d)) + rng.normal(0, 1, mech.n)
        dt = 1e-3 * (1.0 + (0.5 if k % 17 == 0 else 0.0))  # now and then a late cycle
        valid = rng.random(mech.n) > 0.1
        z_lm, z_d = lm + rng.normal(0, 2e-6, mech.n), delta + rng.normal(0, 2e-5, mech.n)
        for e in (f, c):
            e.predict(fm, dt)
            e.update(z_lm, z_d, valid)
        np.testing.assert_allclose(c.x, f.x, rtol=0, atol=1e-12 + 1e-9 * np.max(np.abs(f.x)))
        np.testing.assert_allclose(c.P, f.P, rtol=1e-7, atol=1e-7 * np.max(np.abs(f.P)))
        np.testing.assert_allclose(c.bias, f.bias, rtol=0, atol=1e-9 * (1 + np.max(np.abs(f.bias))))
    assert (np.abs(c.bias).max() > 0) == (bw > 0)
    # a predict read before its update runs on its own: the same prior as filterpy's
    for e in (f, c):
        e.predict(fm, 1e-3)
    np.testing.assert_allclose(c.p, f.p, atol=1e-12)


def test_unknown_backend_is_refused():
    with pytest.raises(ValueError, match="estimator backend 'ukf'"):
        CableEKF(MECHS["planar"], 1e-3, 2e-6, 2e-5, 5.0, backend="ukf")


@pytest.mark.parametrize("backend", ["compiled", "filterpy"])
def test_each_sync_interval_is_integrated_as_it_was(backend):
    """SYNC intervals that jitter by a few % (bus time stamps over udp_multicast: 1-99 % at
    961-1034 µs): each predict must integrate the interval it is given. A filter that kept
    the last interval while the new one was within 2 % of it integrates up to 20 µs wrong
    per cycle (1.2 µm RMS against the ODE truth; the exact one 0.012 µm)."""
    mech = MECHS["planar"]
    d, T = mech.d, 1e-3
    rng = np.random.default_rng(3)
    e = np.ones(d) / np.sqrt(d)
    dts = T * (1.0 + 0.035 * rng.uniform(-1.0, 1.0, 600))
    ts = np.concatenate([[0.0], np.cumsum(dts)])
    x = np.concatenate([0.05 * np.sin(8 * ts[0]) * e, 0.4 * np.cos(8 * ts[0]) * e])
    ekf = CableEKF(mech, T, 2e-6, 2e-5, process_accel=0.5, backend=backend)
    ekf.reset(x[:d], x[d:], sigma_p=1e-6, sigma_v=1e-4)
    err = []
    for k, dt in enumerate(dts):
        t = ts[k]
        fm = actuator_force(mech, 0.05 * np.sin(8 * t) * e, 0.4 * np.cos(8 * t) * e, -3.2 * np.sin(8 * t) * e)
        sol = solve_ivp(lambda _, y: np.concatenate([y[d:], forward_dynamics(mech, y[:d], y[d:], fm)]),
                        (0, dt), x, rtol=1e-10, atol=1e-12)
        x = sol.y[:, -1]
        delta, lm = inverse(mech, x[:d])
        ekf.predict(fm, dt)
        ekf.update(lm, delta)  # exact measurements: what is left is the integration
        if k > 100:
            err.append(np.linalg.norm(ekf.p - x[:d]))
    assert float(np.sqrt(np.mean(np.square(err)))) < 0.1e-6


def test_elastic_measurement_against_composed_reference(mech):
    """measure_elastic = rigid Eqs. 1-2 + compliance of the Eq. 10 forces under forward dynamics."""
    pm = PointModel(mech)
    rng = np.random.default_rng(6)
    kc = 3.0e4
    for p in workspace_points(mech, rng, 10):
        pd, fm = rng.normal(0, 0.3, mech.d), rng.normal(0, 2.0, mech.n)
        acc = forward_dynamics(mech, p, pd, fm)
        fa, fb = dynamic_cable_forces(mech, p, acc)
        delta, lm = inverse(mech, p)
        want = np.concatenate([lm + (fa - fb) / (2 * kc), delta - (fa + fb - mech.fo / 2) / (4 * kc)])
        np.testing.assert_allclose(measure_elastic(pm, p, pd, fm, kc), want, atol=1e-12)
        # with carriage friction: the force friction takes never reaches the cables
        coulomb, viscous = np.linspace(0.5, 1.5, mech.n), np.linspace(2.0, 1.0, mech.n)
        h = 1e-7
        lmd = (inverse(mech, p + h * pd)[1] - inverse(mech, p - h * pd)[1]) / (2 * h)
        spent = coulomb * np.tanh(lmd / 1e-3) + viscous * lmd
        acc = forward_dynamics(mech, p, pd, fm - spent)
        fa, fb = dynamic_cable_forces(mech, p, acc)
        want = np.concatenate([lm + (fa - fb) / (2 * kc), delta - (fa + fb - mech.fo / 2) / (4 * kc)])
        np.testing.assert_allclose(measure_elastic(pm, p, pd, fm, kc, np.vstack([coulomb, viscous])), want,
                                   atol=1e-9)


def _run_bias(mech, disturbance: np.ndarray, bandwidth: float, n: int = 800):
    """The EKF with its disturbance estimate on a rigid plant (RK45) that adds ``disturbance``
    (m/s²) to the model's acceleration, under Eq. 11 forces for a sinusoid; returns the bias
    estimates per step."""
    T, d = 1e-3, mech.d
    e = np.ones(d) / np.sqrt(d)
    x = np.concatenate([np.zeros(d), 0.4 * e])
    ekf = CableEKF(mech, T, 2e-6, 2e-5, process_accel=5.0)
    ekf.reset(x[:d], x[d:], sigma_p=1e-6, sigma_v=1e-4)
    ekf.bias_bandwidth = bandwidth
    out = []
    for k in range(n):
        t = k * T
        fm = actuator_force(mech, 0.05 * np.sin(8 * t) * e, 0.4 * np.cos(8 * t) * e, -3.2 * np.sin(8 * t) * e)
        sol = solve_ivp(lambda _, y: np.concatenate([y[d:], forward_dynamics(mech, y[:d], y[d:], fm) + disturbance]),
                        (0, T), x, rtol=1e-10, atol=1e-12)
        x = sol.y[:, -1]
        delta, lm = inverse(mech, x[:d])
        ekf.predict(fm, T)
        ekf.update(lm, delta)
        out.append(ekf.bias.copy())
    return np.array(out)


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_disturbance_estimate_finds_an_unmodelled_acceleration(name):
    """A constant acceleration the model lacks (what a wrong mass or a friction force is, to the
    estimator) is found to 1 % within 0.3 s at ω_b = 30 rad/s (second order, natural 60 rad/s);
    on the exact model the estimate stays at the integration error of the second-order predict
    (6-11 µm/s²; a first-order predict shows a false 4 mm/s² here, 0.02 m/s² on the HIL's
    sinusoid, and the law would cancel it as if it were real)."""
    mech = MECHS[name]
    dist = np.array([0.8, -0.5, 0.3][: mech.d])
    b = _run_bias(mech, dist, 30.0)
    np.testing.assert_allclose(b[300:], np.broadcast_to(dist, b[300:].shape), atol=0.01 * np.linalg.norm(dist))
    assert np.abs(b[:20]).max() < 0.5 * np.abs(dist).max()  # it is an estimate, not a copy
    clean = _run_bias(mech, np.zeros(mech.d), 30.0)
    assert np.abs(clean).max() < 1e-4, np.abs(clean).max()
