"""Tracking on a plant that is not the model: the controller keeps the shipped config, the
simulated hardware differs as a prototype's does (lockstep HIL, the paper's centre sinusoid at
half its amplitude and half the feasible frequency: the ``cableloop hil`` defaults), on the shipped
configs without their carriage friction (a row adds friction itself).

With the disturbance estimate off the rows reproduce what a model-only controller costs; with
the shipped defaults (disturbance estimate on) every row stays within 1 % of A."""

from __future__ import annotations

import dataclasses

import pytest

from cableloop.app import compose
from cableloop.app.hil import run_hil
from cableloop.config import apply_plant, load_config
from tests.conftest import CONFIGS, frictionless
from tests.controller.test_hil import _sinusoid

ROWS = {
    "nothing": {},
    "end-effector mass +20 %": {"mechanism": {"end_effector_mass": 1.2}},
    "actuator mass +20 %": {"mechanism": {"actuator_mass": 1.2}},
    "preload -15 %": {"spring": {"preload": 0.85}},
    "spring stiffness +50 N/m": {"spring": {"stiffness": ("add", 50.0)}},
    "1 N Coulomb friction per carriage": {"sim": {"carriage_friction": ("add", 1.0)}},
    "all": {"mechanism": {"end_effector_mass": 1.2, "actuator_mass": 1.2}, "spring": {"preload": 0.85},
            "sim": {"carriage_friction": ("add", 1.0)}},
}
"""plant changes: a factor on the config's value, or ("add", amount)"""

MODEL_ONLY_FLOOR = {"end-effector mass +20 %": 0.005, "actuator mass +20 %": 0.008, "preload -15 %": 0.004,
                    "1 N Coulomb friction per carriage": 0.01, "all": 0.025}
"""fractions of A a model-only controller (kp 400, kd 40, no disturbance estimate) at least
loses on these rows (measured 0.69-5.6 %): the mismatch is real"""


def _plant(cfg, row: dict) -> dict:
    out: dict = {}
    for sec, keys in row.items():
        for k, v in keys.items():
            base = getattr(getattr(cfg, sec), k)
            out.setdefault(sec, {})[k] = base + v[1] if isinstance(v, tuple) else base * v
    return out


def _run(name: str, row: str, **control):
    cfg = frictionless(load_config(CONFIGS / f"{name}.toml"))  # the rows add their own friction
    if control:
        cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, **control))
    rig = compose.build(cfg)
    if ROWS[row]:
        rig = compose.with_plant(rig, apply_plant(cfg, _plant(cfg, ROWS[row]), row), row)
    traj, _ = _sinusoid(cfg, "centre", 0.5, periods=5)
    s = run_hil(rig, traj).summary
    assert s["estop"] is None and s["completed"], s["estop"]
    assert s["slack_events"] == 0 and s["min_tension"] > 0
    return s["tracking_rms_rel"]["truth"]


@pytest.mark.parametrize("name", ["planar", "spatial"])
@pytest.mark.parametrize("row", list(ROWS))
def test_every_row_tracks_within_one_percent_of_the_amplitude(name, row):
    assert _run(name, row) < 0.01


@pytest.mark.parametrize("name", ["planar", "spatial"])
@pytest.mark.parametrize("row", list(MODEL_ONLY_FLOOR))
def test_a_model_only_controller_loses_these_rows(name, row):
    assert _run(name, row, kp=400.0, kd=40.0, disturbance_bandwidth=0.0) > MODEL_ONLY_FLOOR[row]
