"""The plant against the paper's rigid model: the rigid model is its stiff limit."""

import numpy as np
import pytest

from cableloop.hil_sim.plant import Plant, PlantParams
from cableloop.mechanism.dynamics import actuator_force, dynamic_cable_forces
from cableloop.mechanism.frequency import direction_vector, feasible_frequency
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.kinematics import jacobian
from cableloop.mechanism.modes import rigid_modes
from cableloop.mechanism.statics import static_cable_forces

PLANAR = Mechanism.planar(0.3, 0.25, 0.5, 20.0, 0.0)
PLANAR_K = Mechanism.planar(0.3, 0.25, 0.5, 20.0, 30.0)
SPATIAL = Mechanism.spatial(0.5, 0.3, 0.6, 30.0, 0.0)
STIFF = PlantParams(cable_ea=1.44e5, cable_damping=0.02)  # ≈2e5 N/m per segment


def amplitude(mech, d):
    if mech.kind == "planar":
        return 0.9 * mech.size
    return mech.size / np.sqrt(3) if d == "centre" else 0.35 * mech.size


def open_loop(mech, d, frac, periods=2.0):
    """Eq. 11 forces (zero-order hold at 1 kHz) applied open loop; returns (RMS error / A, slack events)."""
    e, A = direction_vector(mech, d), amplitude(mech, d)
    w = frac * feasible_frequency(mech, e, A).omega_max
    pl = Plant(mech, STIFF)
    p0, v0 = np.zeros(mech.d), A * w * e
    fa, fb = dynamic_cable_forces(mech, p0, 0 * p0)  # initial tensions: the plant starts in its motion
    n = mech.n
    la, lb = fa / pl.kc[:n] + pl.l0a, fb / pl.kc[n:] + pl.l0b
    pl.set_state(p0, v0, (la - lb) / 2, jacobian(mech, p0) @ v0, -(la + lb) / 4, np.zeros(mech.n))
    pl.hold[:] = 0
    t, errs, T = 0.0, [], periods * 2 * np.pi / w
    while t < T - 1e-12:
        tm = t + 5e-4
        p = A * np.sin(w * tm) * e
        pl.set_forces(actuator_force(mech, p, A * w * np.cos(w * tm) * e, -w * w * p), np.zeros(mech.n))
        pl.advance(1e-3)
        t += 1e-3
        errs.append(np.linalg.norm(pl.p - A * np.sin(w * t) * e))
    return float(np.sqrt(np.mean(np.square(errs))) / A), pl.truth().slack_events


@pytest.mark.parametrize("mech", [PLANAR, PLANAR_K, SPATIAL], ids=["planar", "planar_k", "spatial"])
@pytest.mark.parametrize("d", ["centre", "diagonal"])
def test_eq11_open_loop_tracks(mech, d):
    err, slack = open_loop(mech, d, 0.5)
    assert err < 0.005 and slack == 0


@pytest.mark.parametrize("mech", [PLANAR, SPATIAL], ids=["planar", "spatial"])
@pytest.mark.parametrize("d", ["centre", "diagonal"])
def test_slack_at_the_predicted_frequency(mech, d):
    assert open_loop(mech, d, 0.95)[1] == 0
    assert open_loop(mech, d, 1.05)[1] > 0


def test_energy_is_conserved_without_damping():
    pl = Plant(SPATIAL, PlantParams(cable_ea=2e4, cable_damping=0.0))
    fm = pl.settle(np.array([0.05, -0.03, 0.02]))
    pl.set_forces(fm + np.array([1.0, -0.5, 0.3]), np.zeros(3))  # released off equilibrium
    e0 = pl.energy()
    pl.advance(1.0)
    assert abs(pl.energy() - e0) < 1e-6 * abs(e0) + 1e-7
    assert np.linalg.norm(pl.v) > 1e-3  # it did move


def test_energy_decays_with_damping():
    pl = Plant(SPATIAL, PlantParams(cable_ea=2e4, cable_damping=0.2))
    fm = pl.settle()
    pl.set_forces(fm + 1.0, np.zeros(3))
    e0 = pl.energy()
    pl.advance(0.5)
    assert pl.energy() < e0


def test_static_equilibrium_matches_eq7():
    p = np.array([0.08, -0.05])
    pl = Plant(PLANAR, STIFF)
    pl.settle(p)
    ta, tb = pl.tensions()
    fa, fb = static_cable_forces(PLANAR, p)
    np.testing.assert_allclose(ta, fa, rtol=2e-3)
    np.testing.assert_allclose(tb, fb, rtol=2e-3)


UNEVEN = Mechanism.planar(0.3, 0.25, np.array([0.45, 0.6]), np.array([18.0, 23.0]), np.array([20.0, 45.0]))
UNEVEN_3D = Mechanism.spatial(0.5, 0.3, np.array([0.5, 0.6, 0.75]), np.array([27.0, 30.0, 34.0]))
"""per-actuator masses, preloads and stiffnesses"""


@pytest.mark.parametrize("mech", [PLANAR, PLANAR_K, SPATIAL, UNEVEN, UNEVEN_3D],
                         ids=["planar", "planar_k", "spatial", "planar_uneven", "spatial_uneven"])
def test_small_oscillations_have_the_natural_frequencies(mech):
    """Force mode, actuator forces held at their static values: the EE oscillates at the
    rigid model's natural frequencies (section 6 linearisation with mm and k; per actuator:
    the mass matrix mp E + Jlᵀ diag(mm_i) Jl, the springs per loop)."""
    p0 = np.full(mech.d, 0.02)
    pl = Plant(mech, PlantParams(cable_ea=1.44e5, cable_damping=0.0))
    fm = pl.settle(p0)
    modes = rigid_modes(mech, p0)
    for w, u in zip(modes.omega, modes.shapes):
        pl.settle(p0 + 1e-4 * np.array(u))  # at rest, displaced along the mode, internally consistent
        pl.set_forces(fm, np.zeros(mech.n))  # then released with the forces that hold p0
        dt, T = 5e-4, 20 * 2 * np.pi / w
        xs = []
        for _ in range(int(T / dt)):
            pl.advance(dt)
            xs.append((pl.p - p0) @ np.array(u))
        xs = np.array(xs) - np.mean(xs)
        spec = np.abs(np.fft.rfft(xs * np.hanning(len(xs)), n=16 * len(xs)))
        freqs = 2 * np.pi * np.fft.rfftfreq(16 * len(xs), dt)
        assert 2 * np.pi / T < freqs[np.argmax(spec)]  # the peak is a real oscillation
        assert freqs[np.argmax(spec)] == pytest.approx(w, rel=0.02)


@pytest.mark.parametrize("mech", [PLANAR, PLANAR_K, SPATIAL, UNEVEN, UNEVEN_3D],
                         ids=["planar", "planar_k", "spatial", "planar_uneven", "spatial_uneven"])
def test_settle_finds_minpacks_equilibrium(mech, monkeypatch):
    """The Newton settle against MINPACK's fsolve (the fallback path, with Newton made to fail)
    from the same start, at the reference and off it: the same state, and both residuals at
    rounding level."""
    import cableloop.hil_sim.plant as plant_mod

    rng = np.random.default_rng(5)
    n, d, fo = mech.n, mech.d, mech.fo_mean
    for p in [mech.p_ref, mech.p_ref + 0.2 * mech.size * rng.uniform(-1, 1, d)]:
        pl = Plant(mech, STIFF)
        with monkeypatch.context() as m:  # Newton alone: no fallback
            m.setattr("scipy.optimize.fsolve", lambda *a, **k: pytest.fail("Newton fell back to fsolve"))
            fm = pl.settle(p)
        x, h = pl.y[2 * d: 2 * d + n].copy(), pl.y[2 * d + 2 * n: 2 * d + 3 * n].copy()
        with monkeypatch.context() as m:
            m.setattr(plant_mod, "_newton", lambda f, z0: None)
            ref = Plant(mech, STIFF)
            fm_ref = ref.settle(p)
        np.testing.assert_allclose(fm, fm_ref, rtol=1e-8, atol=1e-9 * fo)
        np.testing.assert_allclose(x, ref.y[2 * d: 2 * d + n], atol=1e-12)
        np.testing.assert_allclose(h, ref.y[2 * d + 2 * n: 2 * d + 3 * n], atol=1e-12)
        assert np.max(np.abs(pl._residual(np.concatenate([x, h, fm]), p))) < 1e-9 * fo


def test_set_inputs_is_set_forces_and_pose_is_the_truth():
    """The simulator's list path gives the plant exactly what the array path does: saturation,
    hold flags, and a carriage entering hold (its safe-state reference from that instant); the
    lockstep driver's ``min_tension`` is the snapshot's."""
    a, b = Plant(PLANAR_K, STIFF), Plant(PLANAR_K, STIFF)
    fm0 = a.settle()
    b.settle()
    rng = np.random.default_rng(4)
    steps = [([1, 0], 0.02), ([0, 0], 0.0), ([0, 0], 0.0), ([0, 1], 0.5), ([1, 1], 0.0), ([0, 0], 0.0)]
    saturated = False
    for hold, kick in steps:
        fm = (fm0 + rng.normal(0.0, 3.0, 2)).tolist()
        fm[0] += 400.0 * kick  # beyond force_max once: saturated on both paths
        decel, ramp = [12.0, 8.0], [0.05, 0.02]
        a.set_forces(np.array(fm), np.array(hold), np.array(decel), np.array(ramp))
        b.set_inputs(fm, hold, decel, ramp)
        for pl in (a, b):
            pl.advance(0.01)
        np.testing.assert_array_equal(a.fm, b.fm)
        saturated |= a.fm[0] == a.params.force_max
        np.testing.assert_array_equal(a.hold, b.hold)
        np.testing.assert_array_equal(a.xhold, b.xhold)
        np.testing.assert_array_equal(a.y, b.y)
        assert b.min_tension() == a.truth().min_tension
    assert saturated
    assert a.hold.tolist() == [0, 0] and a.xhold[3].tolist() == [12.0, 8.0]  # both carriages entered hold once
    b.stats[0] = np.inf  # no advance since: the tensions now
    assert b.min_tension() == float(min(min(t) for t in b.tensions()))
