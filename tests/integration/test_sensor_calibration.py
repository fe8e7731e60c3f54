"""Sensors with offsets and gains in the HIL plant: the controller that knows their calibration
tracks as on ideal sensors; one that does not meets a named stop, not a wrong pose."""

from __future__ import annotations

import dataclasses

import pytest

from cableloop.app import compose
from cableloop.app.hil import run_hil
from cableloop.config import apply_plant, load_config
from tests.conftest import CONFIGS
from tests.controller.test_hil import _sinusoid

SENSORS = {"encoder_offset": [3e-3, -2e-3], "deflection_offset": [4e-4, -3e-4], "deflection_gain": [1.03, 0.96]}


def _run(control: dict, plant: dict | None):
    cfg = load_config(CONFIGS / "planar.toml")
    cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, **control))
    rig = compose.build(cfg)
    if plant:
        rig = compose.with_plant(rig, apply_plant(cfg, {"sim": plant}, "sensors"), "sensors")
    traj, _ = _sinusoid(cfg, "centre", 0.5, periods=3)
    return run_hil(rig, traj).summary


def test_a_calibrated_controller_tracks_through_sensor_offsets_and_gains():
    ideal = _run({}, None)
    known = _run({k: tuple(v) for k, v in SENSORS.items()}, SENSORS)
    for s in (ideal, known):
        assert s["completed"] and s["estop"] is None and s["slack_events"] == 0
    assert known["tracking_rms_rel"]["truth"] <= 1.5 * ideal["tracking_rms_rel"]["truth"] + 2e-6, (ideal, known)


def test_an_uncalibrated_spring_sensor_is_a_named_stop_steered_by_the_encoders():
    """A spring sensor 1 mm off: the innovation gate names it, its encoder still agrees, so only
    the spring sensor is dropped and the encoders steer the run-down: no slack."""
    s = _run({}, {"deflection_offset": [1e-3, 0.0]})
    assert not s["completed"] and s["estop"] is not None
    assert s["estop"]["reason"] == "innovation" and "node 1: the spring reading" in s["estop"]["detail"], s["estop"]
    assert s["slack_events"] == 0 and s["min_tension"] > 1.0


@pytest.mark.parametrize("name", ["planar", "spatial"])
def test_spring_sensors_off_on_a_plant_far_from_its_config_stop_taut(name):
    """The hidden prototypes of the identification test (per-actuator masses, preloads, springs and
    Stribeck friction off the config, every spring sensor off in offset and gain) under the shipped
    config: the gate stops the run; the run-down, steered by the encoders, keeps every cable taut
    (dropping whole nodes instead left fewer encoders than axes and slackened a cable)."""
    from tests.integration.test_identify import HIDDEN

    cfg = load_config(CONFIGS / f"{name}.toml")
    rig = compose.with_plant(compose.build(cfg), apply_plant(cfg, HIDDEN[name], "far"), "far")
    traj, _ = _sinusoid(cfg, "centre", 0.5, periods=5)
    s = run_hil(rig, traj).summary
    assert s["estop"]["reason"] == "innovation" and "spring reading" in s["estop"]["detail"], s["estop"]
    assert s["slack_events"] == 0 and s["min_tension"] > 1.0, s["min_tension"]
