"""Per-actuator masses, preloads and stiffnesses in the paper's model (Eqs. 4-11) and in the
compiled kernels the controller runs, against computations of their own."""

from __future__ import annotations

import numpy as np
import pytest

from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces, forward_dynamics, mass_matrix
from cableloop.mechanism.fast import PointModel, friction_table
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import inverse, unit_vectors
from cableloop.mechanism.statics import static_cable_forces

MECHS = {
    "planar": Mechanism.planar(0.3, 0.25, np.array([0.45, 0.6]), np.array([18.0, 23.0]), np.array([20.0, -15.0])),
    "spatial": Mechanism.spatial(0.5, 0.3, np.array([0.5, 0.6, 0.75]), np.array([27.0, 30.0, 34.0]),
                                 np.array([0.0, 25.0, 40.0])),
}


def _poses(mech, k=6, seed=3):
    rng = np.random.default_rng(seed)
    return rng.uniform(-0.25, 0.25, (k, mech.d)) * mech.size


@pytest.mark.parametrize("name", MECHS)
def test_uniform_lists_are_the_scalar_mechanism(name):
    m = MECHS[name]
    same = Mechanism.planar(0.3, 0.25, np.array([0.5, 0.5]), np.array([20.0, 20.0])) if m.d == 2 else None
    if same is not None:
        assert same.mm == 0.5 and same.fo == 20.0 and isinstance(same.mm, float)
    with pytest.raises(ValueError, match="Mechanism.mm"):
        Mechanism.planar(0.3, 0.25, np.array([0.5, 0.5, 0.5]), 20.0)


@pytest.mark.parametrize("name", MECHS)
def test_mass_matrix_is_the_kinetic_energy_of_each_carriage(name):
    """M(p) = mp E + Σ mm_i ∇lm_i ∇lm_iᵀ with ∇lm_i by central differences of Eqs. 1-2."""
    m = MECHS[name]
    for p in _poses(m):
        grad = np.empty((m.n, m.d))
        for j in range(m.d):
            e = np.zeros(m.d)
            e[j] = 1e-6
            grad[:, j] = (inverse(m, p + e)[1] - inverse(m, p - e)[1]) / 2e-6
        want = m.mp * np.eye(m.d) + sum(m.mm_i[i] * np.outer(grad[i], grad[i]) for i in range(m.n))
        np.testing.assert_allclose(mass_matrix(m, p), want, rtol=1e-7, atol=1e-9)


@pytest.mark.parametrize("name", MECHS)
def test_eq11_per_actuator_is_each_loops_balance(name):
    """Eq. 11 per actuator from its parts: fm_i = fa_i - fb_i + mm_i l̈m_i (Eq. 8) with the Eq. 10
    forces, l̈m by finite differences of Eqs. 1-2 along the motion, and Eq. 5 per loop
    (2 fa_i + 2 fb_i = fo_i + k_i δ_i)."""
    m = MECHS[name]
    rng = np.random.default_rng(5)
    for p in _poses(m):
        v, a = rng.normal(size=m.d) * 0.3, rng.normal(size=m.d) * 2.0
        h = 1e-4
        lm = [inverse(m, p + v * t + 0.5 * a * t * t)[1] for t in (-h, 0.0, h)]
        lmdd = (lm[0] - 2 * lm[1] + lm[2]) / h ** 2
        fa, fb = dynamic_cable_forces(m, p, a)
        np.testing.assert_allclose(actuator_force(m, p, v, a), fa - fb + m.mm_i * lmdd, rtol=1e-5, atol=1e-5)
        delta = inverse(m, p)[0]
        np.testing.assert_allclose(2 * fa + 2 * fb, m.fo_i + m.k_i * delta, rtol=1e-10)
        sa, sb, _, _ = unit_vectors(m, p)
        np.testing.assert_allclose(sa @ fa + sb @ fb, m.mp * a, rtol=1e-9, atol=1e-9)  # Eq. 9


@pytest.mark.parametrize("name", MECHS)
def test_statics_per_loop(name):
    m = MECHS[name]
    for p in _poses(m):
        fa, fb = static_cable_forces(m, p)
        sa, sb, _, _ = unit_vectors(m, p)
        np.testing.assert_allclose(sa @ fa + sb @ fb, 0.0, atol=1e-9)
        np.testing.assert_allclose(2 * fa + 2 * fb, m.fo_i + m.k_i * inverse(m, p)[0], rtol=1e-10)


@pytest.mark.parametrize("name", MECHS)
def test_compiled_kernels_take_the_lists(name):
    m = MECHS[name]
    model = PointModel(m)
    rng = np.random.default_rng(7)
    for p in _poses(m):
        v, a = rng.normal(size=m.d) * 0.3, rng.normal(size=m.d) * 2.0
        t = model.terms(p, v, a)
        np.testing.assert_allclose(t.fm, actuator_force(m, p, v, a), rtol=1e-9, atol=1e-9)
        # Bm = ∂fm/∂p̈ by differences of the reference
        for j in range(m.d):
            e = np.zeros(m.d)
            e[j] = 1e-3
            col = (actuator_force(m, p, v, a + e) - actuator_force(m, p, v, a - e)) / 2e-3
            np.testing.assert_allclose(t.Bm[:, j], col, rtol=1e-7, atol=1e-9)
        fm = t.fm
        np.testing.assert_allclose(model.forward_accel(p, v, fm), a, rtol=1e-8, atol=1e-8)
        np.testing.assert_allclose(model.forward_accel(p, v, fm), forward_dynamics(m, p, v, fm), rtol=1e-9)


def test_friction_per_carriage():
    m = MECHS["spatial"]
    model = PointModel(m)
    fr = friction_table((0.5, 1.0, 1.5), (2.0, 0.0, 1.0), 3)
    p, v = np.array([0.05, -0.02, 0.01]), np.array([0.1, -0.2, 0.05])
    lmd = (inverse(m, p + 1e-6 * v)[1] - inverse(m, p - 1e-6 * v)[1]) / 2e-6
    want = np.array([0.5, 1.0, 1.5]) * np.tanh(lmd / 1e-3) + np.array([2.0, 0.0, 1.0]) * lmd
    np.testing.assert_allclose(model.friction(p, v, fr), want, rtol=1e-6)


def test_the_report_runs_on_per_actuator_values(tmp_path):
    """A config whose loops differ: the paper's symmetric cases that leave its workspace are named,
    not a failure; the rest are evaluated; the header lists the per-actuator values."""
    from cableloop.mechanism.report import write_report

    m = MECHS["planar"]
    out = write_report(m, tmp_path, grid=21, source="uneven")
    text = (tmp_path / "report.md").read_text()
    assert "mm = [0.45, 0.6] kg" in text and "fo = [18, 23] N" in text
    skipped = [r for r in out["rows"] if r["numerical"] is None]
    assert skipped and all("static workspace" in r["verdict"] for r in skipped)
    assert any(r["numerical"] is not None for r in out["rows"])
