"""Fault cases end in the documented safe state with the reason reported.

Safe states (firmware_iface/states.py, PROTOCOL.md): a node in READY or FAULT
holds its actuator (brake / position hold); the plant's carriages are then in
hold (``plant.hold == 1``).
"""

from __future__ import annotations

import numpy as np
import pytest

from cableloop.app import compose
from cableloop.app.hil import run_hil
from cableloop.app.lockstep import LockstepDriver
from cableloop.config import load_config
from cableloop.controller.session import run_session
from cableloop.controller.trajectory import Sinusoid
from cableloop.firmware_iface.frames import make_cmd, make_feedback
from cableloop.firmware_iface.leanbus import LeanVirtualBus
from cableloop.firmware_iface.master import BusMaster
from cableloop.firmware_iface.states import Fault, State
from cableloop.mechanism.frequency import direction_vector
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS

pytestmark = pytest.mark.usefixtures("node_impl")  # every case with the Python and the C node logic


def _traj(cfg, omega=10.0, periods=3):
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    return Sinusoid(direction_vector(mech, "centre"), 0.1, omega, periods=periods, ramp_periods=2)


def _all_held(res) -> bool:
    return bool(np.all(res.simulator.plant.hold == 1))


def test_node_stops_answering_estops_with_the_reason():
    cfg = load_config(CONFIGS / "spatial.toml")
    res = run_hil(cfg, _traj(cfg), faults=("silent:node=2,at=1.0",))
    s = res.summary
    assert s["estop"]["reason"] == "feedback_timeout" and "node 2" in s["estop"]["detail"]
    assert all(n.state is State.FAULT for n in res.simulator.nodes)  # ESTOP obeyed, even by the mute node
    assert {n.fault for n in res.simulator.nodes} == {Fault.ESTOP}
    assert _all_held(res)


def test_frames_dropped_at_5_percent_are_ridden_through():
    cfg = load_config(CONFIGS / "planar.toml")
    traj = _traj(cfg)
    s = run_hil(cfg, traj, faults=("drop:rate=0.05",)).summary
    assert s["estop"] is None and s["completed"]
    assert s["sim"]["dropped"] > 100 and s["late_feedback_cycles"] > 100
    assert s["tracking_rms"]["truth"] < 0.01 * traj.amplitude
    assert set(s["node_states"].values()) == {"READY"}


def test_node_holding_back_its_answers_then_a_burst_is_ridden_through():
    """Node 1 holds its answers for 30 ms (30 SYNCs: past the 4-bit counter's wrap), then
    sends them in one burst: no e-stop (under feedback_timeout_cycles), the stall's cycles
    and two more (the master confirms the node is answering promptly again) without node
    1's sample, tracking and estimate as good as without the fault. (The lockstep driver
    reads the whole queue each cycle; the realtime path, ``BusMaster.collect``, is where
    the counter's alias kept the loop 16 cycles behind: tests/firmware_iface/
    test_feedback_index.py.)"""
    cfg = load_config(CONFIGS / "planar.toml")
    traj = _traj(cfg)
    ref = run_hil(cfg, traj).summary
    res = run_hil(cfg, traj, faults=("burst:node=1,at=1.0,duration=0.03",))
    s = res.summary
    assert s["estop"] is None and s["completed"]
    assert s["sim"]["delayed"] >= 30  # the FBs (and any STATUS) held by the stall
    assert 30 <= s["late_feedback_cycles"] - ref["late_feedback_cycles"] <= 34  # the stall + 2 to confirm
    assert s["estimator_rms"] < 2 * ref["estimator_rms"] + 2e-5
    assert s["tracking_rms"]["truth"] < 0.01 * traj.amplitude


def test_one_corrupted_frame_is_counted_and_dropped_never_applied():
    cfg = load_config(CONFIGS / "planar.toml")
    traj = _traj(cfg)
    seen = {}

    def inject(ctrl, truth):
        if ctrl.cycles == 1500 and "done" not in seen:
            bad = make_feedback(1, 7, 0.2, 0.0)  # a plausible FB1 reading 0.2 m away...
            bad.data = bytearray(bad.data)
            bad.data[0] ^= 0x5A  # ...whose CRC no longer matches
            with LeanVirtualBus(channel=ctrl.master.bus.inner.channel_id) as b:
                b.send(bad)
            seen["done"] = ctrl.cycles

    res = run_hil(cfg, traj, on_cycle=inject)
    s = res.summary
    assert seen and s["rejects"]["controller"]["crc"] == 1
    # the nodes drop it too, but it is not one of the controller's frames: not in their STATUS Rejects
    assert s["rejects"]["nodes"] == {1: 0, 2: 0} and s["frames_rejected"] == 1
    assert s["estop"] is None and s["completed"]
    # never applied: the estimate never jumped towards the bogus 0.2 m reading
    assert s["tracking_max"]["estimate"] < 1e-3


def test_a_corrupted_cmd_is_refused_by_every_node_and_reported_in_status():
    cfg = load_config(CONFIGS / "planar.toml")
    seen = {}

    def inject(ctrl, truth):
        if ctrl.cycles == 1500 and "done" not in seen:
            bad = make_cmd(9, [1, 1], [150.0, 150.0])  # full force on both actuators...
            bad.data = bytearray(bad.data)
            bad.data[0] ^= 0x5A  # ...with a CRC that no longer matches
            with LeanVirtualBus(channel=ctrl.master.bus.inner.channel_id) as b:
                b.send(bad)
            seen["done"] = ctrl.cycles

    res = run_hil(cfg, _traj(cfg), on_cycle=inject)
    s = res.summary
    assert seen and all(n.rejects["crc"] == 1 and n.e2e_rejects == 1 for n in res.simulator.nodes)
    assert s["rejects"]["nodes"] == {1: 1, 2: 1} and s["frames_rejected"] == 2  # via their STATUS
    assert s["estop"] is None and s["completed"] and s["tracking_max"]["estimate"] < 1e-3


def test_e2e_errors_on_the_way_to_the_nodes_estop():
    """Corrupted CMDs are dropped by the nodes; the controller sees no bad frame itself, only
    a missing answer now and then (never 50 in a row): the nodes' STATUS Rejects is what
    tells it, and the same E2E limit stops the run."""
    cfg = load_config(CONFIGS / "planar.toml")
    res = run_hil(cfg, _traj(cfg, periods=10), faults=("corrupt:rate=0.03,dir=to_nodes",))
    s = res.summary
    assert s["estop"]["reason"] == "e2e_errors" and "nodes {1: " in s["estop"]["detail"]
    assert sum(s["rejects"]["controller"].values()) == 0  # nothing corrupted reached the controller
    assert all(n.state is State.FAULT for n in res.simulator.nodes)
    assert _all_held(res)


def test_e2e_errors_above_the_limit_estop():
    cfg = load_config(CONFIGS / "planar.toml")
    res = run_hil(cfg, _traj(cfg, periods=10), faults=("corrupt:rate=0.03",))
    s = res.summary
    assert s["estop"]["reason"] == "e2e_errors"
    assert all(n.state is State.FAULT for n in res.simulator.nodes)
    assert _all_held(res)


class _Killed(BaseException):
    """The process dying (not an error the session could handle: it never returns)."""


def test_controller_killed_node_watchdogs_reach_safe_state_in_time():
    """The controller dies mid-run (no disable, no e-stop): each node's watchdog
    (``[can] command_timeout``) faults it to COMMAND_TIMEOUT and the carriage holds."""
    cfg = load_config(CONFIGS / "spatial.toml")
    with LeanVirtualBus(channel="kill-a") as sb, LeanVirtualBus(channel="kill-a") as cb:
        rig = compose.build(cfg)
        sim = compose.simulator(rig, sb)
        master = BusMaster(cb, [1, 2, 3], cfg.can.heartbeat_timeout, clock=lambda: sim.plant.t)
        ctrl = compose.controller(rig, master, _traj(cfg), clock=lambda: sim.now)
        driver = LockstepDriver(sim)
        exchange = driver.exchange

        def dying(c):
            exchange(c)
            if c.cycles >= 800:
                raise _Killed

        driver.exchange = dying
        with pytest.raises(_Killed):
            run_session(ctrl, driver)
        assert all(n.state is State.ENABLED for n in sim.nodes) and not np.any(sim.plant.hold)
        t_last = sim.plant.t
        fault_t = {}
        while len(fault_t) < 3 and sim.plant.t - t_last < 1.0:
            sim.idle_step(0.0005)  # simulated time: the watchdogs are timed on it, not on this host
            for n in sim.nodes:
                if n.state is State.FAULT and n.node not in fault_t:
                    fault_t[n.node] = sim.plant.t
        assert {n.fault for n in sim.nodes} == {Fault.COMMAND_TIMEOUT}
        assert max(fault_t.values()) - t_last <= cfg.can.command_timeout + 2e-3
        assert np.all(sim.plant.hold == 1)
