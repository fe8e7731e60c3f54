"""The simulated hardware as ``[sim]`` describes it: the plant's parameters and the
pulleys where they are really mounted (``pulley_error_a``/``_b`` added to the config's)."""

from __future__ import annotations

import dataclasses

import numpy as np

from cableloop.config import SimSection
from cableloop.errors import ConfigError
from cableloop.hil_sim.plant import PlantParams
from cableloop.mechanism.geometry import Mechanism

__all__ = ["plant_params", "with_pulley_errors"]


def plant_params(s: SimSection) -> PlantParams:
    """``[sim]`` → :class:`PlantParams` (per-carriage values stay per carriage)."""
    return PlantParams(cable_ea=s.cable_ea, cable_damping=s.cable_damping, pulley_mass=s.pulley_mass,
                       friction=s.carriage_friction, viscous=s.carriage_viscous, force_max=s.force_max,
                       stroke=s.stroke, dt=1.0 / s.physics_rate, cable_mode_damping=s.cable_mode_damping,
                       breakaway=s.carriage_breakaway, stribeck_speed=s.stribeck_speed)


def with_pulley_errors(mech: Mechanism, s: SimSection) -> Mechanism:
    """``mech`` with its pulleys moved by ``[sim] pulley_error_a/_b`` (m); the reference pose and
    the encoders' zero stay at the origin, as homing at the reference leaves them."""
    if s.pulley_error_a is None and s.pulley_error_b is None:
        return mech
    ea = np.zeros_like(mech.a) if s.pulley_error_a is None else np.array(s.pulley_error_a)
    eb = np.zeros_like(mech.b) if s.pulley_error_b is None else np.array(s.pulley_error_b)
    if ea.shape != mech.a.shape or eb.shape != mech.b.shape:
        raise ConfigError(f"sim.pulley_error_a/pulley_error_b: expected {mech.n} points of {mech.d} coordinates")
    moved = dataclasses.replace(mech, a=mech.a + ea, b=mech.b + eb)
    try:
        moved.check_encloses_reference()
    except ConfigError as e:
        why = str(e).removeprefix("mechanism.pulleys_a/pulleys_b: ")
        raise ConfigError(f"sim.pulley_error_a/pulley_error_b: the pulleys as mounted: {why}") from None
    return moved
