"""The simulator as a peer on a real python-can bus, driven through BusMaster."""

import dataclasses
import subprocess
import sys
import time

import numpy as np
import pytest

from cableloop.config import load_config
from firmware_iface.frames import make_cmd
from firmware_iface.master import BusMaster
from firmware_iface.states import Fault, Mode, State
from hil_sim.sim import Simulator

from tests.conftest import CONFIGS, ROOT


def setup(bus_factory, faults=(), **sim_overrides):
    cfg = load_config(CONFIGS / "planar.toml")
    if sim_overrides:
        cfg = dataclasses.replace(cfg, sim=dataclasses.replace(cfg.sim, **sim_overrides))
    sim = Simulator(cfg, bus_factory(), extra_faults=faults)
    m = BusMaster(bus_factory(), [1, 2], heartbeat_timeout=0.5)
    return cfg, sim, m


def pump(sim, m, until, timeout=2.0):
    end = time.monotonic() + timeout
    while not until():
        assert time.monotonic() < end, "timed out"
        sim.step(0.0)
        m.drain()
        time.sleep(0.0005)


def enable(sim, m):
    pump(sim, m, lambda: m.all_in(State.READY))
    m.enable()
    pump(sim, m, lambda: m.all_in(State.ENABLED))


def cycle(sim, m, forces, k=1):
    for _ in range(k):
        m.send_command(m.modes(Mode.FORCE), forces)
        pump(sim, m, lambda: all(v.feedback_cycle == m.cycle for v in m.nodes.values()))


def test_lockstep_holds_static_pose(bus_factory):
    cfg, sim, m = setup(bus_factory, noise_lm=0.0, noise_delta=0.0)
    enable(sim, m)
    cycle(sim, m, [0.0, 0.0])
    t1 = sim.truth().t
    cycle(sim, m, [0.0, 0.0], k=199)  # fm = 0 holds the reference (symmetry)
    tr = sim.truth()
    assert tr.t - t1 == pytest.approx(0.199, abs=1e-9)  # one control period per CMD, lockstep
    assert np.linalg.norm(tr.p) < 1e-6 and tr.slack_events == 0
    assert m.nodes[1].feedback.position == pytest.approx(0.0, abs=1e-6)


def test_force_moves_the_end_effector(bus_factory):
    cfg, sim, m = setup(bus_factory)
    enable(sim, m)
    cycle(sim, m, [2.0, 0.0], k=100)
    assert abs(sim.truth().p[0]) + abs(sim.truth().p[1]) > 1e-3
    assert m.nodes[1].feedback.position == pytest.approx(sim.truth().lm[0], abs=2e-5)


def test_dead_controller_trips_watchdog_in_lockstep(bus_factory):
    cfg, sim, m = setup(bus_factory)
    enable(sim, m)
    cycle(sim, m, [1.0, 0.0], k=5)
    pump(sim, m, lambda: m.all_in(State.FAULT), timeout=1.0)
    assert all(n.fault is Fault.COMMAND_TIMEOUT for n in sim.nodes)
    assert all(n.in_safe_state for n in sim.nodes) and all(sim.plant.hold == 1)


def test_corrupted_command_is_never_applied(bus_factory):
    cfg, sim, m = setup(bus_factory)
    enable(sim, m)
    cycle(sim, m, [1.0, -1.0], k=3)
    bad = make_cmd(9, [1, 1, 0], [50.0, 50.0, 0.0])
    bad.data[5] ^= 0x04
    rogue = bus_factory()
    rogue.send(bad)
    pump(sim, m, lambda: sum(sim.nodes[0].rejects.values()) >= 1)
    assert sim.nodes[0].force_setpoint == pytest.approx(1.0)
    assert sim.nodes[0].rejects["crc"] == 1


def test_estop_puts_every_node_in_safe_state(bus_factory):
    cfg, sim, m = setup(bus_factory)
    enable(sim, m)
    cycle(sim, m, [1.0, 1.0], k=3)
    m.estop()
    pump(sim, m, lambda: m.all_in(State.FAULT))
    assert all(v.fault is Fault.ESTOP for v in m.nodes.values()) and all(sim.plant.hold == 1)


def test_silent_node_is_detected(bus_factory):
    cfg, sim, m = setup(bus_factory, faults=("silent:node=2,at=0.05",))
    enable(sim, m)
    m.heartbeat_timeout = 0.1
    for _ in range(120):
        m.send_command(m.modes(Mode.FORCE), [0.0, 0.0])
        for _ in range(3):
            sim.step(0.0)
        m.drain()
    assert m.nodes[2].feedback_cycle < m.cycle - 50
    assert m.nodes[1].feedback_cycle == m.cycle


def test_broken_cable_goes_slack(bus_factory):
    cfg, sim, m = setup(bus_factory, faults=("break:cable=a1,at=0.02",))
    enable(sim, m)
    cycle(sim, m, [0.0, 0.0], k=60)
    assert sim.truth().slack_events == 0  # broken is not slack: it carries nothing, counted apart
    assert sim.truth().tension_a[0] == 0.0
    assert np.linalg.norm(sim.truth().p) > 1e-3  # and the end-effector is pulled away


@pytest.mark.parametrize("args,match", [
    (["--fault", "drop:rate=7"], "rate expected"),
    (["--mode", "fast"], "invalid choice"),
])
def test_sim_cli_bad_input(args, match):
    r = subprocess.run([sys.executable, "-m", "cableloop", "sim", str(CONFIGS / "planar.toml"), *args],
                       capture_output=True, text=True, cwd=ROOT)
    assert r.returncode == 2 and match in r.stderr
