import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces, forward_dynamics, mass_matrix
from cableloop.mechanism.kinematics import inverse, unit_vectors
from cableloop.mechanism.statics import spring_force
from tests.conftest import MECHS
from tests.mechanism.helpers import workspace_points


@settings(max_examples=80, deadline=None)
@given(name=st.sampled_from(sorted(MECHS)), seed=st.integers(0, 10_000))
def test_eq10_satisfies_eqs_5_and_9(name, seed):
    mech = MECHS[name]
    rng = np.random.default_rng(seed)
    p = workspace_points(mech, rng, 1)[0]
    acc = rng.normal(size=mech.d) * 5
    fa, fb = dynamic_cable_forces(mech, p, acc)
    sa, sb, _, _ = unit_vectors(mech, p)
    fs = spring_force(mech, inverse(mech, p)[0])
    np.testing.assert_allclose(2 * fa + 2 * fb, fs, rtol=1e-10)  # Eq. 5
    np.testing.assert_allclose(sa @ fa + sb @ fb, mech.mp * acc, atol=1e-9 * mech.fo)  # Eq. 9


def test_eq11_against_eq8_with_finite_differenced_lm(mech):
    """fm = Mm l̈m - fb + fa (Eq. 8), with l̈m by central differences of lm(p(t))
    and fa, fb from a direct solve of Eqs. 5 and 9."""
    rng = np.random.default_rng(11)
    h = 1e-4
    for p0 in workspace_points(mech, rng, 8, margin=0.1):
        w = rng.uniform(2, 10)
        amp = rng.normal(size=mech.d) * 0.02 * mech.size
        path = lambda t: p0 + amp * np.sin(w * t)  # noqa: E731
        t = rng.uniform(0, 1)
        p = path(t)
        v = amp * w * np.cos(w * t)
        acc = -amp * w * w * np.sin(w * t)
        lmdd = (inverse(mech, path(t + h))[1] - 2 * inverse(mech, p)[1] + inverse(mech, path(t - h))[1]) / h**2
        sa, sb, _, _ = unit_vectors(mech, p)
        fs = spring_force(mech, inverse(mech, p)[0])
        n = mech.n
        x = np.linalg.solve(np.block([[sa, sb], [np.eye(n), np.eye(n)]]),
                            np.concatenate([mech.mp * acc, fs / 2]))
        fm_ref = mech.mm * lmdd - x[n:] + x[:n]
        np.testing.assert_allclose(actuator_force(mech, p, v, acc), fm_ref, rtol=1e-5, atol=1e-5 * mech.fo)


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(MECHS)), seed=st.integers(0, 10_000))
def test_forward_dynamics_inverts_eq11(name, seed):
    mech = MECHS[name]
    rng = np.random.default_rng(seed)
    p = workspace_points(mech, rng, 1)[0]
    v, acc = rng.normal(size=(2, mech.d))
    fm = actuator_force(mech, p, v, acc)
    np.testing.assert_allclose(forward_dynamics(mech, p, v, fm), acc, atol=1e-9)


def test_trajectory_is_vectorised(mech):
    t = np.linspace(0, 1, 50)[:, None]
    e = np.ones(mech.d) / np.sqrt(mech.d)
    p = 0.3 * mech.size * np.sin(3 * t) * e
    v = 0.9 * mech.size * np.cos(3 * t) * e
    acc = -9 * p
    fm = actuator_force(mech, p, v, acc)
    assert fm.shape == (50, mech.n)
    np.testing.assert_allclose(fm[17], actuator_force(mech, p[17], v[17], acc[17]), atol=1e-12)


def test_mass_matrix_is_kinetic_energy(mech):
    """½ṗᵀMṗ = ½mp|ṗ|² + ½mm|l̇m|² with l̇m from finite differences."""
    rng = np.random.default_rng(5)
    p = workspace_points(mech, rng, 1)[0]
    v = rng.normal(size=mech.d)
    h = 1e-6
    lmd = (inverse(mech, p + h * v)[1] - inverse(mech, p - h * v)[1]) / (2 * h)
    ke = 0.5 * mech.mp * v @ v + 0.5 * mech.mm * lmd @ lmd
    np.testing.assert_allclose(0.5 * v @ mass_matrix(mech, p) @ v, ke, rtol=1e-7)
