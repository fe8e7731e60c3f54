"""HIL over real SocketCAN (vcan): runs in the VM lane (scripts/vm_lane.sh), or on any
host with vcan0 (CABLELOOP_SOCKETCAN=vcan0). Skipped elsewhere, failed when
CABLELOOP_REQUIRE_SOCKETCAN=1 and the interface is missing."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from cableloop.app.hil import run_hil
from cableloop.config import load_config
from cableloop.controller.trajectory import Sinusoid
from cableloop.mechanism.frequency import direction_vector
from cableloop.mechanism.geometry import Mechanism
from tests.conftest import CONFIGS, ROOT, SOCKETCAN

REQUIRED = os.environ.get("CABLELOOP_REQUIRE_SOCKETCAN") == "1"
BIN = Path(sys.executable).with_name("cableloop")


@pytest.fixture(params=["socketcan"])
def vcan(request):
    if SOCKETCAN is None:
        if REQUIRED:
            pytest.fail("CABLELOOP_REQUIRE_SOCKETCAN=1 but no SocketCAN interface could be opened")
        pytest.skip("no SocketCAN interface (run scripts/vm_lane.sh)")
    return SOCKETCAN


def test_lockstep_hil_over_kernel_bus(vcan):
    cfg = load_config(CONFIGS / "planar.toml")
    mech = Mechanism.from_sections(cfg.mechanism, cfg.spring)
    traj = Sinusoid(direction_vector(mech, "centre"), 0.1, 10.0, periods=1, ramp_periods=1)
    s = run_hil(cfg, traj, interface="socketcan", channel=vcan).summary
    assert s["completed"] and s["estop"] is None, s["estop"]
    assert s["tracking_rms"]["truth"] < 0.01 * traj.amplitude
    assert s["estimator_rms"] < s["fk_rms"]


def test_sim_and_run_processes_over_vcan(vcan, tmp_path):
    """Two processes on vcan0. The VM is emulated (TCG), so the loop runs at 50 Hz; the protocol
    and the phases are the same. Real-time plant (physics follows the wall clock, so it
    matches the measured period the controller integrates).

    Physics at 4 kHz (still inside RK4's stability limit for these cables, checked at start):
    under TCG the plant runs at 1.2x real time at 10 kHz and 3.1x at 4 kHz (measured in the
    VM). At 10 kHz a node's FB came after the 0.6·T collect deadline every cycle: the emulated
    physics could not keep up, not the bus. kp = 100 1/s², kd = 10 1/s: the 1 kHz gains
    (1600, 80) at 50 Hz give kd·T = 1.6, beyond the pre-flight's limit (controller/preflight.py:
    a force oscillation at the Nyquist frequency grows), and under TCG most FB frames come after
    the collect deadline and are fused a cycle late (20-81 % seen): with that delay kp = 400
    rang up into a tracking stop once, a 10 rad/s loop keeps its phase margin; and
    sigma_lm = 50 µm: the sample timing jitter times the speed, so the estimator does not ring
    at 50 Hz (the pre-flight's estimator warning). No disturbance estimate: at 50 Hz its
    shipped bandwidth is beyond the pre-flight's ω_b·T limit, and this test is about the bus."""
    cfg = tmp_path / "slow.toml"
    text = (CONFIGS / "planar.toml").read_text().replace("rate = 1000.0", "rate = 50.0")
    text = text.replace("physics_rate = 10000.0", "physics_rate = 4000.0")
    assert "physics_rate = 4000.0" in text and "rate = 50.0" in text
    # Emulated CPUs stall for tens of ms at a time: the longest watchdog and heartbeat accepted.
    text = text.replace("[can]", "[can]\ncommand_timeout = 0.2\nheartbeat_timeout = 1.0")
    # No spinning: under TCG a spinning controller can starve the simulator process of the CPU.
    assert "\nkd =" not in text and "\nkp =" not in text  # planar.toml has the defaults: override them
    # enable_timeout 10 s: under TCG on a busy host the simulator's first FB can take seconds.
    text = text.replace("[control]", '[control]\ntiming = "sleep"\nenable_timeout = 10.0\n'
                        "feedback_timeout_cycles = 100\ndeadline_miss_limit = 100000\nkp = 100.0\nkd = 10.0\n"
                        "disturbance_bandwidth = 0.0\n"
                        "sigma_lm = 5e-5\nsigma_delta = 2e-4")
    cfg.write_text(text)
    slow = load_config(cfg)
    T, watchdog = 1.0 / slow.control.rate, slow.can.command_timeout
    sim = subprocess.Popen([str(BIN), "sim", str(cfg), "--interface", "socketcan", "--channel", vcan,
                            "--mode", "realtime", "--json"], stdout=subprocess.PIPE, text=True)
    try:
        ready = subprocess.run([sys.executable, str(ROOT / "scripts" / "wait_frames.py"), "--interface", "socketcan",
                                "--channel", vcan, "--ids", "0x701,0x702", "--timeout", "120"],
                               capture_output=True, text=True, timeout=180)
        assert ready.returncode == 0, ready.stderr  # the simulator's heartbeats: it is up
        run = subprocess.run([str(BIN), "run", str(cfg), "--can", f"socketcan:{vcan}", "--omega", "6",
                              "--amplitude", "0.05", "--periods", "1", "--ramp-periods", "1", "--json"],
                             capture_output=True, text=True, timeout=300)
    finally:
        sim.send_signal(signal.SIGTERM)
        out, _ = sim.communicate(timeout=60)
    assert run.stdout.strip(), f"cableloop run printed nothing (exit {run.returncode}): {run.stderr[-3000:]}"
    r = json.loads(run.stdout)
    s = json.loads(out)
    # the kernel lists vcan as a virtual device: no wire, no bit timing to check
    assert r["bus_timing"]["interface"] == "socketcan" and r["bus_timing"]["wire"] is False, r["bus_timing"]
    if r["estop"] and r["estop"]["reason"] == "feedback_timeout":
        # The emulated simulator too slow for the loop's rate (a busy host starves the VM): a safe
        # stop, accepted only when the simulated nodes did answer, after the controller's
        # feedback wait (0.6·T) in most cycles; a controller that loses answers given in time fails.
        assert run.returncode == 5 and s["cmds"] > 0, run.stderr
        assert s["answer_latency_us"]["p50"] > 0.6 * T * 1e6, (s["answer_latency_us"], r["estop"])
        assert set(s["node_states"].values()) <= {"FAULT", "READY"} and s["slack_events"] == 0, s
        return
    if r["estop"] and r["estop"]["reason"] == "node_fault" and "COMMAND_TIMEOUT" in r["estop"]["detail"]:
        # The emulated controller process stalled beyond the nodes' watchdog (0.2 s, the most
        # accepted; a busy host starves the VM): the nodes' safe state, accepted only when the
        # controller's own CMDs were that far apart; a watchdog stop with CMDs on time fails.
        assert run.returncode == 5 and r["command_gap_max_s"] > watchdog, (r["command_gap_max_s"], r["estop"])
        assert set(s["node_states"].values()) == {"FAULT"} and s["slack_events"] == 0, s
        assert "COMMAND_TIMEOUT" in set(s["node_faults"].values()), s["node_faults"]
        return
    assert run.returncode == 0, run.stderr
    assert r["command_gap_max_s"] < watchdog  # the nodes' watchdog never fired: the CMDs came in time
    assert r["completed"] and r["cycles"] == s["cmds"]
    assert set(s["node_states"].values()) == {"READY"}
    # FB fused, not lost: under TCG the simulator process answers after the 0.6·T collect deadline
    # in a share of the cycles that varies with the host's speed and load (20-81 % seen); the
    # tracking bound below is what says the answers were fused, this one that some came in time.
    assert r["late_feedback_cycles"] < 0.95 * r["cycles"], r["late_feedback_cycles"]
    assert r["tracking_rms_rel"]["estimate"] < 0.10
    # SocketCAN's receive_own_messages: the SYNCs timed by the kernel's stamps of their echoes.
    # Under TCG about 90 % of the cycles are (a cycle falls back to the clock when its echo or
    # the one before is missing, or their interval is under 0.2·T: an emulated stall of most of
    # a period between one wake and its send). The bound says the echo path works on SocketCAN.
    assert r["sync_timing"]["bus_echo_cycles"] >= 0.5 * r["cycles"], r["sync_timing"]


def test_c_port_skeleton_nodes_answer_estop_and_clear_over_vcan(vcan, tmp_path):
    """The example port (firmware_iface/c/ports/socketcan_node.c: cl_node.c on a Linux board) as
    three node processes on the kernel bus: heartbeats READY, an FB echoing each SYNC's counter,
    an ESTOP obeyed (FAULT/ESTOP), and a clear back to READY only."""
    import can

    from cableloop.firmware_iface.cbuild import build_port
    from cableloop.firmware_iface.frames import CTRL_CLEAR_FAULT, make_estop
    from cableloop.firmware_iface.master import BusMaster
    from cableloop.firmware_iface.states import Fault, Mode, State

    # CABLELOOP_NODE_PORT: the port built beforehand (the VM lane builds it on the host: a C
    # compile under emulation takes most of this test; tests/firmware_iface/test_c_node.py builds it too)
    exe = Path(os.environ.get("CABLELOOP_NODE_PORT") or tmp_path / "node")
    if not exe.is_file():
        build_port(exe)
    procs = [subprocess.Popen([str(exe), vcan, str(i)]) for i in (1, 2, 3)]
    try:
        with can.Bus(interface="socketcan", channel=vcan) as bus:
            m = BusMaster(bus, [1, 2, 3], heartbeat_timeout=1.0)
            m.wait_for(lambda: all(v.last_status is not None for v in m.nodes.values()), 30, "STATUS")
            assert m.all_in(State.READY)
            for _ in range(5):  # a node answers every valid SYNC, in any state, with its counter
                m.send_command(m.modes(Mode.DISABLED), [0.0, 0.0, 0.0])
                m.wait_for(lambda: all(v.feedback_cycle == m.cycle for v in m.nodes.values()), 10, "FB")
            bus.send(make_estop(1, 0))
            m.wait_for(lambda: m.all_in(State.FAULT), 10, "FAULT")
            assert set(m.faults().values()) == {Fault.ESTOP}
            m.ctrl_until(CTRL_CLEAR_FAULT, 0, lambda: m.all_in(State.READY), 10)
            assert m.all_in(State.READY)
        assert all(p.poll() is None for p in procs)
    finally:
        for p in procs:
            p.send_signal(signal.SIGTERM)
        for p in procs:
            assert p.wait(timeout=10) == 0
