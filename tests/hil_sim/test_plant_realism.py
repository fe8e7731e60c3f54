"""The plant's realism terms, each against a computation of its own: per-actuator masses and
springs, each side's cable stiffness from its length, the cable mode's damping, Stribeck
friction, sensor offsets and gains, pulleys that are not where the config says."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.optimize import curve_fit

from cableloop.config import SimSection
from cableloop.errors import ConfigError
from cableloop.hil_sim.hardware import plant_params, with_pulley_errors
from cableloop.hil_sim.plant import Plant, PlantParams
from cableloop.hil_sim.sensors import Sensors
from cableloop.mechanism.geometry import Mechanism
from cableloop.mechanism.modes import rigid_modes
from cableloop.mechanism.statics import static_cable_forces
from tests.hil_sim.test_plant import UNEVEN, UNEVEN_3D


def test_each_side_is_as_stiff_as_its_own_length_and_carries_its_loops_preload():
    a = np.array([[0.32, 0.27], [-0.26, 0.31]])
    mech = dataclasses.replace(UNEVEN, a=a, b=np.array([[-0.3, -0.33], [0.29, -0.28]]))
    pl = Plant(mech, PlantParams(cable_ea=2e4))
    L = np.concatenate([np.linalg.norm(mech.a, axis=1), np.linalg.norm(mech.b, axis=1)]) + mech.size
    np.testing.assert_allclose(pl.kc, 2e4 / L, rtol=1e-12)
    assert np.ptp(pl.kc) > 0.03 * pl.kc.mean()  # the layout makes them differ
    ta, tb = pl.tensions()  # settled at the reference: the static cable forces of Eq. 7, loop by loop
    fa, fb = static_cable_forces(mech, mech.p_ref)
    np.testing.assert_allclose(ta, fa, rtol=3e-3)
    np.testing.assert_allclose(tb, fb, rtol=3e-3)
    ta, tb = Plant(UNEVEN, PlantParams(cable_ea=2e4)).tensions()  # symmetric: fo_i / 4 on every side
    np.testing.assert_allclose(ta, UNEVEN.fo_i / 4, rtol=1e-9)
    np.testing.assert_allclose(tb, UNEVEN.fo_i / 4, rtol=1e-9)


@pytest.mark.parametrize("mech", [UNEVEN, UNEVEN_3D], ids=["planar", "spatial"])
def test_per_actuator_values_move_the_modes(mech):
    """The per-actuator lists are not averaged away: the rigid modes differ from the means'
    (the plant oscillates at the former: test_plant.py, small oscillations)."""
    p0 = np.full(mech.d, 0.02)
    modes = rigid_modes(mech, p0)
    uniform = rigid_modes(dataclasses.replace(mech, mm=mech.mm_mean, fo=mech.fo_mean, k=mech.k_mean), p0)
    assert np.max(np.abs(np.sort(modes.omega) / np.sort(uniform.omega) - 1)) > 0.02


def _ringdown(mech: Mechanism, zeta: float) -> tuple[float, float]:
    """(ω, ζ) of the end-effector's free response to a small velocity kick, carriages under the
    forces that hold it: a damped sinusoid fitted over the first 12 ms (the rigid modes, ~6 rad/s,
    are a slow trend there)."""
    pl = Plant(mech, PlantParams(cable_ea=2e4, cable_mode_damping=zeta))
    fm = pl.settle()
    pl.set_forces(fm, np.zeros(mech.n))
    pl.y[0] = 0.0
    pl.y[mech.d] = 1e-4  # m/s along x
    t = np.arange(120) * 1e-4
    xs = []
    for _ in t:
        xs.append(pl.p[0])
        pl.advance(1e-4)

    def model(t, a, b, s, w, c0, c1, c2):
        return np.exp(-s * t) * (a * np.cos(w * t) + b * np.sin(w * t)) + c0 + c1 * t + c2 * t * t

    w0 = pl.cable_mode()
    guess = (0.0, 1e-4 / w0, zeta * w0, w0, 0.0, 0.0, 0.0)
    (a, b, s, w, *_), _ = curve_fit(model, t, xs, p0=guess, maxfev=20000)
    wn = math.hypot(w, s)
    return wn, s / wn


def test_the_cable_mode_rings_down_with_the_damping_asked_for():
    for zeta in (0.03, 0.08):
        w, z = _ringdown(UNEVEN, zeta)
        assert z == pytest.approx(zeta, rel=0.15), (w, z)
    assert _ringdown(UNEVEN, 0.03)[0] == pytest.approx(Plant(UNEVEN, PlantParams(cable_ea=2e4)).cable_mode(),
                                                        rel=0.05)


def test_stribeck_friction_law():
    """The carriage's friction force at set speeds (no cable damping: the tensions do not depend
    on speeds): Fc + (Fs - Fc) exp(-(v/vs)²) with the sign of v, plus viscous b v."""
    fc, fs, vs, b = np.array([0.6, 1.1]), np.array([0.9, 1.6]), 0.01, np.array([1.2, 2.0])
    pl = Plant(UNEVEN, PlantParams(cable_ea=2e4, cable_damping=0.0, friction=tuple(fc), breakaway=tuple(fs),
                                   stribeck_speed=vs, viscous=tuple(b)))
    fm = pl.settle()
    pl.set_forces(fm, np.zeros(2))
    n = 2
    for v in (0.004, 0.01, 0.03, -0.02, 0.2):
        pl.y[2 * 2 + n: 2 * 2 + 2 * n] = v
        acc = pl._carriage_accel()
        ta, tb = pl.tensions()
        friction = fm + tb - ta - UNEVEN.mm_i * acc
        want = (fc + (fs - fc) * np.exp(-(v / vs) ** 2)) * np.tanh(v / 1e-3) + b * v
        np.testing.assert_allclose(friction, want, rtol=1e-9, atol=1e-12)


def test_sensors_read_through_their_offsets_and_gains():
    sim = SimSection(noise_lm=0.0, noise_delta=0.0, encoder_resolution=1e-9, encoder_offset=(1e-3, -2e-3),
                     deflection_offset=(2e-4, -1e-4), deflection_gain=(1.05, 0.9))
    s = Sensors(sim, 2, 2, np.random.default_rng(0))
    y = [0.0] * 12
    y[4:6] = [0.01, -0.02]  # x
    y[8:10] = [0.003, 0.004]  # h
    lm, de = s.read(y)
    np.testing.assert_allclose(lm, [0.011, -0.022], atol=2e-9)
    np.testing.assert_allclose(de, [1.05 * 0.003 + 2e-4, 0.9 * 0.004 - 1e-4], atol=1e-12)


def test_pulleys_where_they_really_are():
    sim = SimSection(pulley_error_a=((0.004, -0.002), (0.0, 0.003)), pulley_error_b=((-0.001, 0.0), (0.002, 0.002)))
    moved = with_pulley_errors(UNEVEN, sim)
    np.testing.assert_allclose(moved.a - UNEVEN.a, [[0.004, -0.002], [0.0, 0.003]])
    np.testing.assert_allclose(moved.b - UNEVEN.b, [[-0.001, 0.0], [0.002, 0.002]])
    np.testing.assert_allclose(moved.mm_i, UNEVEN.mm_i)
    with pytest.raises(ConfigError, match="pulley_error"):
        with_pulley_errors(UNEVEN, SimSection(pulley_error_a=((-0.7, -0.7), (0.0, 0.0))))


def test_the_simulator_is_built_on_the_pulleys_as_mounted():
    """The rig's plant mechanism (what ``compose.simulator`` builds the plant from) has the pulley
    errors of [sim], of CONFIG or of a plant file; the controller's keeps the config's pulleys."""
    from cableloop.app import compose
    from cableloop.config import apply_plant, load_config
    from tests.conftest import CONFIGS

    cfg = load_config(CONFIGS / "planar.toml")
    err = ((0.004, -0.002), (0.0, 0.003))
    own = compose.build(dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, pulley_error_a=err)))
    np.testing.assert_allclose(own.plant_mech.a - own.mech.a, err)
    np.testing.assert_allclose(own.plant_mech.b, own.mech.b)
    filed = compose.with_plant(compose.build(cfg), apply_plant(cfg, {"sim": {"pulley_error_b": [list(e) for e in err]},
                                                                    "mechanism": {"end_effector_mass": 0.3}}, "f"), "f")
    np.testing.assert_allclose(filed.plant_mech.b - filed.mech.b, err)
    assert filed.plant_mech.mp == 0.3 and filed.mech.mp == cfg.mechanism.end_effector_mass


def test_plant_params_from_sim_keep_per_carriage_values():
    sim = SimSection(carriage_friction=(0.5, 0.7), carriage_breakaway=(0.6, 0.9), carriage_viscous=1.0)
    p = plant_params(sim)
    pl = Plant(UNEVEN, p)
    np.testing.assert_allclose(pl.fric[:2], [[0.5, 0.7], [0.6, 0.9]])
    np.testing.assert_allclose(pl.visc, [1.0, 1.0])
