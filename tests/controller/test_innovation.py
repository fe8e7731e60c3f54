"""The estimator's innovation gate in flight: sensor faults and a broken cable detected within
20 ms and stopped without slack where the controller can still drive, one implausible frame
refused, and no false alarm on a plant that differs from the model."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.app.hil import run_hil
from cableloop.cli import main
from cableloop.config import load_config
from cableloop.mechanism.statics import in_workspace
from tests.conftest import CONFIGS, frictionless
from tests.controller.test_supervision import FAULT_AT, _paper_sinusoid

SENSOR_FAULTS = [
    "freeze:node=1,at={at}",
    "jump:node=1,at={at},size=0.005",
    "freeze:node=2,at={at},sensor=delta",
    "jump:node=2,at={at},size=0.001,sensor=delta",
]

TRUTH = """\
[mechanism]
end_effector_mass = {mp}
actuator_mass = {mm}
[spring]
preload = {fo}
[sim]
carriage_friction = {fc}
"""


def _run(cfg, faults=(), **kw):
    """run_hil with the simulated time of every event."""
    events: list[tuple[str, float, dict]] = []
    box: dict = {}
    res = run_hil(cfg, _paper_sinusoid(getattr(cfg, "cfg", cfg)), faults=faults,
                  on_event=lambda k, info: events.append((k, box["c"].clock() if "c" in box else 0.0, info)),
                  on_cycle=lambda c, tr: box.setdefault("c", c), **kw)
    return res, events


def _first(events, *kinds):
    return next(t for k, t, _ in events if k in kinds)


@pytest.mark.parametrize("config", ["planar.toml", "spatial.toml"])
@pytest.mark.parametrize("fault", SENSOR_FAULTS)
def test_a_sensor_fault_is_detected_in_20_ms_and_stopped_with_taut_cables(config, fault):
    cfg = load_config(CONFIGS / config)
    res, events = _run(cfg, (fault.format(at=FAULT_AT),))
    s = res.summary
    assert s["estop"] is not None and s["estop"]["reason"] == "innovation", s["estop"]
    assert s["estop"]["category"] == 1 and s["estop"]["controlled"] and s["estop"]["overtook"] is None
    node = fault.split("node=")[1][0]
    assert f"node {node}:" in s["estop"]["detail"]
    detected = _first(events, "controlled_stop") - FAULT_AT
    assert 0 <= detected <= 0.020, detected
    # the stop: the plan run down to rest on the remaining sensors, no cable slack, then the safe state
    assert s["slack_events"] == 0 and s["min_tension"] > 0.5 * cfg.control.tension_margin
    assert set(s["node_states"].values()) == {"FAULT"}
    assert in_workspace(res.controller.mech, res.simulator.truth().p)
    assert np.linalg.norm(res.simulator.truth().v) < 1e-3


@pytest.mark.parametrize("config", ["planar.toml", "spatial.toml"])
def test_a_broken_cable_is_detected_within_20_ms(config):
    cfg = load_config(CONFIGS / config)
    res, events = _run(cfg, (f"break:cable=a1,at={FAULT_AT}",))
    s = res.summary
    assert not s["completed"] and s["estop"] is not None
    detected = _first(events, "controlled_stop", "estop") - FAULT_AT
    assert 0 <= detected <= 0.020, detected


def test_a_stop_that_cuts_a_controlled_stop_short_names_it():
    """Node 1's encoder jumps (innovation: a controlled stop), then node 2 falls silent during the
    run-down (feedback timeout, category 0): the ESTOP names the silence and the stop it overtook."""
    cfg = load_config(CONFIGS / "planar.toml")
    res, events = _run(cfg, (f"jump:node=1,at={FAULT_AT},size=0.01", f"silent:node=2,at={FAULT_AT + 0.05}"))
    est = res.summary["estop"]
    assert [i["reason"] for k, _, i in events if k == "controlled_stop"] == ["innovation"]
    assert est["reason"] == "feedback_timeout" and est["category"] == 0 and not est["controlled"]
    assert est["overtook"] == "innovation" and "node 2" in est["detail"]
    assert _first(events, "estop") > _first(events, "controlled_stop") >= FAULT_AT


def _spike(cfg):
    res, _ = _run(cfg, (f"jump:node=1,at={FAULT_AT},size=0.01,duration=0.001",))
    return res.summary


def test_one_implausible_frame_is_refused_not_fused():
    """One FB frame 10 mm off with a valid CRC and counter: not fused, the run goes on (without
    carriage friction, whose floor would hide a fused frame's error)."""
    cfg = frictionless(load_config(CONFIGS / "planar.toml"))
    s = _spike(cfg)
    assert s["completed"] and s["estop"] is None
    assert s["innovation"]["gated_cycles"] == {"1": 1, "2": 0}
    assert s["slack_events"] == 0 and s["tracking_max"]["truth"] < 1e-4


def test_without_the_gate_the_same_frame_is_fused():
    """The gate is what protects the run: with it open the frame is fused and moves the carriage
    off the plan: 0.2 mm against the gated run's < 0.1 mm with the correction limit spreading the
    estimate's jump over cycles (``correction_slew``), over 0.5 mm without it."""
    cfg = frictionless(load_config(CONFIGS / "planar.toml"))
    cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, innovation_gate=1e300))
    s = _spike(cfg)
    assert s["innovation"]["gated_cycles"] == {"1": 0, "2": 0}
    assert s["tracking_max"]["truth"] > 1.5e-4
    unlimited = _spike(dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, correction_slew=0.0)))
    assert unlimited["tracking_max"]["truth"] > 5e-4


def test_innovation_cycles_is_the_persistence_of_the_gate():
    cfg = load_config(CONFIGS / "planar.toml")
    cfg = dataclasses.replace(cfg, control=dataclasses.replace(cfg.control, innovation_cycles=3))
    res, events = _run(cfg, (f"jump:node=1,at={FAULT_AT},size=0.01,duration=0.0025",))  # 2-3 frames
    s = res.summary
    assert s["estop"] is None or s["innovation"]["gated_cycles"]["1"] >= 3
    res, events = _run(cfg, (f"jump:node=1,at={FAULT_AT},size=0.01,duration=0.0015",))  # 1-2 frames
    assert res.summary["estop"] is None and 1 <= res.summary["innovation"]["gated_cycles"]["1"] <= 2


@pytest.mark.parametrize("config", ["planar.toml", "spatial.toml"])
def test_no_false_alarm_on_a_plant_that_differs_from_the_model(config, tmp_path):
    """Masses +20 %, preload -15 %, 1 N friction per carriage: the readings still fit the model
    within the gate with room to spare (the innovations are small). The configs without their own
    friction: the plant's 1 N is all the controller does not know."""
    cfg = frictionless(load_config(CONFIGS / config))
    truth = tmp_path / "truth.toml"
    truth.write_text(TRUTH.format(mp=1.2 * cfg.mechanism.end_effector_mass, mm=1.2 * cfg.mechanism.actuator_mass,
                                  fo=0.85 * cfg.spring.preload, fc=1.0))
    rig = compose.build(cfg, truth)
    assert rig.plant_mech.mp == pytest.approx(1.2 * rig.mech.mp)
    assert rig.plant_cfg.sim.carriage_friction == 1.0
    res, _ = _run(rig)
    s = res.summary
    assert s["completed"] and s["estop"] is None, s["estop"]
    assert set(s["innovation"]["gated_cycles"].values()) == {0}
    assert max(s["innovation"]["d2_max"].values()) < cfg.control.innovation_gate / 4
    # and the plant really differed: the tracking error is far above the perfect-knowledge one
    assert s["tracking_rms"]["truth"] > 0.005 * _paper_sinusoid(cfg).amplitude


def test_plant_file_errors_name_the_file_and_key(tmp_path, capsys):
    bad = tmp_path / "truth.toml"
    for text, key in (("[control]\nkp = 1\n", "[control]"), ("[mechanism]\nend_effector_mass = -1\n",
                                                              "mechanism.end_effector_mass"),
                      ("[sim]\ncarriage_friction = 'x'\n", "sim.carriage_friction"),
                      ("[mechanism]\nkind = 'spatial'\n", "mechanism.kind")):
        bad.write_text(text)
        rc = main(["hil", str(CONFIGS / "planar.toml"), "--plant", str(bad), "--duration", "0.1", "--json"])
        err = capsys.readouterr().err
        assert rc == 2 and str(bad) in err and key in err and "Traceback" not in err, (text, err)


def test_the_plant_file_reaches_the_simulator_only(tmp_path, capsys):
    truth = tmp_path / "truth.toml"
    truth.write_text("[mechanism]\nend_effector_mass = 0.3\n")
    rc = main(["hil", str(CONFIGS / "planar.toml"), "--plant", str(truth), "--periods", "2", "--json"])
    out = json.loads(capsys.readouterr().out)
    assert rc == 0 and out["completed"]
    rig = compose.load(CONFIGS / "planar.toml", truth)
    assert rig.mech.mp == 0.25 and rig.plant_mech.mp == 0.3  # the controller keeps its config
    assert Path(rig.plant_cfg.source).name != "planar.toml"


def test_when_every_node_fails_the_gate_the_stop_is_immediate():
    """Both nodes' encoders jump at once: no reading is left to run a controlled stop on, so
    it is category 0 (the ESTOP at once, the nodes' braking), named innovation."""
    cfg = load_config(CONFIGS / "planar.toml")
    res, _ = _run(cfg, (f"jump:node=1,at={FAULT_AT},size=0.005", f"jump:node=2,at={FAULT_AT},size=0.005"))
    s = res.summary
    assert s["estop"]["reason"] == "innovation" and "every node" in s["estop"]["detail"], s["estop"]
    assert s["estop"]["category"] == 0 and not s["estop"]["controlled"] and s["slack_events"] == 0
